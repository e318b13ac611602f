r"""Stability of computed equilibria (circle and buckled branches) from the second
variation of the discrete energy of :mod:`stability.energy`.

Route, per point of a branch:

1. the shooting solution `(u, beta_n)` (`solvers`, `scenes.ring.follow_branch`) gives the
   dense state $\mathcal{X}(s)$ on a uniform grid (`solvers.postprocess.dense_states`);
2. $\beta$ (nodes) and $\Omega_{III}$ (midpoints) are sampled onto the energy grid by
   trigonometric interpolation (spectral: the fields are smooth and periodic);
3. the KKT residual of the sampled state is recorded (a consistency check between the two
   discretisations: it is the grid's truncation error, ~h^2), then the state is
   **polished** to a discrete equilibrium by Newton (`optimistix`) on the KKT system
   $\nabla\mathcal{E}_h + J^T\lambda + c\,\hat t = 0$, $g = 0$, $\hat t\cdot(x - x_0) = 0$:
   the phase condition pins the shift along `s` (an exact symmetry of the continuum, not of
   the grid), balanced by the unknown $c$, which is ~0 on a discrete equilibrium (like
   `mu` of the shooting) and is reported.  A point closer to a fold than the grid's own
   fold shift (O(h^2)) has no discrete equilibrium at its `beta_n`: it is then polished
   at fixed amplitude with `beta_n` free (:func:`point_stability`, mode `"auto"`);
4. the projected Hessian of the Lagrangian (:func:`stability.kkt.second_variation`)
   gives the number of unstable directions and the lowest eigenvalues.

**What counts as unstable**: an eigenvalue below `-UNSTABLE_RTOL * max|eigenvalue|`
(`1e-10` of the largest, which grows like `1/h^2`: round-off is ~1e-16 of it); the shift
direction along a branch is removed before counting.  Eigenvalues are in the metric
$\int(\delta\beta^2 + \delta\Omega_{III}^2)ds$ (units `B = r0 = 1`).
"""

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from .._arrays import to_device
from .._config import batched_lapack_safe
from .._export_cache import export_jit
from .._validation import check_beta0, check_Kr_bar
from ..base_state._params import RING_LENGTH, RingParameters
from ..model import state as st
from ..solvers._chord_or_newton import chord_then_newton
from ..solvers._postprocess import dense_states
from ..solvers.shooting import Shooting
from . import _energy as en
from ._kkt import SHIFT_ATOL, kkt_residual, multipliers, second_variation, shift_direction
from ._lagrangian_derivatives import lagrangian_gradient_and_closure

#: Newton's polish: accepted when max|KKT residual| (stationarity / h, and closure) is below
POLISH_TOL = 1e-8
#: Newton's step criterion (optimistix Cauchy termination); the residual is checked apart
POLISH_STEP_TOL = 1e-10
POLISH_MAX_STEPS = 20


@functools.lru_cache(maxsize=16)
def _interpolation_matrices(K: int, N: int):
    grid = en.EnergyGrid(N)
    return interpolation_matrix(K, grid.nodes), interpolation_matrix(K, grid.midpoints)


def interpolation_matrix(K: int, targets, length=RING_LENGTH) -> np.ndarray:
    r"""Trigonometric interpolation from `K` uniform periodic samples at $s_j = jL/K$ to
    the points `targets`: `(len(targets), K)` (the Nyquist term as a cosine, so that the
    interpolant is real and exact at the samples).

    The weights are the periodic sinc in closed form, $x = 2\pi(t - s_j)/L$:
    $\frac1K\sum_{|k|<K/2} e^{ikx} + \frac1K\cos\frac{Kx}2 = \frac1K\sin\frac{Kx}2\cot\frac x2$
    for even `K`, $\frac1K\sin\frac{Kx}2/\sin\frac x2$ for odd `K`, and 1 at $x = 0$
    (equal to the sum over the `K` frequencies to ~1e-14, ``tests``).
    """
    t = np.asarray(targets, dtype=float)[:, None]
    x = (2.0 * np.pi / length) * (t - np.arange(K)[None, :] * (length / K))
    half = np.sin(0.5 * x)
    at_sample = half == 0.0  # |x| < 2 pi: only where a target is a sample
    num = np.sin(0.5 * K * x) * (np.cos(0.5 * x) if K % 2 == 0 else 1.0)
    return np.where(at_sample, 1.0, num / (K * np.where(at_sample, 1.0, half)))


def sample_state(s, X, grid: en.EnergyGrid):
    r"""$\beta$ at the nodes and $\Omega_{III}$ at the midpoints of `grid` from a dense
    state `X` `(K, 17)` on the uniform periodic grid `s = jL/K`, `(2N,)`.

    **Raises:** `ValueError` if `s` is not that grid or `X` has the wrong shape.
    """
    s, X = np.asarray(s, dtype=float), np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != st.STATE_SIZE or X.shape[0] != s.shape[0]:
        raise ValueError(f"X must have shape (len(s), 17), got {X.shape} for len(s) = {s.shape[0]}.")
    K = s.shape[0]
    if not np.allclose(s, np.arange(K) * (RING_LENGTH / K), atol=1e-12):
        raise ValueError("s must be the uniform periodic grid j L / K, j = 0..K-1 (as from dense_states).")
    Tn, Tm = _interpolation_matrices(K, grid.num_cells)
    return to_device(np.concatenate([Tn @ X[:, st.BETA], Tm @ X[:, st.OMEGA_III]]))


def _amplitude(x, grid):
    r"""$a(x) = h\sum_i[(\beta_i - \bar\beta)^2 + \Omega_{III,i}^2]$: the squared distance
    from a uniform state, which grows monotonically through the folds of a branch."""
    beta, Om3 = en.split(x, grid)
    return grid.h * (jnp.sum((beta - jnp.mean(beta)) ** 2) + jnp.sum(Om3**2))


#: the closure constraints (`stability.energy.closure`): 3 rotation, 3 translation
NUM_CLOSURE = 6


def _kkt_unknowns(y, n):
    """`(x (n,), lambda (6,), c, beta_n)` of the polish's unknowns `y` (module docstring):
    the discrete state, the closure multipliers, the phase force and `beta_n`."""
    return y[:n], y[n:n + NUM_CLOSURE], y[n + NUM_CLOSURE], y[n + NUM_CLOSURE + 1]


def _kkt_system(y, args):
    x0, t_hat, has_shift, params, grid, free_beta_n, a_target = args
    n = 2 * grid.num_cells
    x, lam, c, bn = _kkt_unknowns(y, n)
    p = RingParameters(params.Kr_bar, params.beta0, jnp.where(free_beta_n, bn, params.beta_n))
    # gradient and closure with their Jacobian from the chain structure (one Hessian of
    # ~3 ms at N = 128 instead of ~60 ms of autodiff through the chain)
    gL, g = lagrangian_gradient_and_closure(x, lam, p, grid)
    gL = gL / grid.h
    phase = jnp.where(has_shift, t_hat @ (x - x0), c)
    # fixed beta_n, or (fallback near folds) fixed amplitude with beta_n free
    last = jnp.where(free_beta_n, _amplitude(x, grid) - a_target, bn - params.beta_n)
    return jnp.concatenate([gL + c * t_hat, g, phase[None], last[None]])


class PointStability(NamedTuple):
    """Stability of one equilibrium (arrays; host values after :func:`point_stability`).

    **Attributes:** `num_unstable`; `eigenvalues` (the lowest `k`, ascending, shift
    excluded); `kkt_sampled` (stationarity residual of the sampled shooting state, before
    polish: the consistency of the two discretisations); `kkt` (after polish);
    `closure_sampled`, `closure` (max|g|); `phase_force` (`c`, ~0 on a discrete
    equilibrium); `polished` (bool: Newton converged below :data:`POLISH_TOL`);
    `shift_removed`, `shift_rayleigh` (see `kkt.SecondVariation`); `threshold`;
    `x` (the polished unknowns).
    """

    num_unstable: jax.Array
    eigenvalues: jax.Array
    kkt_sampled: jax.Array
    kkt: jax.Array
    closure_sampled: jax.Array
    closure: jax.Array
    phase_force: jax.Array
    polished: jax.Array
    shift_removed: jax.Array
    shift_rayleigh: jax.Array
    threshold: jax.Array
    beta_n_shift: jax.Array
    fixed_amplitude: jax.Array
    dbeta_n_da: jax.Array
    amplitude: jax.Array
    newton_steps: jax.Array
    x: jax.Array


def _polish_core(x0, params, grid, k, free_beta_n, a_target, frozen):
    n = 2 * grid.num_cells
    lam0 = multipliers(x0, params, grid)
    kkt0, clo0 = kkt_residual(x0, params, grid, lam0)
    t = shift_direction(x0, grid)
    has_shift = jnp.sqrt(grid.h * (t @ t)) > SHIFT_ATOL
    t_hat = jnp.where(has_shift, t / jnp.where(has_shift, jnp.linalg.norm(t), 1.0), 0.0)
    y0 = jnp.concatenate([x0, lam0, jnp.zeros((1,), x0.dtype), params.beta_n[None]])
    args = (x0, t_hat, has_shift, params, grid, free_beta_n, a_target)

    def accept(y, F):
        kkt, clo = jnp.max(jnp.abs(F[:n])), jnp.max(jnp.abs(F[n:n + NUM_CLOSURE]))
        return jnp.all(jnp.isfinite(F)) & (kkt < POLISH_TOL) & (clo < POLISH_TOL)

    # the chord method first (one KKT Jacobian, at the sampled state, which is within the
    # grid's truncation error of the discrete equilibrium), Newton where it fails: one root
    # find for both, and the KKT Jacobian at the root from the same program's one copy of
    # it (`solvers._chord_or_newton`; ~30 % less compilation, docs/stability.md)
    # `frozen`: no step (an exact discrete equilibrium, the circle: :func:`circle_spectrum`)
    y, F, Fy, steps, _ = chord_then_newton(_kkt_system, y0, args, POLISH_STEP_TOL, POLISH_STEP_TOL,
                                           POLISH_MAX_STEPS, accept, frozen)
    kkt, clo = jnp.max(jnp.abs(F[:n])), jnp.max(jnp.abs(F[n:n + NUM_CLOSURE]))
    ok = accept(y, F)
    x, lam, c, bn = _kkt_unknowns(y, n)
    # tangent of the discrete branch at fixed amplitude: d y / d a = -F_y^{-1} F_a, F_a = -e_last
    dy = jnp.linalg.solve(Fy, jnp.zeros_like(y).at[-1].set(1.0))  # e_last: the amplitude row
    dbn_da = jnp.where(free_beta_n, _kkt_unknowns(dy, n)[3], jnp.nan)
    p = RingParameters(params.Kr_bar, params.beta0, bn)
    # F_y holds the Hessian of the Lagrangian / h (its x-block: the phase term c t_hat is
    # constant in x) and the closure Jacobian (the rows of g): no second Hessian is built
    sv = second_variation(x, p, grid, lam, hessian=Fy[:n, :n], jacobian=Fy[n:n + NUM_CLOSURE, :n])
    return PointStability(sv.num_unstable, sv.eigenvalues[:k], kkt0, kkt, clo0, clo, c, ok,
                          sv.shift_removed, sv.shift_rayleigh, sv.threshold, bn - params.beta_n,
                          jnp.asarray(free_beta_n), dbn_da, _amplitude(x, grid),
                          steps, x)


_polish_and_analyse = export_jit(_polish_core)


@export_jit
def _polish_batch(x0s, params, beta_ns, a_targets, grid, k, free_beta_n, frozen):
    """:func:`_polish_core` of `B` points at once (`jax.vmap`; on the CPU backend
    `jax.lax.map`, one point after the other; `beta_ns`, `a_targets` `(B,)`): one
    compilation per chunk size, grid and `k`, for both modes and for the circle's spectrum
    (`frozen`, traced: no polish).

    On CPU the batched program deadlocked (jax 0.10.2, with
    ``--xla_cpu_multi_thread_eigen=false`` set: `dgesdd` and `dgetrf` waiting in XLA's
    pool, :func:`bistrip_jax._config.batched_lapack_safe`).  One point at a time measured
    as fast as a batch (``docs/stability.md``)."""
    one = lambda x0, bn, a: _polish_core(x0, RingParameters(params.Kr_bar, params.beta0, bn), grid, k,
                                         free_beta_n, a, frozen)
    if x0s.shape[0] == 1:  # no vmap: it would turn the `cond` of a new or the kept Jacobian into both
        return jax.tree.map(lambda v: v[None], one(x0s[0], beta_ns[0], a_targets[0]))
    if not batched_lapack_safe():
        return jax.lax.map(lambda a: one(*a), (x0s, beta_ns, a_targets))
    return jax.vmap(one)(x0s, beta_ns, a_targets)


def point_stability(x0, params: RingParameters, grid: en.EnergyGrid, k: int = 6,
                    mode: str = "auto", amplitude=None) -> PointStability:
    r"""Polish the sampled state `x0` `(2N,)` to a discrete equilibrium and count its
    unstable directions (module docstring).  One compilation per `(grid, k)` and mode.

    `mode`: `"beta_n"` (polish at the given `beta_n`), `"amplitude"` (polish at the
    amplitude $a = h\sum[(\beta_i - \bar\beta)^2 + \Omega_{III,i}^2]$ of `x0`, or `amplitude`
    if given, with `beta_n` free: regular through folds, where the grid's own fold may lie on
    the other side of the shooting point), or `"auto"` (the first, then the second if it
    fails).  In amplitude mode the tangent `dbeta_n_da` of the discrete branch is returned
    (its sign change marks the discrete fold).

    **Returns:** :class:`PointStability` with host (NumPy) values.  A failed polish is
    flagged by `polished = False` (its counts are then not to be trusted).

    **Raises:** `ValueError` for a wrong shape, `k` or `mode`.
    """
    x0 = jnp.asarray(x0, dtype=float)
    if x0.shape != (2 * grid.num_cells,):
        raise ValueError(f"x0 must have shape (2 num_cells,) = ({2 * grid.num_cells},), got {x0.shape}.")
    if not (isinstance(k, int) and 1 <= k <= 2 * grid.num_cells - 7):
        raise ValueError(f"k must be an integer in [1, 2 num_cells - 7], got {k!r}.")
    if mode not in ("auto", "beta_n", "amplitude"):
        raise ValueError(f"mode must be 'auto', 'beta_n' or 'amplitude', got {mode!r}.")
    a = _amplitude(x0, grid) if amplitude is None else jnp.asarray(amplitude, dtype=float)
    out = None
    if mode in ("auto", "beta_n"):
        out = _polish_and_analyse(x0, params, grid, k, jnp.asarray(False), a, jnp.asarray(False))
    if mode == "amplitude" or (mode == "auto" and not bool(out.polished)):
        out = _polish_and_analyse(x0, params, grid, k, jnp.asarray(True), a, jnp.asarray(False))
    return PointStability(*(np.asarray(v) for v in out))


class BranchStability(NamedTuple):
    """Per-point stability along a branch, NumPy arrays of length `P` (first axis).

    `stable = (num_unstable == 0) & polished`."""

    beta_n: np.ndarray
    num_unstable: np.ndarray
    eigenvalues: np.ndarray  # (P, k)
    kkt_sampled: np.ndarray
    kkt: np.ndarray
    phase_force: np.ndarray
    polished: np.ndarray
    shift_rayleigh: np.ndarray
    beta_n_shift: np.ndarray
    fixed_amplitude: np.ndarray
    dbeta_n_da: np.ndarray
    amplitude: np.ndarray
    newton_steps: np.ndarray
    stable: np.ndarray


#: points per batched polish in :func:`branch_stability` (fixed: one compilation serves
#: every branch; a last, shorter chunk is padded).  1 on CPU: measured (docs/stability.md),
#: chunks of 4 or 8 under `vmap` cost more per point than one point at a time (the work is
#: the dense KKT Jacobian, not dispatch, and a chunk runs Newton to its slowest point)
CHUNK_SIZE = 1


def _chunked(x0s, params, beta_ns, a_targets, grid, k, free_beta_n, chunk_size, on_chunk=None):
    """:func:`_polish_batch` over `P` points in chunks of `chunk_size` (the last one padded
    by repeating its last point), host arrays, each `(P, ...)`."""
    P, out = len(beta_ns), []
    for i in range(0, P, chunk_size):
        idx = np.minimum(np.arange(i, i + chunk_size), P - 1)
        r = _polish_batch(to_device(x0s[idx]), params, to_device(beta_ns[idx]), to_device(a_targets[idx]),
                          grid, k, to_device(free_beta_n), to_device(False))  # traced: one compilation
        m = min(chunk_size, P - i)
        out.append([np.asarray(v)[:m] for v in r])
        if on_chunk is not None:
            on_chunk(m)
    return PointStability(*(np.concatenate(c) for c in zip(*out)))


@export_jit
def _amplitudes(x0s, grid):
    """:func:`_amplitude` of each row of `x0s` `(P, 2N)`, as one program."""
    return jax.vmap(lambda x: _amplitude(x, grid))(x0s)


@export_jit
def _point_states(u, beta_n, params, shooting: Shooting, points_per_segment: int):
    p = RingParameters(params.Kr_bar, params.beta0, beta_n)
    return dense_states(shooting, shooting.unpack(u, p).nodes, p, points_per_segment)


def dense_point_states(u, beta_n, params: RingParameters, shooting: Shooting, points_per_segment: int = 16):
    """:func:`solvers.postprocess.solution_states` of one point `(u, beta_n)` as one
    exported program, the unpacking of `u` included (op by op it loads ~25 small programs
    in a new process); the same numbers bit for bit.

    **Returns:** `(s (K,), X (K, 17))`, host (NumPy) arrays.
    """
    s, X = _point_states(to_device(u, float), to_device(float(beta_n)), params, shooting, points_per_segment)
    return np.asarray(s), np.asarray(X)


def branch_points_stability(x0s, params: RingParameters, beta_ns, grid: en.EnergyGrid, k: int = 6,
                            mode: str = "auto", chunk_size: int = CHUNK_SIZE, on_chunk=None) -> PointStability:
    r""":func:`point_stability` of `P` sampled states `x0s` `(P, 2N)` at `beta_ns` `(P,)`
    (the other parameters from `params`), batched: chunks of `chunk_size` points under
    `jax.vmap`.  In mode `"auto"` the points whose polish at their `beta_n` failed are
    polished again at fixed amplitude, as a second batched pass over those points only.
    The results are those of :func:`point_stability` point by point (`tests`).
    `on_chunk(m)` is called after each chunk of the first pass with its number of points.

    **Returns:** :class:`PointStability` with NumPy arrays of first axis `P`.
    """
    x0s = np.asarray(x0s, dtype=float)
    beta_ns = np.asarray(beta_ns, dtype=float)
    P = beta_ns.shape[0]
    if x0s.shape != (P, 2 * grid.num_cells):
        raise ValueError(f"x0s must have shape (P, 2 num_cells) = ({P}, {2 * grid.num_cells}), got {x0s.shape}.")
    if not (isinstance(k, int) and 1 <= k <= 2 * grid.num_cells - 7):
        raise ValueError(f"k must be an integer in [1, 2 num_cells - 7], got {k!r}.")
    if mode not in ("auto", "beta_n", "amplitude"):
        raise ValueError(f"mode must be 'auto', 'beta_n' or 'amplitude', got {mode!r}.")
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}.")
    if P == 0:
        raise ValueError("x0s holds no point.")
    a = np.asarray(_amplitudes(to_device(x0s), grid))
    out = _chunked(x0s, params, beta_ns, a, grid, k, mode == "amplitude", chunk_size, on_chunk)
    failed = np.flatnonzero(~out.polished) if mode == "auto" else np.zeros((0,), int)
    if failed.size:
        redo = _chunked(x0s[failed], params, beta_ns[failed], a[failed], grid, k, True, chunk_size)
        out = PointStability(*(np.array(v) for v in out))  # writable copies
        for v, w in zip(out, redo):
            v[failed] = w
    return out


def branch_stability(u, beta_n, params: RingParameters, shooting: Shooting,
                     grid: en.EnergyGrid = en.EnergyGrid(128), k: int = 6,
                     points_per_segment: int = 16, mode: str = "auto", chunk_size: int = CHUNK_SIZE,
                     on_chunk=None) -> BranchStability:
    """Stability of every point of a shooting branch: `u` `(P, num_unknowns)`,
    `beta_n` `(P,)` (as in `scenes.ring.RingBranch`), batched in chunks of `chunk_size`
    points (:func:`branch_points_stability`; `on_chunk(m)` after each chunk, e.g. a progress
    bar).  Compiles once per chunk size, grid, `k` and mode; cost per point measured in
    ``docs/stability.md``.
    """
    u, beta_n = np.atleast_2d(np.asarray(u)), np.atleast_1d(np.asarray(beta_n, dtype=float))
    if u.shape[0] != beta_n.shape[0]:
        raise ValueError(f"u and beta_n must have the same number of points, got {u.shape[0]} and {beta_n.shape[0]}.")
    if beta_n.shape[0] == 0:
        z = np.zeros((0,))
        return BranchStability(beta_n, z.astype(int), np.zeros((0, k)), z, z, z, z.astype(bool), z, z,
                               z.astype(bool), z, z, z.astype(int), z.astype(bool))
    x0s = []
    for ui, bi in zip(u, beta_n):
        s, X = dense_point_states(ui, bi, params, shooting, points_per_segment)
        x0s.append(np.asarray(sample_state(s, X, grid)))
    r = branch_points_stability(np.stack(x0s), params, beta_n, grid, k, mode, chunk_size, on_chunk)
    num, pol = r.num_unstable, r.polished
    return BranchStability(beta_n, num, r.eigenvalues, r.kkt_sampled, r.kkt, r.phase_force, pol,
                           r.shift_rayleigh, r.beta_n_shift, r.fixed_amplitude, r.dbeta_n_da, r.amplitude,
                           r.newton_steps, (num == 0) & pol)


# ---------------------------------------------------------------- the circle


#: :func:`energy.circle_unknowns` as one program (`covering` traced)
_circle_state = export_jit(en.circle_unknowns)


def circle_spectrum(params: RingParameters, grid: en.EnergyGrid, k: int = 6, covering: int = 1):
    """`(num_unstable, lowest k eigenvalues)` of the circular state
    (`base_state.circular_state`, an exact discrete equilibrium: no polish), or of the
    `covering`-times covered circle (`energy.circle_unknowns`).

    The points' program (:func:`_polish_batch`) with no polish step (`frozen`): the
    second variation of the KKT Jacobian at the circle, equal to that of the chain
    Hessian to round-off (``tests``), and no program of its own to compile or load beside
    the branches' stability (the default diagram's circle: ``docs/numerics.md``).

    **Raises:** `ValueError` for a bad `k` or `covering`; `RuntimeError` if the circle's
    KKT residual is not below :data:`POLISH_TOL` (it is an exact equilibrium of the grid).
    """
    if not (isinstance(k, int) and 1 <= k <= 2 * grid.num_cells - 7):
        raise ValueError(f"k must be an integer in [1, 2 num_cells - 7], got {k!r}.")
    if not (int(covering) == covering and covering >= 1):
        raise ValueError(f"covering must be an integer >= 1, got {covering!r}.")
    x0 = np.asarray(_circle_state(params, grid, to_device(float(covering))))
    r = _polish_batch(to_device(x0[None]), params, to_device([float(params.beta_n)]), to_device(np.zeros(1)), grid, k,
                      to_device(False), to_device(True))
    r = jax.device_get(r)  # host arrays: indexing device arrays is a small program each
    if not bool(r.polished[0]):
        raise RuntimeError(f"the circle (covering {covering}) at beta_n = {float(params.beta_n)} is not a discrete "
                           f"equilibrium of the grid: KKT residual {float(r.kkt[0]):.2e} >= {POLISH_TOL:g}.")
    return int(r.num_unstable[0]), np.asarray(r.eigenvalues[0])


def circle_stable_interval(Kr_bar, beta0, grid: en.EnergyGrid, step=0.05, xtol=1e-12, covering: int = 1,
                           start=None, k: int = 6):
    r"""The interval of $\beta_n$ around `start` (default $\beta_0$) where the discrete
    circle (or the `covering`-times covered circle) is stable: from `start` the lowest
    eigenvalue is followed outwards in steps of `step` until it changes sign, and each end
    is refined by Brent's method.  No closed form is used.  An end beyond
    $|\beta_n| = \pi/2$ is `nan`.  Each evaluation is :func:`circle_spectrum` with `k`
    eigenvalues (the lowest is used; the `k` of the points' stability shares its program).

    **Returns:** `(lower, upper)`; compare with `analysis.ridge_threshold` (lower) and
    `analysis.centerline_threshold` (upper) for `n = 2`.

    **Raises:** `ValueError` for bad parameters or when the circle is not stable at `start`.
    """
    check_Kr_bar(Kr_bar)
    check_beta0(beta0)
    start = float(beta0) if start is None else float(start)
    base = RingParameters(Kr_bar, beta0, start)
    values = {}  # beta_n -> lowest eigenvalue: Brent's method asks again for the bracket's ends

    def lowest(b):
        if b not in values:
            values[b] = float(circle_spectrum(base.replace(beta_n=b), grid, k, covering)[1][0])
        return values[b]

    if lowest(start) <= 0:
        raise ValueError(f"the circle (covering {covering}) is not stable at beta_n = start = {start} on this grid.")
    ends = []
    for sign in (-1.0, 1.0):
        a = start
        while True:
            b = a + sign * step
            if abs(b) > math.pi / 2 + step:
                ends.append(float("nan"))
                break
            if lowest(b) < 0:
                ends.append(brentq(lowest, min(a, b), max(a, b), xtol=xtol))
                break
            a = b
    return ends[0], ends[1]


# ------------------------------------------------- a branch of the discrete problem alone


def discrete_ridge_branch(params: RingParameters, grid: en.EnergyGrid, amplitudes, n: int = 2, k: int = 4):
    r"""A ridge branch of the discrete problem alone (no shooting), parametrised by the
    amplitude $a$ (:func:`point_stability`, mode `"amplitude"`): seeded by the circle plus
    $\sqrt{a/\pi}\cos ns$ in $\beta$, each next point from the previous one rescaled to the
    next amplitude, `beta_n` free (starting from `params.beta_n`).  Regular through folds.

    **Returns:** `(beta_n (P,), rows)`: the discrete `beta_n` and the
    :class:`PointStability` of each amplitude (stops at the first failed polish).
    """
    amplitudes = [float(a) for a in amplitudes]
    if not amplitudes or min(amplitudes) <= 0:
        raise ValueError("amplitudes must be a non-empty sequence of numbers > 0.")
    circle = np.asarray(en.circle_unknowns(params, grid))
    N = grid.num_cells
    x = circle.copy()
    x[:N] += np.sqrt(amplitudes[0] / np.pi) * np.cos(n * grid.nodes)
    bn, a_prev, out_bn, rows = float(params.beta_n), amplitudes[0], [], []
    for a in amplitudes:
        mean = np.concatenate([np.full(N, np.mean(x[:N])), np.zeros(N)])
        guess = mean + (x - mean) * np.sqrt(a / a_prev)
        r = point_stability(guess, params.replace(beta_n=bn), grid, k, mode="amplitude", amplitude=a)
        if not bool(r.polished):
            break
        bn = bn + float(r.beta_n_shift)
        x, a_prev = np.asarray(r.x), a
        out_bn.append(bn)
        rows.append(r)
    return np.asarray(out_bn), rows
