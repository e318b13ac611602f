r"""Stability of an equilibrium from the second variation of a discrete total energy.

**Energy** (units of sec. 7: `r0 = 1`, `B = 1`, $\kappa_g = \cos\beta_0$, `L = 2 pi`):
$\mathcal{E} = \int_0^L \big[\sum_{\epsilon=\pm1} w_S(\omega^{(\epsilon)}) + U_r(\beta)\big]\,ds$,
with Sadowsky's density $w_S$ (`eq:bendingEnergy3`) of the flap strains of
`eq:MaterialAndBisectingFrame2` and the ridge energy $U_r$, $dU_r/d\beta = 2Q_r(2\beta)$
(`eq:ridgeConstitutiveLaw`).  The density is `solvers.postprocess.energy_density`
(model functions `flap_strains`, `sadowsky_energy_density`, `LinearRidge.energy`): no
formula is retyped here.

**Unknowns** on a staggered periodic grid of `N` cells of length `h = L/N`: $\beta_i$ at
the nodes $s_i = ih$ and $\Omega_{III,i}$ at the cell midpoints $s_{i+1/2}$, packed as
`x = (beta_0..beta_{N-1}, Omega_III_0..Omega_III_{N-1})`.  In cell `i`:
$\beta = (\beta_i + \beta_{i+1})/2$, $\beta' = (\beta_{i+1} - \beta_i)/h$.  The
constraints $\Omega_I = 0$ (`eq:OmegaICancels`) and $\Omega_{II}\cos\beta = \kappa_g$
(`eq:kappaG-OmegaII`) are eliminated: $\Omega_{II} = \kappa_g/\cos\beta$ in each cell.
$\mathcal{E}_h = h\sum_i(\ldots)$ (midpoint rule, second order).

**Kinematics**: the bisecting frame $F = (D_I | D_{II} | D_{III})$ (columns, lab basis)
is advanced cell by cell by the exact rotation of the constant body Darboux vector
$\omega_i = (0, \Omega_{II}, \Omega_{III})$: $F_{i+1} = F_i \exp(h\,\hat\omega_i)$
(Rodrigues), and the centreline by the exact integral of $R' = D_{III}$ over the cell,
$R_{i+1} = R_i + F_i \int_0^h \exp(t\hat\omega_i)\,dt\; e_3$.  $F_0 = I$, $R_0 = 0$
(this removes the rigid motions).  **Closure** of the ring, 6 constraints $g(x) = 0$:
the frame after one turn is the identity (the axial vector of the skew part of $F_N$, 3
components; same tangent space as the rotation's log) and $R_N = 0$ (3 components).

The exact derivatives of the Lagrangian $\mathcal{E}_h + \lambda\cdot g$ are in
:mod:`stability.lagrangian_derivatives`; the multipliers, the KKT residual and the second
variation at a KKT point in :mod:`stability.kkt`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..base_state._params import RING_LENGTH, RingParameters
from ..base_state._ring import circular_state
from ..model import omega_II_from_beta
from ..model import state as st
from ..solvers._postprocess import energy_density


class EnergyGrid(eqx.Module):
    """The staggered periodic grid: `num_cells` cells over `L = 2 pi` (static: changing it
    recompiles).

    **Raises:** `ValueError` unless `num_cells` is an integer >= 8.
    """

    num_cells: int = eqx.field(static=True, default=128)

    def __check_init__(self):
        if not (isinstance(self.num_cells, int) and self.num_cells >= 8):
            raise ValueError(f"num_cells must be an integer >= 8, got {self.num_cells!r}.")

    @property
    def h(self) -> float:
        return RING_LENGTH / self.num_cells

    @property
    def nodes(self) -> np.ndarray:
        """$s_i = ih$, where $\\beta$ lives."""
        return np.arange(self.num_cells) * self.h

    @property
    def midpoints(self) -> np.ndarray:
        """$s_{i+1/2}$, where $\\Omega_{III}$ lives."""
        return (np.arange(self.num_cells) + 0.5) * self.h


def split(x, grid: EnergyGrid):
    """`(beta (N,), Omega_III (N,))` from the packed unknowns `x` `(2N,)`."""
    return x[: grid.num_cells], x[grid.num_cells:]


def join(beta, Omega_III):
    """Inverse of :func:`split`."""
    return jnp.concatenate([beta, Omega_III])


def cell_fields(x, grid: EnergyGrid):
    r"""$(\beta, \beta', \Omega_{III})$ in each cell, each `(N,)` (module docstring)."""
    beta, Om3 = split(x, grid)
    nxt = jnp.roll(beta, -1)
    return 0.5 * (beta + nxt), (nxt - beta) / grid.h, Om3


def _cell_states(x, grid):
    """17-component states carrying only the cell's `beta, beta', Omega_III` (the energy
    density reads nothing else)."""
    b, bp, w = cell_fields(x, grid)
    X = jnp.zeros(b.shape + (st.STATE_SIZE,), b.dtype)
    return X.at[:, st.BETA].set(b).at[:, st.BETA_P].set(bp).at[:, st.OMEGA_III].set(w)


def discrete_energy(x, params: RingParameters, grid: EnergyGrid):
    r"""$\mathcal{E}_h = h\sum_i$ (two flaps, `eq:bendingEnergy3`, + ridge $U_r$) over the
    cells, `B = 1` (module docstring)."""
    return grid.h * jnp.sum(energy_density(_cell_states(x, grid), params))


def _hat(w):
    return jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _cell_maps(w, h):
    r"""$\exp(h\hat\omega)$ and $\int_0^h\exp(t\hat\omega)dt$ in closed form (Rodrigues);
    $|\omega| \ge \Omega_{II} > 0$ here, so no small-angle branch is needed."""
    a = jnp.sqrt(w @ w)
    K = _hat(w)
    K2 = K @ K
    th = h * a
    I = jnp.eye(3, dtype=w.dtype)
    expo = I + (jnp.sin(th) / a) * K + ((1.0 - jnp.cos(th)) / a**2) * K2
    integ = h * I + ((1.0 - jnp.cos(th)) / a**2) * K + ((th - jnp.sin(th)) / a**3) * K2
    return expo, integ


def _compose(first, second):
    """The cell chain's composition: the affine map `(E, g)` of cells `i..j` followed by
    that of cells `j+1..k` (each maps a frame and position `(F, R)` at its start to
    `(F E, R + F g)` at its end) is `(E_1 E_2, g_1 + E_1 g_2)`: associative."""
    E1, g1 = first
    E2, g2 = second
    return E1 @ E2, g1 + jnp.einsum("...ij,...j->...i", E1, g2)


def frame_and_centreline(x, params: RingParameters, grid: EnergyGrid):
    """Frames `F_i` (columns `D_I, D_II, D_III`) and positions `R_i` at the nodes
    `i = 0..N` (`F_0 = I`, `R_0 = 0`): `(N+1, 3, 3)`, `(N+1, 3)`.

    The chain of cell maps (:func:`_compose`) is one sequential `jax.lax.scan`: a small
    loop.  The polish takes its Hessians from the chain structure
    (:mod:`stability.lagrangian_derivatives`), not by autodiff through this chain, so a
    parallel prefix (`jax.lax.associative_scan`) would buy little: measured, its ~3700
    slices make the polish's compilation 10.1 s against 6.0 s with scans, for 1.8 ms less a
    polish (20.9 against 22.7 ms, ``docs/stability.md``)."""
    b, _, Om3 = cell_fields(x, grid)
    Om2 = omega_II_from_beta(b, params.kappa_g)
    ws = jnp.stack([jnp.zeros_like(Om2), Om2, Om3], axis=-1)
    expo, integ = jax.vmap(lambda w: _cell_maps(w, grid.h))(ws)
    I, zero = jnp.eye(3, dtype=x.dtype), jnp.zeros(3, x.dtype)

    def step(chain, cell):
        chain = _compose(chain, cell)
        return chain, chain

    _, (Fs, Rs) = jax.lax.scan(step, (I, zero), (expo, integ[:, :, 2]))
    return jnp.concatenate([I[None], Fs]), jnp.concatenate([zero[None], Rs])


def closure(x, params: RingParameters, grid: EnergyGrid):
    """The 6 closure constraints (module docstring): axial vector of the skew part of
    `F_N`, then `R_N`; `(6,)`, zero on a closed ring."""
    F, R = frame_and_centreline(x, params, grid)
    FN = F[-1]
    A = 0.5 * (FN - FN.T)
    return jnp.concatenate([jnp.stack([A[2, 1], A[0, 2], A[1, 0]]), R[-1]])


def lagrangian(x, lam, params: RingParameters, grid: EnergyGrid):
    r"""$\mathcal{E}_h(x) + \lambda\cdot g(x)$."""
    return discrete_energy(x, params, grid) + lam @ closure(x, params, grid)


def circle_unknowns(params: RingParameters, grid: EnergyGrid, covering: int = 1):
    """The circular state (`base_state.circular_state`: $\\beta = \\beta_0$,
    $\\Omega_{III} = 0$) sampled on the grid, `(2N,)`: an exact discrete equilibrium (by
    the grid's symmetry) that closes exactly ($Nh\\Omega_{II} = 2\\pi$).

    `covering = k > 1` (may be traced): the `k`-times covered circle of radius `1/k` instead,
    $\\Omega_{II} = k$, $\\beta = \\arccos(\\kappa_g/k)$ (`eq:kappaG-OmegaII`), also an
    equilibrium for every `beta_n` (the frame turns by $2\\pi k$).
    """
    if isinstance(covering, (int, float)) and not (int(covering) == covering and covering >= 1):
        raise ValueError(f"covering must be an integer >= 1, got {covering!r}.")
    Xn = circular_state(jnp.asarray(grid.nodes), params.Kr_bar, params.beta0, params.beta_n)
    Xm = circular_state(jnp.asarray(grid.midpoints), params.Kr_bar, params.beta0, params.beta_n)
    k = jnp.asarray(covering, dtype=float)
    beta_k = jnp.where(k == 1.0, Xn[:, st.BETA], jnp.arccos(params.kappa_g / k))
    return join(beta_k, Xm[:, st.OMEGA_III])
