r"""Linear stability of the circular ring from the exact Jacobian of the ODE, one Fourier
mode at a time, without the closed forms of sec. 5.

The circle is a relative equilibrium: rotating the ring about its axis shifts it along
$s$.  In the frame co-rotating with the circle, $Y = Q(s)^T X$ (vectors $R - c$,
$D_{III}$, $D_{II}$, $N$ rotated back by $Q(s)$, the rotation by angle $s$ about the
normal $D_{II}^0 = e_y$; scalars unchanged), the equations become autonomous with the
constant solution $Y_0$:

$$Y' = G(Y) = \Phi(Y) - e_y \times Y \quad\text{(on each vector block)},$$

because $\Phi$ is equivariant under rotations and independent of $R$.  A perturbation
$\delta X = Q\,\delta Y$ is $2\pi$-periodic iff $\delta Y$ is, so the circle bifurcates
with wavenumber $n$ exactly where $A = \partial G/\partial Y(Y_0)$ (one `jax.jacfwd`) has
the eigenvalue $i n$.  The linearised system is reversible ($s \to -s$), so the
characteristic polynomial is even or odd and $\det(A - i n I)$, divided by its constant
phase ($\pm 1$ or $\pm i$), is a real function of the parameters that changes sign at
each simple threshold.  The null vector says which family: a ridge mode moves $\beta$
with $\Omega_{III} = 0$, a centerline mode the reverse (appendix B).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from .._arrays import to_device
from .._export_cache import export_jit
from ..base_state._params import RingParameters
from ..base_state._ring import circular_state
from ..model import state as st
from ..solvers._rhs import phi_unchecked

# NumPy constants: a `jnp.array` here would compile (or load) a program at import
_E_Y = np.array([0.0, 1.0, 0.0])
_CENTRE = np.array([0.0, 0.0, -1.0])


def corotating_rhs(Y, kappa_g, ridge):
    """$G(Y) = \\Phi(Y) - e_y \\times Y$ on the vector blocks (module docstring)."""
    dY = phi_unchecked(Y, kappa_g, ridge)
    for block in (st.R, st.D_III, st.D_II, st.N):
        dY = dY.at[block].add(-jnp.cross(_E_Y, Y[block]))
    return dY


def corotating_state(params: RingParameters):
    """$Y_0$: the circle at $s = 0$ with $R$ measured from the centre of the ring."""
    X0 = circular_state(0.0, params.Kr_bar, params.beta0, params.beta_n)
    return X0.at[st.R].add(-_CENTRE)


@export_jit
def corotating_jacobian(params: RingParameters):
    """$A = \\partial G / \\partial Y$ at $Y_0$, `(17, 17)`, by `jax.jacfwd`."""
    return jax.jacfwd(corotating_rhs)(corotating_state(params), params.kappa_g, params.ridge)


#: natural angles per call of :func:`_corotating_jacobians` (fixed: its one compilation
#: serves the scan's grid, in pieces, and each point of the refinement, padded)
JACOBIAN_CHUNK = 64


@export_jit
def _corotating_jacobians(beta_n, Kr_bar, beta0):
    """:func:`corotating_jacobian` at each of `beta_n` `(C,)`: `(C, 17, 17)`."""
    # tracers: the parameters' range checks are skipped
    return jax.vmap(lambda b: corotating_jacobian(RingParameters(Kr_bar, beta0, b)))(beta_n)


def corotating_jacobians(Kr_bar, beta0, beta_n) -> np.ndarray:
    """`A` at each natural angle of `beta_n` (array), `(len, 17, 17)` NumPy: one program
    for any number of angles (:data:`JACOBIAN_CHUNK` at a time, the last piece padded).

    **Raises:** `ValueError` for no angle."""
    b = np.atleast_1d(np.asarray(beta_n, dtype=float))
    if b.size == 0:
        raise ValueError("beta_n holds no natural angle.")
    K, B = to_device(Kr_bar, float), to_device(beta0, float)
    out = []
    for i in range(0, len(b), JACOBIAN_CHUNK):
        piece = b[i:i + JACOBIAN_CHUNK]
        padded = np.concatenate([piece, np.full(JACOBIAN_CHUNK - len(piece), piece[-1])])
        out.append(np.asarray(_corotating_jacobians(to_device(padded), K, B))[:len(piece)])
    return np.concatenate(out)


def _phase_of(raw):
    """The constant phase of the determinants: the nearest of 1, i, -1, -i to the phase of
    the largest one (the polynomial is even or odd in i n, module docstring)."""
    big = raw[np.argmax(np.abs(raw))]
    return np.exp(1j * np.round(np.angle(big) / (np.pi / 2)) * np.pi / 2)


def _raw_dets(Kr_bar, beta0, n, beta_n):
    return _det(corotating_jacobians(Kr_bar, beta0, beta_n), n)


def mode_test_function(Kr_bar, beta0, n, beta_n):
    r"""The real test function of wavenumber `n` at the natural angles `beta_n` (array):
    $\det(A - i n I)$ divided by its constant phase and scaled to `max |f| = 1`; it
    changes sign at the thresholds of both families for this `n`.

    **Returns:** `(f, raw)`: real `(len(beta_n),)` and the complex determinants.
    """
    raw = _raw_dets(Kr_bar, beta0, n, beta_n)
    f = np.real(raw / _phase_of(raw))
    return f / np.max(np.abs(f)), raw


def _det(A, n):
    """`det(A - i n I)` of a 17 x 17 `A` or of each of a stack `(..., 17, 17)` (NumPy)."""
    return np.linalg.det(np.asarray(A) - 1j * n * np.eye(17))


def mode_family(Kr_bar, beta0, n, beta_n) -> str:
    """'ridge' or 'centerline' from the null vector of $A - i n I$ at a threshold."""
    A = corotating_jacobians(Kr_bar, beta0, beta_n)[0]
    _, _, Vh = np.linalg.svd(A - 1j * n * np.eye(17))
    v = Vh[-1].conj()
    return "ridge" if abs(v[st.BETA]) > abs(v[st.OMEGA_III]) else "centerline"


def _scan_grid(beta0, bounds, num):
    """The natural angles scanned for sign changes: `num` uniform points in `bounds` plus
    `num` points whose distance to `beta0` grows geometrically from 1e-12.  Both
    thresholds of a wavenumber close in on `beta0` like `tan(beta0) / Kr_bar` (stiff ridges,
    `Kr_bar = 1e6`) or like `tan(beta0)` (`beta0 -> 0`); a uniform grid alone then puts
    both roots in one cell and sees no sign change (measured: `Kr_bar = 155`, `beta0 = 1e-4`,
    2001 points over the diagram's `(-0.2, 1.5)` found neither root, -2.6e-6 and 1.0e-4).  Points outside `bounds` are clipped onto them, so
    the grid length never changes and the jitted determinants compile once."""
    lo, hi = bounds
    off = np.geomspace(1e-12, hi - lo, num // 2)
    grid = np.concatenate([np.linspace(lo, hi, num), beta0 - off, beta0 + off])
    return np.sort(np.clip(grid, lo, hi))


def numeric_thresholds(Kr_bar, beta0, n, beta_n_bounds=(-math.pi / 2, math.pi / 2), num=2001, xtol=1e-13):
    """Thresholds of wavenumber `n` found from the exact Jacobian: sign changes of
    :func:`mode_test_function` on a grid of natural angles in `beta_n_bounds`
    (:func:`_scan_grid`: `num` uniform points and `num` clustered around `beta0`),
    refined by Brent's method, classified by :func:`mode_family`.

    **Returns:** list of `(beta_n, family)` sorted by `beta_n`.
    """
    grid = _scan_grid(float(beta0), tuple(map(float, beta_n_bounds)), num)
    raw = _raw_dets(Kr_bar, beta0, n, grid)
    phase = _phase_of(raw)
    f = np.real(raw / phase)
    # one point at a time: A from the scan's program (the point padded to its chunk) and
    # the determinant in NumPy, as on the scan's grid: one compilation for both
    g = lambda b: float(np.real(_det(corotating_jacobians(Kr_bar, beta0, b)[0], n) / phase))
    out = []
    for i in np.nonzero(np.sign(f[1:]) * np.sign(f[:-1]) < 0)[0]:
        root = brentq(g, grid[i], grid[i + 1], xtol=xtol)
        out.append((float(root), mode_family(Kr_bar, beta0, n, root)))
    return out


def numeric_threshold(Kr_bar, beta0, n, family, **kw):
    """The threshold of one family and `n` from :func:`numeric_thresholds` (`nan` if
    none lies in the bounds)."""
    roots = [b for b, fam in numeric_thresholds(Kr_bar, beta0, n, **kw) if fam == family]
    if not roots:
        return float("nan")
    return roots[0] if family == "centerline" else roots[-1]
