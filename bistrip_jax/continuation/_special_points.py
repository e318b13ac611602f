r"""Folds and branch points along a branch: detection, location, null vectors.

**Folds** (limit points, `dp/ds = 0`). Detected by a sign change of the `p`-component of
the oriented tangent between consecutive points (:func:`branch.fold_mask`); located as
the zero of that component along the branch: each probe solves the bordered
pseudo-arclength system on a hyperplane between the two bracketing points, with its
tangent from the bordered solve (accurate in `p` to the square of the error in
arclength).  No second derivatives of `F` are needed (on the ring, 1000+ unknowns through
diffrax, the augmented system `F = 0, F_u v = 0` costs minutes of compilation and run
time, against a few probes).  The search has two drivers over the same probe:

- :func:`locate_fold` (traced, vmappable: :func:`first_fold` and the window map), by
  `optimistix.Bisection`;
- a host loop of the same step, exported and compiled once for the continuation
  (:func:`find_special_points`, called by `continue_branch` and so by the diagram), by
  Brent's method: nothing new to compile on a large problem.

Both drivers find the zero of one function, `dp/ds` of :func:`fold_probe` (the
continuation's step in start mode on a hyperplane across the branch), so a fold of the
diagram and a fold of the window map are the same condition solved by the same probe.

**Branch points** (`J = [F_u F_p]` loses rank). Test function: `sigma_min`, the smallest
singular value of `J W^{-1/2}`, which vanishes at branch points but not at folds (where
only `F_u` is singular). It is not signed by the bordered determinant because that sign
is meaningless for ill-conditioned problems and does not change at double (O(2)) points;
instead two detectors propose candidates:

- a sign change of `det [[J], [(W t)^T]]` between points `i, i+1` (sign by `slogdet`,
  never the magnitude): the classic simple-branch-point test;
- a sampled local minimum of `sigma_min` at point `i` that dips below
  `dip_ratio * max(neighbours)`: catches double points, where the determinant's sign
  does not change.

Each candidate is located by a golden-section search (a host loop whose probes are the
continuation's own jitted step, so nothing new is compiled) for the minimum of
`sigma_min` along the bracketing piece of the branch, parameterised by
arclength `s` from the first bracketing point (`x(s)` = pseudo-arclength corrector from
`x_a + s t_a`). This works for simple and for multiple points alike (Moore's augmented
system is singular at double points) and needs no derivative of an SVD. A candidate is
kept only if, at the minimiser, `sigma_min <= null_rtol * sigma_max` (largest singular
value of `J W^{-1/2}` at the bracketing and located points): candidates from meaningless
determinant signs or shallow minima are discarded. `sigma_min` is V-shaped (`|s - s*|`)
at a transversal crossing, and golden search converges linearly to such a kink, so the
location is limited by `locate_atol` in `s`, not by `sqrt(eps)`.

At the located point the SVD of `F_u` gives the singular values, the null-space dimension
(number below `null_rtol` times the local scale) and the left/right null vectors.

On the structured route (:class:`BlockJacobian`, no matrix formed, so no SVD)
`sigma_min` comes from inverse iteration with the factorisation of a bordered matrix with
the same singular values (:meth:`BlockJacobian.test_functions`), so both detectors apply: a
dip is located by the same golden search, a sign change by bisection of the sign along the
same probes (`scipy.optimize.bisect` to `locate_atol` in arclength); either is kept when
the smallest singular value of the bordered, scaled Jacobian at the located point is below
`null_rtol` times its largest (:meth:`BlockJacobian.branch_point_vectors`, inverse
iteration on three vectors, which also gives the null space's dimension, up to 2, and its
vectors).
"""

import math
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from scipy.optimize import bisect, brentq
from jaxtyping import Array, Bool, Float, Int

from .._arrays import to_device
from .._export_cache import export_jit
from ._algorithm import PseudoArclength
from ._branch import Branch, SpecialPoint, fold_mask
from ._problem import ContinuationProblem, host_wdot, host_wnorm, tangent, wdot
from ._step import _step, hyperplane_solve, no_jacobian


class FoldPoint(eqx.Module):
    """A fold located by `first_fold` (JAX arrays; vmappable).

    **Fields:** `u` `(N,)`, `p`, `null_vector` `(N,)` (the `u` part of the unit tangent
    at the fold, where `dp/ds = 0`: a null vector of `F_u`, `|v| = 1`), `found` (a sign
    change of `dp/ds` exists among valid points), `located` (found and
    :func:`locate_fold` converged), `index` (the fold lies between points `index` and
    `index + 1`).
    """

    u: Float[Array, " N"]
    p: Float[Array, ""]
    null_vector: Float[Array, " N"]
    found: Bool[Array, ""]
    located: Bool[Array, ""]
    index: Int[Array, ""]


def fold_probe(problem, algorithm, xa, ta, s):
    """The probe of every fold search: the point of the branch on the hyperplane
    `(W t_a)^T (x - x_a - s t_a) = 0` and its tangent, by the continuation's own step in
    start mode (:func:`step._step`: Newton, then the bordered tangent oriented along `t_a`).

    **Returns:** a `Point`; the fold is where `Point.t[-1]` (`dp/ds`) vanishes.
    """
    w = algorithm.weights_for(xa.shape[0], xa.dtype)
    x0 = xa + s * ta
    ds0 = jnp.asarray(algorithm.steps.ds, dtype=xa.dtype)
    free = jnp.asarray([-jnp.inf, jnp.inf], dtype=xa.dtype)
    return _step(problem, algorithm, x0, ta, ds0, free, jnp.array(True), w * ta, no_jacobian(problem, x0),
                 jnp.zeros_like(x0), jnp.array(False), jnp.array(False))


def locate_fold(problem, algorithm, xa, ta, xb, tb, *, atol, max_steps):
    """The fold between branch points `xa` and `xb` as the zero of `dp/ds` along the
    branch (traced; vmappable).

    Each probe at arclength `s` is :func:`fold_probe`; `optimistix.Bisection` finds the
    root of its `dp/ds` in `s` in `[0, t_a^T W (x_b - x_a)]`, to `atol` (`p` near a fold
    is `p* - c (s - s*)^2`: an error `e` in `s` costs `c e^2` in `p`).

    **Arguments:** `xa`, `xb`: consecutive branch points `(u, p)` that bracket the fold;
    `ta`, `tb`: their tangents; `atol`: bisection tolerance in `s`; `max_steps`:
    bisection steps (static).

    **Returns:** `(x, ok)`: the located point and whether every solve succeeded.
    """
    w = algorithm.weights_for(xa.shape[0], xa.dtype)
    tpa, tpb = ta[-1], tb[-1]
    S_len = wdot(w, ta, xb - xa)
    S_safe = jnp.where(S_len > 0, S_len, 1.0)
    slope = (tpa - tpb) / S_safe
    slope = jnp.where(slope != 0, slope, 1.0)

    def g(s, _):
        pt = fold_probe(problem, algorithm, xa, ta, s)
        return jnp.where(pt.record, -pt.t[-1] / slope, jnp.nan)

    solver = optx.Bisection(rtol=0.0, atol=atol, flip=False)
    sol = optx.root_find(g, solver, 0.5 * S_safe, options=dict(lower=0.0, upper=S_safe),
                         max_steps=max_steps, throw=False)
    pt = fold_probe(problem, algorithm, xa, ta, sol.value)
    x = pt.x
    ok = pt.record & (sol.result == optx.RESULTS.successful) & (S_len > 0) & jnp.all(jnp.isfinite(x))
    return x, ok


@export_jit
def _jacobian(problem, x):
    return problem.jacobian(x)


@export_jit
def _fold_vectors(problem, x, t_ref, w):
    """A fold's tangent and unit right and left null vectors of `F_u` `(N, 1)` without an
    SVD (the block route): the tangent's `u` part (`dp/ds = 0` there) and
    `BlockJacobian.left_null_vector`."""
    t, J, _ = tangent(problem, x, t_ref, w)
    v = t[:-1] / jnp.linalg.norm(t[:-1])
    return t, v[:, None], problem.linear_algebra.left_null_vector(J, w * t)[:, None]


def _host_info(problem, x, t_ref, w, neighbours, J=None, sigma=True, null_rtol=None):
    """Host-side SVD data at `x` (`J`: the Jacobian there if known, else computed):
    `(t, U, S, Vt, fu_scale, sig_J, sig_scale)` (`sigma=False`, at a fold: `sig_J`,
    `sig_scale` `None`, one SVD less at `x` and at each neighbour, 43 ms for `536 x 537`,
    and the tangent from the bordered solve instead of an SVD of `J`, 7 against 100 ms,
    one core).

    `t`: unit tangent (null vector of `J`, sign along `t_ref`); `U, S, Vt`: SVD of
    `F_u`; `fu_scale`: largest singular value of `F_u` at `x` and `neighbours` (without
    neighbours: of `J` at `x`, which a fold does not make small, where `F_u` may be all
    null: one unknown; with `sigma=False` a value between bounds of it that counts the
    same singular values of `F_u` below `null_rtol` times it,
    :func:`_largest_singular_value_for`); `sig_J`: singular values of `J W^{-1/2}`;
    `sig_scale`: their largest at `x` and `neighbours`.
    """
    sqw = np.sqrt(w)
    J = np.asarray(_jacobian(problem, jnp.asarray(x)) if J is None else J)
    U, S, Vt = np.linalg.svd(J[:, :-1])
    if sigma:  # a branch point: the bordered matrix is singular there, the SVD's null vector
        _, SJ, VJt = np.linalg.svd(J, full_matrices=True)
        t = VJt[-1]
    else:
        t = _bordered_tangent(J, t_ref, w)
        t = np.linalg.svd(J, full_matrices=True)[2][-1] if t is None else t
    t = -t if host_wdot(w, t, t_ref) < 0 else t
    t = t / host_wnorm(w, t)
    sig_J = np.linalg.svd(J / sqw[None, :], compute_uv=False) if sigma else None
    fu_scale, sig_scale = (S[0] if S.size else 0.0), (sig_J[0] if sigma else None)
    if not neighbours:
        fu_scale = max(fu_scale, SJ[0]) if sigma else _largest_singular_value_for(J, S, null_rtol)
    for y in neighbours:
        Jy = np.asarray(_jacobian(problem, jnp.asarray(y)))
        fu_scale = max(fu_scale, np.linalg.svd(Jy[:, :-1], compute_uv=False)[0])
        if sigma:
            sig_scale = max(sig_scale, np.linalg.svd(Jy / sqw[None, :], compute_uv=False)[0])
    return t, U, S, Vt, fu_scale, sig_J, sig_scale


#: a bordered tangent solve whose solution is longer than this (in the weighted norm, for a
#: unit `t_ref`) is taken for singular: `t_ref` is then nearly normal to `J`'s null space
SINGULAR_BORDER = 1e8


def _bordered_tangent(J, t_ref, w):
    """The null vector of `J` `(N, N + 1)` (NumPy) from the bordered solve
    `[[J], [(W t_ref)^T]] t = e_{N+1}`, as the continuation's tangent (a fold's `J` has
    full rank, and `t_ref`, a neighbour's tangent, is close to its null vector), or `None`
    where that matrix is singular or nearly so (`|t|_W > SINGULAR_BORDER |t_ref|_W`)."""
    rhs = np.zeros(J.shape[1])
    rhs[-1] = 1.0
    try:
        t = np.linalg.solve(np.vstack([J, w * t_ref]), rhs)
    except np.linalg.LinAlgError:
        return None
    length, ref = host_wnorm(w, t), host_wnorm(w, t_ref)
    return t if np.all(np.isfinite(t)) and length <= SINGULAR_BORDER * ref else None


def _largest_singular_value_for(J, S, rtol=None):
    """A scale for the null-space count of `F_u` (the first `N` columns of `J`, singular
    values `S`): the largest singular value of `J` lies between `max(S_0, |F_p|)` and
    `sqrt(S_0^2 + |F_p|^2)`, and where both bounds count the same values of `S` below
    `rtol` times them, the lower one counts as the exact value would (the count grows with
    the scale); else (or without `rtol`) that exact value, from the singular values of
    `J`."""
    s0, fp = (S[0] if S.size else 0.0), float(np.linalg.norm(J[:, -1]))
    lo, hi = max(s0, fp), math.hypot(s0, fp)
    if rtol is not None and np.sum(S <= rtol * lo) == np.sum(S <= rtol * hi):
        return lo
    return float(np.linalg.svd(J, compute_uv=False)[0])


def _golden(f, a, b, rtol, atol, max_steps):
    """Golden-section search for a minimum of `f` on `[a, b]` (host loop of jitted
    probes). Returns the best abscissa seen."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(max_steps):
        if abs(b - a) <= atol + rtol * max(abs(a), abs(b)):
            break
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return c if fc < fd else d


def _line_probes(problem, alg, xa, ta, xb, w):
    """The probes of the host searches between branch points `xa` and `xb` (folds and
    branch points): at arclength `s` the continuation's own jitted step in hyperplane mode,
    the corrector on `t_a^T W (x - x_a - s t_a) = 0` from `x_a + s t_a`.

    **Returns:** `(probe, (lo, hi), S)`: `probe(s)` a `Point`; the bracket of `s`, from 0
    to `S = t_a^T W (x_b - x_a)`, where `x_b` lies.
    """
    S_len = host_wdot(w, ta, xb - xa)
    wt, tj = to_device(w * ta), to_device(ta)

    def probe(s):
        return hyperplane_solve(problem, alg, to_device(xa + s * ta), tj, wt)

    return probe, (min(0.0, S_len), max(0.0, S_len)), S_len


def _host_rtol(detection) -> float:
    """The relative tolerance in `s` of the host root searches (`scipy.optimize`'s floor
    of 4 eps)."""
    return max(detection.locate_rtol, 4 * np.finfo(float).eps)


def _locate_branch_point(problem, alg, xa, ta, xb, w):
    """Minimum of `sigma_min(J W^{-1/2})` along the branch from `xa` (towards `xb`).

    Each probe is the continuation's own jitted step in hyperplane mode: the corrector
    on `t_a^T W (x - x_a - s t_a) = 0`, which also returns `sigma_min` at the point.

    **Returns:** `(x, ok, sigma_min)` at the minimiser.
    """
    probe, (lo, hi), _ = _line_probes(problem, alg, xa, ta, xb, w)

    def f(s):
        pt = probe(s)
        sig = float(pt.sigma_min)
        return sig if (bool(pt.record) and math.isfinite(sig)) else math.inf

    d = alg.detection
    s = _golden(f, lo, hi, d.locate_rtol, d.locate_atol, d.locate_max_steps)
    pt = probe(s)
    return np.asarray(pt.x), bool(pt.record), float(pt.sigma_min)


def _locate_branch_point_by_sign(problem, alg, xa, ta, xb, w):
    """The sign change of `det [[J], [(W t)^T]]` along the branch from `xa` (towards
    `xb`), by bisection over the probes of :func:`_locate_branch_point` (the structured
    route's sign changes: a sign needs no convergence of an iteration).

    **Returns:** `(x, ok)` at the located point.
    """
    probe, (lo, hi), _ = _line_probes(problem, alg, xa, ta, xb, w)

    def sign(s):
        pt = probe(s)
        if not bool(pt.record):
            raise _ProbeFailed(s)
        return float(pt.det_sign)

    d = alg.detection
    try:
        pt = probe(bisect(sign, lo, hi, xtol=d.locate_atol, rtol=_host_rtol(d), maxiter=d.locate_max_steps))
    except (_ProbeFailed, RuntimeError, ValueError):
        return np.asarray(xb), False
    return (np.asarray(pt.x), True) if bool(pt.record) else (np.asarray(xb), False)


@export_jit
def _branch_point_vectors(problem, x, t_ref, w):
    """The tangent at a located branch point and the route's
    `branch_point_vectors` (the structured route: singular values and vectors without
    an SVD)."""
    t, J, _ = tangent(problem, x, t_ref, w)
    return (t, *problem.linear_algebra.branch_point_vectors(J, t, w))


def _branch_point_at(problem, alg, X, T, sig, sgn, i0, i1, w, how):
    """A candidate between points `i0, i1`, found by `how` (`"det_sign"` or
    `"sigma_min"`), located and checked on the problem's route.

    **Returns:** `None` (not a branch point) or `(x, t, S, null_dim, right, left,
    test_values)`.
    """
    det = alg.detection
    if problem.linear_algebra.forms_matrix:
        x, ok, s_loc = _locate_branch_point(problem, alg, X[i0], T[i0], X[i1], w)
        if not ok:
            return None
        t, U, S, Vt, fu_scale, _, s_scale = _host_info(problem, x, T[i0], w, (X[i0], X[i1]))
        if not s_loc <= det.null_rtol * s_scale:
            return None
        null_dim, right, left = _null_info(U, S, Vt, fu_scale, det.null_rtol)
        return x, t, S, null_dim, right, left, np.array([sig[i0], sig[i1], float(s_loc)])
    dip = how == "sigma_min"
    if dip:  # a dip (a double point too): the minimum, as on the dense route
        x, ok, s_loc = _locate_branch_point(problem, alg, X[i0], T[i0], X[i1], w)
    else:  # the sign change, by bisection
        x, ok = _locate_branch_point_by_sign(problem, alg, X[i0], T[i0], X[i1], w)
    if not ok:
        return None
    t, S, V, Y = (np.asarray(a) for a in _branch_point_vectors(
        problem, jnp.asarray(x), jnp.asarray(T[i0]), jnp.asarray(w)))
    if not S[-1] <= det.null_rtol:
        return None
    null_dim, right, left = _bordered_null_vectors(S, V, Y, t, det.null_rtol)
    test_values = np.array([sig[i0], sig[i1], s_loc] if dip else [sgn[i0], sgn[i1], S[-1]])
    return x, t, S, null_dim, right, left, test_values


def _bordered_null_vectors(S, V, Y, t, null_rtol):
    """The null-space dimension and the unit null vectors of `F_u` (right, `(N, d)`) and
    of `J^T` (left) from the structured route's singular data at a branch point
    (:meth:`BlockJacobian.branch_point_vectors`): the `d` values below `null_rtol`, their
    vectors `V` with the tangent `t` span the null space of `J`, whose vectors with no `p`
    component are those of `F_u`; their left vectors `Y` without the border's row are
    those of `J^T`."""
    null_dim = int(np.sum(S <= null_rtol))
    d = max(null_dim, 1)
    basis = np.column_stack([t, V[:, ::-1][:, :d]])  # t, then the smallest values' vectors
    c = basis[-1]  # their p components
    if np.linalg.norm(c) > 0:
        coeffs = np.linalg.svd(c[None, :])[2][1:].T  # (d + 1, d): the combinations with no p
        right = (basis @ coeffs)[:-1]
    else:  # every vector lies at fixed p
        right = basis[:-1, 1:]
    right = np.linalg.qr(right)[0]
    left = np.linalg.qr(Y[:-1, ::-1][:, :d])[0]
    return null_dim, right, left


def _locate_fold_along_branch(problem, alg, xa, ta, xb, w, tb=None):
    """The fold between `xa` and `xb` as the zero of `dp/ds` along the branch.

    Each probe is the continuation's own jitted step in hyperplane mode (the bordered
    pseudo-arclength system on `t_a^T W (x - x_a - s t_a) = 0`), which returns the point
    and its tangent from the bordered solve; Brent's method finds the `s` where the
    tangent's `p` component vanishes.  Near a fold `p(s) = p* - c (s - s*)^2 / 2`, so an
    error `e` in `s` moves `p` by only `c e^2 / 2`, and a probe of slope `t_p` lies
    `t_p^2 / (2 c)` below `p*`: the search stops at `Detection.locate_atol` in `s`, or at
    the first probe where that estimate is at most `Detection.locate_ptol` (measured on the
    default ring's 3-covered circle: 2 probes instead of 11, where the probes' `dp/ds` is
    round-off of ~1e-6 within 1e-6 of the turn and Brent's bracket shrinks by bisection;
    ``docs/numerics.md``).  This reuses the compiled step (no second derivatives, no new
    compilation): the host driver of :func:`locate_fold`'s search.

    The ends of the bracket are the branch points themselves: `xa` (tangent `ta`) at
    `s = 0`, and `xb`, which lies on the hyperplane of `s = t_a^T W (x_b - x_a)`, with its
    tangent `tb` (oriented along `ta`, as a probe's is) when given, so they are not solved
    again (two Newton solves saved per fold).

    A probe that does not converge (next to a branch point on the branch, where the turn
    of a covered circle lies) ends the search where the best probe so far pins the turn
    (:func:`_best_probe`); else the search goes on in the part of the bracket beside it
    that holds the sign change (:func:`_bracket_beside`), at most :data:`FOLD_RESTARTS`
    times, and the turn is not located where no such part is found (unless the probes
    beside the failed one pin it) or the restarts run out.

    **Returns:** `(x, ok, J)`: `J` the Jacobian `[F_u F_p]` at `x` that the step computed
    there, or `None` where `x` is not a probe's (the fallback of :func:`_best_probe`).
    """
    line, (a, b), S_len = _line_probes(problem, alg, xa, ta, xb, w)
    cache = {0.0: _Known(np.asarray(xa), np.asarray(ta))}
    if tb is not None:
        cache[S_len] = _Known(np.asarray(xb), np.asarray(tb))

    # Newton probes even with the chord corrector: with the chord matrix of xa, the probes
    # next to the default scene's 3-covered circle (a branch point, where the hyperplane
    # also cuts the covered-circle family) converged onto that family and put the turning
    # point at beta_n = 1.269431, past the branch's own largest beta_n 1.269180
    def probe(s):
        if s not in cache:
            cache[s] = line(s)
        return cache[s]

    def tp(s):
        pt = probe(s)
        if not bool(pt.record):
            raise _ProbeFailed(s)
        return float(np.asarray(pt.t)[-1])  # on the host: indexing the device array is a program

    d = alg.detection
    try:
        fa, fb = tp(a), tp(b)
    except _ProbeFailed:
        return (*_best_probe(cache, a, b, xb), None)
    if fa * fb > 0:
        return np.asarray(xb), False, None
    curvature = _turn_curvature(fa, fb, a, b)

    def tp_or_pinned(s):
        slope = tp(s)
        if d.locate_ptol > 0 and _turn_gap(slope, curvature) <= d.locate_ptol:
            raise _Pinned(s)
        return slope

    lo, hi = a, b
    for _ in range(1 + FOLD_RESTARTS):
        try:
            root = brentq(tp_or_pinned, lo, hi, xtol=d.locate_atol, rtol=_host_rtol(d), maxiter=d.locate_max_steps)
        except _Pinned as pinned:
            root = pinned.s
        except _ProbeFailed as failed:  # the search goes on beside the probe that failed
            x, ok = _best_probe(cache, a, b, xb)
            if ok:
                return x, True, None
            bracket = _bracket_beside(tp, failed.s, lo, hi)
            if bracket is None:  # the probes beside it judged too
                return (*_best_probe(cache, a, b, xb), None)
            lo, hi = bracket
            continue
        except (RuntimeError, ValueError):
            break
        pt = probe(root)
        return np.asarray(pt.x), True, getattr(pt, "J", None)
    return (*_best_probe(cache, a, b, xb), None)


#: a fold search whose probe did not converge goes on beside it this many times
FOLD_RESTARTS = 3
#: where a probe of the fold search did not converge, the probes beside it: the first that
#: converges on either side at these fractions of the bracket.  Next to a branch point on
#: the branch (the ring's 5-covered circle at `Kr_bar = 400`, `beta0 = 0.8`, `n = 3`, the
#: turn 7e-5 in `s` from it, the bracket 0.21) Newton failed at every probe within 1e-5
#: in `s` (5e-5 of the bracket) of the branch point and at none 1e-4 (5e-4) away.
FOLD_NUDGES = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)


def _bracket_beside(tp, s, lo, hi):
    """A bracket of the turn inside `(lo, hi)` that keeps off `s`, where a probe did not
    converge: on each side of `s` the nearest probe at `s -+ f (hi - lo)`, `f` in
    :data:`FOLD_NUDGES`, that converges; `[lo, left]` or `[right, hi]`, whichever holds the
    sign change of `tp`, or `None` (no probe converged on the side of the sign change, or
    the turn lies between the two: then :func:`_best_probe` judges the probes)."""
    f_lo, f_hi = tp(lo), tp(hi)

    def nearest(side):
        for f in FOLD_NUDGES:
            x = s + side * f * (hi - lo)
            if not lo < x < hi:
                return None
            try:
                return x, tp(x)
            except _ProbeFailed:
                continue
        return None

    left = nearest(-1)
    if left is not None and f_lo * left[1] <= 0:
        return lo, left[0]
    right = nearest(+1)  # the sign change lies to the right of `left`
    if right is not None and right[1] * f_hi <= 0:
        return right[0], hi
    return None


class _Pinned(Exception):
    """A probe of the fold search at `s` pins `p` to `Detection.locate_ptol`."""

    def __init__(self, s):
        super().__init__(s)
        self.s = s


def _turn_curvature(tp_a, tp_b, a, b) -> float:
    """`c = |dt_p/ds|` across the bracket `[a, b]` of a turn, from the slopes `t_p` at its
    ends (`p(s) = p* - c (s - s*)^2 / 2` there); `0` for an empty bracket."""
    return abs(tp_a - tp_b) / (b - a) if b > a else 0.0


def _turn_gap(tp, curvature) -> float:
    """How far below the turn `p*` a probe of slope `tp` lies: `tp^2 / (2 c)` (infinite
    without a curvature)."""
    return tp**2 / (2.0 * curvature) if curvature > 0 else math.inf


class _Known(NamedTuple):
    """A point of the branch itself, standing in for a probe at the bracket's ends."""

    x: np.ndarray
    t: np.ndarray
    record: bool = True


#: a fold search cut short by a failed probe still counts as located when its best probe
#: puts p within this of the turning point (estimate below)
FOLD_P_TOL = 1e-10


def _best_probe(cache, a, b, xb):
    """The fallback of :func:`_locate_fold_along_branch` when a probe fails (measured next
    to the 3-covered circle, a branch point: Newton's step criterion stalls one probe
    1e-8 from an earlier one whose `dp/ds` was already 8.7e-8, against 2.5e-3 at the
    bracket's ends).  Near the turn `p(s) = p* - c (s - s*)^2 / 2`, so a probe with slope
    `t_p` lies `t_p^2 / (2 c)` below `p*`, with `c` estimated from the bracket's ends; the
    best successful probe is accepted when that is below :data:`FOLD_P_TOL`.

    **Returns:** `(x, located)`."""
    done = {s: pt for s, pt in cache.items() if bool(pt.record)}
    if a not in done or b not in done or b == a:
        return np.asarray(xb), False
    c = _turn_curvature(float(done[a].t[-1]), float(done[b].t[-1]), a, b)
    s_best = min(done, key=lambda s: abs(float(done[s].t[-1])))
    if _turn_gap(float(done[s_best].t[-1]), c) <= FOLD_P_TOL:
        return np.asarray(done[s_best].x), True
    return np.asarray(xb), False


class _ProbeFailed(Exception):
    """A probe at `s` did not converge."""

    def __init__(self, s):
        super().__init__(s)
        self.s = s


def _null_info(U, S, Vt, scale, rtol):
    null_dim = int(np.sum(S <= rtol * float(scale)))
    k = max(null_dim, 1)
    right = Vt[::-1][:k].T.copy()
    left = U[:, ::-1][:, :k].copy()
    return null_dim, right, left


def find_special_points(
    problem: ContinuationProblem, branch: Branch, algorithm: PseudoArclength
) -> tuple:
    """Detect and locate folds and branch points along a (host-side) branch.

    Called by `continue_branch`; exposed for re-analysis with other tolerances.

    **Arguments:** the problem and algorithm the branch was computed with, and a
    `Branch` from `continue_branch` (NumPy arrays).

    **Returns:** a tuple of `SpecialPoint`, sorted along the branch.
    """
    valid = np.asarray(branch.valid, dtype=bool)
    X = np.concatenate([np.asarray(branch.u), np.asarray(branch.p)[:, None]], axis=1)[valid]
    T = np.asarray(branch.tangents)[valid]
    m = X.shape[0]
    if m < 2:
        return ()
    out = []
    w = np.asarray(algorithm.weights_for(X.shape[1], jnp.float64))
    det = algorithm.detection
    if det.folds:
        tp = T[:, -1]
        for i in np.nonzero(fold_mask(tp, np.ones(m, dtype=bool)))[0]:
            x, ok, J = _locate_fold_along_branch(problem, algorithm, X[i], T[i], X[i + 1], w, T[i + 1])
            if problem.linear_algebra.forms_matrix:
                # the located probe's own Jacobian (no program of its own to compile, no
                # Jacobians of the neighbours: the scale of F_u then comes from J at the fold)
                neighbours = () if J is not None else (X[i], X[i + 1])
                t, U, S, Vt, scale, _, _ = _host_info(problem, x, T[i], w, neighbours, J, sigma=False,
                                                      null_rtol=det.null_rtol)
                null_dim, right, left = _null_info(U, S, Vt, scale, det.null_rtol)
            else:
                t, right, left = (np.asarray(a) for a in _fold_vectors(problem, jnp.asarray(x), jnp.asarray(T[i]),
                                                                        jnp.asarray(w)))
                S, null_dim = np.zeros(0), 1
            out.append(
                SpecialPoint(
                    kind="fold",
                    index=int(i),
                    u=x[:-1],
                    p=float(x[-1]),
                    located=bool(ok),
                    detected_by="tangent_p",
                    test_values=np.array([tp[i], tp[i + 1], 0.0]),
                    singular_values=np.asarray(S),
                    null_dim=null_dim,
                    right_null_vectors=right,
                    left_null_vectors=left,
                    tangent=np.asarray(t),
                )
            )
    if det.branch_points:
        sig = np.asarray(branch.sigma_min)[valid]
        sgn = np.asarray(branch.det_sign)[valid]
        cands = [(int(i), int(i) + 1, "det_sign") for i in np.nonzero(sgn[:-1] * sgn[1:] < 0)[0]]
        for i in range(1, m - 1):
            nb = max(sig[i - 1], sig[i + 1])
            if sig[i] < sig[i - 1] and sig[i] <= sig[i + 1] and sig[i] < det.dip_ratio * nb:
                cands.append((i - 1, i + 1, "sigma_min"))
        found, bps = [], []
        for i0, i1, how in sorted(cands):
            found_here = _branch_point_at(problem, algorithm, X, T, sig, sgn, i0, i1, w, how)
            if found_here is None:
                continue
            x, t, S, null_dim, right, left, test_values = found_here
            dup = [k for k, y in enumerate(found) if host_wnorm(w, x - y) <= 1e-6]
            if dup:
                k = dup[0]
                if how not in bps[k].detected_by:
                    bps[k] = eqx.tree_at(lambda q: q.detected_by, bps[k], bps[k].detected_by + "+" + how)
                continue
            found.append(x)
            bps.append(
                SpecialPoint(
                    kind="branch_point",
                    index=i0,
                    u=x[:-1],
                    p=float(x[-1]),
                    located=True,
                    detected_by=how,
                    test_values=test_values,
                    singular_values=np.asarray(S),
                    null_dim=null_dim,
                    right_null_vectors=right,
                    left_null_vectors=left,
                    tangent=np.asarray(t),
                )
            )
        out.extend(bps)
    return tuple(sorted(out, key=lambda s: s.index))


@eqx.filter_jit
def first_fold(
    problem: ContinuationProblem, branch: Branch, algorithm: PseudoArclength
) -> FoldPoint:
    """Locate the first fold of a fixed-shape branch (vmappable, `throw=False`).

    The first sign change of `dp/ds` between consecutive valid points (:func:`fold_mask`),
    then :func:`locate_fold` to `algorithm.detection.locate_atol` in arclength.

    **Arguments:** a problem, a `Branch` from `continue_branch_fixed` (or
    `continue_branch`), and the algorithm it was computed with.

    **Returns:** a `FoldPoint`; read `found` and `located` before using `u, p`.
    """
    X = jnp.concatenate([branch.u, branch.p[:, None]], axis=1)
    T = branch.tangents
    mask = fold_mask(T[:, -1], branch.valid)
    found = jnp.any(mask)
    i = jnp.argmax(mask)
    d = algorithm.detection
    x, ok = locate_fold(problem, algorithm, X[i], T[i], X[i + 1], T[i + 1],
                        atol=d.locate_atol, max_steps=d.locate_max_steps)
    t, _, _ = tangent(problem, x, T[i], algorithm.weights_for(x.shape[0], x.dtype))
    v = t[:-1] / jnp.linalg.norm(t[:-1])
    return FoldPoint(
        u=x[:-1], p=x[-1], null_vector=v, found=found, located=found & ok, index=i
    )
