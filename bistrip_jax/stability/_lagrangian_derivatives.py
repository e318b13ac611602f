r"""Exact gradient, Hessian and closure Jacobian of the discrete Lagrangian
$\mathcal{E}_h(x) + \lambda\cdot g(x)$ of :mod:`stability.energy`, from its chain structure.

Autodiff of the closure (`jax.hessian` through the chain of `N` cell maps) costs ~60 ms
per Hessian at `N = 128` (measured: a forward-over-reverse pass through the prefix product
for each of the `2N` tangents), and the stability polish needs two per point.  The
structure gives the same matrix for ~1% of that:

- every cell `i` depends on three local variables $q_i = (\bar\beta_i, \beta'_i,
  \Omega_{III,i})$, linear in `x` (:func:`stability.energy.cell_fields`);
- the energy is a sum of cell terms $h\,e(q_i)$: its Hessian in `q` is block diagonal,
  each block the 3x3 Hessian of one cell's density (`jax.hessian`, per cell);
- the closure reads the product $M_0 M_1\cdots M_{N-1}$ of the cells' affine maps
  (4x4: rotation $\exp(h\hat\omega_i)$ and translation, `energy._cell_maps`) through a
  linear functional $\ell_\lambda(F) = \lambda\cdot g(F) = \mathrm{tr}(C_\lambda^T F)$.
  With the prefix $L_i = M_0\cdots M_{i-1}$ and suffix $S_i = M_i\cdots M_{N-1}$:
  $\partial_{ia} F = L_i\,\partial_a M_i\,S_{i+1}$, and for cells $i < j$
  $\partial_{ia}\partial_{jb} F = L_i\,\partial_a M_i\,(L_{i+1}^{-1} L_j)\,\partial_b M_j\,S_{j+1}$,
  so $\partial_{ia}\partial_{jb}\ell = \mathrm{tr}(P_{ia} V_{jb})$ with
  $P_{ia} = C^T L_i\,\partial_a M_i\,L_{i+1}^{-1}$ and $V_{jb} = L_j\,\partial_b M_j\,S_{j+1}$:
  the whole off-diagonal part is one `(3N, 16) @ (16, 3N)` product; the diagonal cells take
  $\mathrm{tr}(C^T L_i\,\partial_a\partial_b M_i\,S_{i+1})$.  ($L^{-1}$ is the affine inverse
  $(E^T, -E^T g)$: `E` is a rotation.)

Then $q_i = D\,(\beta_i, \beta_{i+1}, \Omega_{III,i})$ with a fixed 3x3 `D`, and the
Hessian in `x` gathers the cell blocks (the index `i + 1` is a roll).  The results equal
`jax.grad` / `jax.hessian` / `jax.jacfwd` of `energy.lagrangian` and `energy.closure` to
round-off (`tests/test_energy_stability.py`), and
:func:`lagrangian_gradient_and_closure` carries them as its JVP, so that the Newton and
chord solves of the polish (`stability.equilibrium`) build their Jacobian from them.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from ..base_state._params import RingParameters
from ..model import omega_II_from_beta
from ..model import state as st
from ..solvers._postprocess import energy_density
from . import _energy as en


#: a cell's local variables `q = (beta, beta', Omega_III)` (:func:`_local_variables`)
Q_BETA, Q_BETA_P, Q_OMEGA_III = 0, 1, 2
#: the closure multipliers `lambda = (rotation (3), translation (3))` (`energy.closure`)
LAMBDA_ROTATION, LAMBDA_TRANSLATION = slice(0, 3), slice(3, 6)


def _affine(expo, shift):
    """4x4 affine matrices `[[E, g], [0, 1]]` from `E` `(..., 3, 3)` and `g` `(..., 3)`."""
    top = jnp.concatenate([expo, shift[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], expo.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def _cell_map(q, kappa_g, h):
    """A cell's affine map from its local variables `q = (beta, beta', Omega_III)`
    (`energy._cell_maps`; it does not read `beta'`)."""
    w = jnp.stack([jnp.zeros_like(q[Q_BETA]), omega_II_from_beta(q[Q_BETA], kappa_g), q[Q_OMEGA_III]])
    expo, integ = en._cell_maps(w, h)
    return _affine(expo, integ[:, 2])


def _cell_energy(q, params, h):
    """`h e(q)`: one cell's share of :func:`stability.energy.discrete_energy`."""
    X = jnp.zeros((st.STATE_SIZE,), q.dtype).at[st.BETA].set(q[Q_BETA]).at[st.BETA_P].set(q[Q_BETA_P])
    return h * energy_density(X.at[st.OMEGA_III].set(q[Q_OMEGA_III]), params)


def _functional(lam):
    r"""`C` with $\lambda\cdot g(F) = \mathrm{tr}(C^T F)$ for the closure of
    :func:`stability.energy.closure` (axial vector of the skew part of `E`, then `g`)."""
    C = jnp.zeros((4, 4), lam.dtype)
    rotation = lam[LAMBDA_ROTATION]
    for k, (i, j) in enumerate(((2, 1), (0, 2), (1, 0))):
        C = C.at[i, j].add(0.5 * rotation[k]).at[j, i].add(-0.5 * rotation[k])
    return C.at[:3, 3].set(lam[LAMBDA_TRANSLATION])


def _prefix_suffix(M):
    """`L_i = M_0..M_{i-1}` and `S_i = M_i..M_{N-1}` for `i = 0..N` (`(N+1, 4, 4)` each)."""
    eye = jnp.eye(4, dtype=M.dtype)
    # sequential scans: small loops (a parallel prefix compiles to thousands of slices,
    # stability.energy.frame_and_centreline)
    _, L = jax.lax.scan(lambda prefix, m: (prefix @ m,) * 2, eye, M)
    _, S = jax.lax.scan(lambda suffix, m: (m @ suffix,) * 2, eye, M, reverse=True)
    return jnp.concatenate([eye[None], L]), jnp.concatenate([S, eye[None]])


def _inverse(A):
    """Inverse of affine maps with a rotation block."""
    Et = jnp.swapaxes(A[..., :3, :3], -1, -2)
    return _affine(Et, -jnp.einsum("...ij,...j->...i", Et, A[..., :3, 3]))


def _local_matrix(h, dtype):
    """`D`: `q_i = D (beta_i, beta_{i+1}, Omega_III_i)`."""
    return jnp.array([[0.5, 0.5, 0.0], [-1.0 / h, 1.0 / h, 0.0], [0.0, 0.0, 1.0]], dtype)


def _local_variables(x, grid):
    b, bp, w = en.cell_fields(x, grid)
    return jnp.stack([b, bp, w], axis=-1)  # (N, 3)


def _gather_vector(gr, N):
    """`(2N,)` gradient in `x` from the per-cell gradients in `(beta_i, beta_{i+1}, Omega_III_i)`."""
    return jnp.concatenate([gr[:, 0] + jnp.roll(gr[:, 1], 1), gr[:, 2]])


def _gather_matrix(Hr, N):
    """`(2N, 2N)` Hessian in `x` from `Hr` `(N, 3, N, 3)` in the cells' local `x` variables
    (component 1 of cell `i` is `beta_{i+1}`: a roll by one)."""
    B = lambda a, b: Hr[:, a, :, b]
    Hbb = (B(0, 0) + jnp.roll(B(1, 0), 1, axis=0) + jnp.roll(B(0, 1), 1, axis=1)
           + jnp.roll(B(1, 1), (1, 1), axis=(0, 1)))
    Hbw = B(0, 2) + jnp.roll(B(1, 2), 1, axis=0)
    return jnp.block([[Hbb, Hbw], [Hbw.T, B(2, 2)]])


def _closure_pieces(q, params, grid):
    """`(M, dM, d2M, L, S)`: the cells' maps, their first and second derivatives in `q`
    (`(N, 3, 4, 4)`, `(N, 3, 3, 4, 4)`) and the prefix/suffix products."""
    kg, h = params.kappa_g, grid.h
    M = jax.vmap(lambda qi: _cell_map(qi, kg, h))(q)
    dM = jax.vmap(lambda qi: jnp.moveaxis(jax.jacfwd(_cell_map)(qi, kg, h), -1, 0))(q)
    d2M = jax.vmap(lambda qi: jnp.moveaxis(jax.hessian(_cell_map)(qi, kg, h), (-2, -1), (0, 1)))(q)
    L, S = _prefix_suffix(M)
    return M, dM, d2M, L, S


def closure_jacobian(x, params, grid: en.EnergyGrid):
    """`J = dg/dx` `(6, 2N)` of :func:`stability.energy.closure`, from the chain (module
    docstring)."""
    return lagrangian_derivatives(x, jnp.zeros((6,), x.dtype), params, grid)[2]


# jitted, like `_plain` and `stability.kkt.multipliers`: one trace per signature, though a
# polish calls each several times (the KKT Jacobians of its chord and Newton solves and at
# its end, the multipliers): measured, the polish's tracing 13.5 -> 8.0 s, its compiled
# program and its results the same (XLA inlines the calls)
@eqx.filter_jit
def lagrangian_derivatives(x, lam, params, grid: en.EnergyGrid):
    r"""`(gradient (2N,), Hessian (2N, 2N), closure Jacobian (6, 2N))` of
    $\mathcal{E}_h + \lambda\cdot g$ in `x` (not divided by `h`), from the chain structure
    (module docstring)."""
    N, h = grid.num_cells, grid.h
    q = _local_variables(x, grid)
    M, dM, d2M, L, S = _closure_pieces(q, params, grid)
    # first derivatives of the closed chain: V_ia = L_i dM_ia S_{i+1}
    V = jnp.einsum("imn,ianp,ipr->iamr", L[:-1], dM, S[1:])  # (N, 3, 4, 4)
    # closure Jacobian in q: g_k(F) = tr(C_k^T F), C_k the functional of e_k
    Cs = jax.vmap(_functional)(jnp.eye(6, dtype=x.dtype))  # (6, 4, 4)
    Jq = jnp.einsum("kmn,iamn->kia", Cs, V)  # (6, N, 3)
    C = _functional(lam)
    # the energy: per-cell gradients and Hessians in q
    ge = jax.vmap(jax.grad(_cell_energy), in_axes=(0, None, None))(q, params, h)  # (N, 3)
    He = jax.vmap(jax.hessian(_cell_energy), in_axes=(0, None, None))(q, params, h)  # (N, 3, 3)
    gq = ge + jnp.einsum("k,kia->ia", lam, Jq)
    # the closure's second derivatives: off-diagonal cells tr(P_ia V_jb) for i < j
    P = jnp.einsum("nm,inp,iapr,irs->iams", C, L[:-1], dM, _inverse(L[1:]))  # C^T L dM L^-1
    off = jnp.einsum("iamn,jbnm->iajb", P, V)
    upper = jnp.triu(jnp.ones((N, N), bool), k=1)[:, None, :, None]
    Hq = jnp.where(upper, off, 0.0)
    Hq = Hq + jnp.transpose(Hq, (2, 3, 0, 1))
    diag = jnp.einsum("mn,imp,iabpr,irn->iab", C, L[:-1], d2M, S[1:]) + He  # (N, 3, 3)
    Hq = Hq + jnp.einsum("iab,ij->iajb", diag, jnp.eye(N, dtype=x.dtype))
    # to the cells' local x variables (beta_i, beta_{i+1}, Omega_III_i), then to x
    D = _local_matrix(h, x.dtype)
    gr = gq @ D
    Hr = jnp.einsum("ac,iajb,bd->icjd", D, Hq, D)
    Jr = Jq @ D  # (6, N, 3)
    J = jax.vmap(lambda r: _gather_vector(r, N))(Jr)
    return _gather_vector(gr, N), _gather_matrix(Hr, N), J


@functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
def lagrangian_gradient_and_closure(x, lam, params, grid: en.EnergyGrid):
    r"""$(\nabla_x(\mathcal{E}_h + \lambda\cdot g),\ g)$; its derivative (JVP) comes from
    :func:`lagrangian_derivatives` instead of autodiff through the chain (module
    docstring): a Jacobian of anything built on it costs one Hessian, not `2N` passes."""
    return _plain(x, lam, params, grid)


@eqx.filter_jit
def _plain(x, lam, params, grid):
    return jax.grad(en.lagrangian)(x, lam, params, grid), en.closure(x, params, grid)


def _is_zero(t):
    return isinstance(t, jax.custom_derivatives.SymbolicZero)


def _jvp(grid, primals, tangents):
    x, lam, params = primals
    dx, dlam, dparams = tangents
    grad, H, J = lagrangian_derivatives(x, lam, params, grid)
    g = en.closure(x, params, grid)
    dgrad, dg = jnp.zeros_like(grad), jnp.zeros_like(g)
    if not _is_zero(dx):
        dgrad, dg = dgrad + H @ dx, dg + J @ dx
    if not _is_zero(dlam):
        dgrad = dgrad + J.T @ dlam
    # the parameters: Kr_bar and beta_n enter the energy only, a local function whose
    # derivative autodiff takes cheaply; beta0 (kappa_g) enters the closure too, through
    # the chain: autodiff of the plain route, traced only when beta0 carries a tangent
    # (it costs 5 s of compilation, and the polish never moves beta0)
    zero = lambda t: jnp.zeros_like(t.aval) if _is_zero(t) else t
    dp = jax.tree.map(zero, dparams, is_leaf=_is_zero)
    if not all(_is_zero(t) for t in jax.tree.leaves(dparams, is_leaf=_is_zero)):
        # the energy gradient's derivative along the three parameters from the primals
        # alone, then its product with the tangent: under `jax.jacfwd` in x (the polish's
        # KKT Jacobian: 264 tangents, of which only beta_n's moves a parameter) one pass in
        # three directions instead of a forward-over-reverse pass per tangent (the default
        # diagram's 35 centerline polishes 861 against 966 ms, mean of four alternating
        # runs, one core; the same eigenvalues bit for bit)
        def grad_at(q):
            return jax.grad(en.discrete_energy)(x, RingParameters(q[0], q[1], q[2]), grid)
        q0 = jnp.stack([params.Kr_bar, params.beta0, params.beta_n])
        D = jax.jacfwd(grad_at)(q0)
        dgrad = dgrad + D @ jnp.stack([dp.Kr_bar, dp.beta0, dp.beta_n])
    if not _is_zero(dparams.beta0):
        only_beta0 = eqx.tree_at(lambda p: (p.Kr_bar, p.beta_n), dp,
                                 (jnp.zeros_like(dp.Kr_bar), jnp.zeros_like(dp.beta_n)))
        closure_part = lambda p: (jax.grad(lambda x: lam @ en.closure(x, p, grid))(x), en.closure(x, p, grid))
        tg, tc = jax.jvp(closure_part, (params,), (only_beta0,))[1]
        dgrad, dg = dgrad + tg, dg + tc
    return (grad, g), (dgrad, dg)


lagrangian_gradient_and_closure.defjvp(_jvp, symbolic_zeros=True)
