"""The drivers of pseudo-arclength continuation of `F(u, p, args) = 0` (Keller): a host
loop over the jitted step (:func:`continue_branch`) and a fixed-shape `lax.scan` for
`jax.vmap` (:func:`continue_branch_fixed`). The step itself: module `step`.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._arrays import to_device
from .._config import check_x64
from ._algorithm import PseudoArclength
from ._branch import RESULTS, Branch, branch_from_rows
from ._problem import ContinuationProblem
from ._special_points import find_special_points
from ._step import Point, _step, no_jacobian, start_result, step


def _prepare(problem, u0, p0, alg, direction, p_bounds, tangent0, on_host=False):
    """Python-level checks and the start arrays (shared by both drivers); `on_host`: NumPy
    arrays where no input is traced (:func:`_host_start_arrays`)."""
    check_x64()
    if not isinstance(problem, ContinuationProblem):
        raise ValueError(f"problem must be a ContinuationProblem, got {type(problem).__name__}.")
    if not isinstance(alg, PseudoArclength):
        raise ValueError(f"algorithm must be a PseudoArclength, got {type(alg).__name__}.")
    for name, v in (("u0", u0), ("p0", p0)):
        dt = jnp.result_type(v)
        if jnp.issubdtype(dt, jnp.floating) and dt != jnp.float64:
            raise ValueError(f"{name} must be float64 (got {dt}); the package runs in float64.")
    if np.ndim(u0) != 1 or np.ndim(p0) != 0:
        raise ValueError(
            f"u0 must have shape (N,) and p0 be a scalar, got shapes {np.shape(u0)} and {np.shape(p0)}."
        )
    n = np.shape(u0)[0]
    if problem.residual_size is None:
        out = jax.eval_shape(problem.residual, jax.ShapeDtypeStruct((n,), jnp.float64),
                             jax.ShapeDtypeStruct((), jnp.float64), problem.args)
        shape = getattr(out, "shape", out)
    else:
        shape = (problem.residual_size,)
    if shape != (n,):
        raise ValueError(
            f"residual(u, p, args) must return shape (N,) = ({n},) for u of shape ({n},), "
            f"got {shape}. Continuation needs a square system: add "
            "a phase condition / unfolding unknown or remove a redundant equation."
        )
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}.")
    if alg.weights is not None and jnp.shape(alg.weights) != (n + 1,):
        raise ValueError(
            f"algorithm.weights must have shape (N + 1,) = ({n + 1},), got {jnp.shape(alg.weights)}."
        )
    if p_bounds is None:
        p_bounds = (-jnp.inf, jnp.inf)
    lo, hi = p_bounds
    if not isinstance(lo, jax.core.Tracer) and not isinstance(hi, jax.core.Tracer):
        if not float(lo) < float(hi):
            raise ValueError(f"p_bounds must satisfy pmin < pmax, got {p_bounds!r}.")
        bounds = np.array([lo, hi], dtype=np.float64)
    else:
        bounds = jnp.stack([jnp.asarray(lo, jnp.float64), jnp.asarray(hi, jnp.float64)])
    w = None
    if tangent0 is not None:
        if np.shape(tangent0) != (n + 1,):
            raise ValueError(
                f"tangent0 must have shape (N + 1,) = ({n + 1},) (du/ds then dp/ds), got {np.shape(tangent0)}."
            )
        w = alg.weights_for(n + 1, jnp.float64)
    if on_host and not any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves((u0, p0, bounds, tangent0, w))):
        return _host_start_arrays(u0, p0, bounds, direction, tangent0, w)
    return _start_arrays(u0, p0, bounds, direction, tangent0, w)


def _host_start_arrays(u0, p0, bounds, direction, tangent0, w):
    """:func:`_start_arrays` in NumPy (the same numbers: a concatenation and exact or
    elementwise products), for a driver on the host, which hands them to the exported step:
    no program (the jitted one is lowered and looked up at its first call in a process,
    ~0.1 s of the default diagram's start for each of its two signatures)."""
    x0 = np.concatenate([np.asarray(u0, dtype=np.float64), np.asarray(p0, dtype=np.float64)[None]])
    e_p = np.zeros(x0.shape[0])
    e_p[-1] = 1.0
    bounds = np.asarray(bounds, dtype=np.float64)
    if tangent0 is None:
        return x0, direction * e_p, e_p, bounds
    t_ref = direction * np.asarray(tangent0, dtype=np.float64)
    return x0, t_ref, np.asarray(w) * t_ref, bounds


@eqx.filter_jit
def _start_arrays(u0, p0, bounds, direction, tangent0, w):
    """`(x0, t_ref, normal, bounds)` of :func:`_prepare` as one program (op by op, ~12
    small programs to compile in a new process, or to load from the persistent cache)."""
    u0, p0 = jnp.asarray(u0, dtype=jnp.float64), jnp.asarray(p0, dtype=jnp.float64)
    x0 = jnp.concatenate([u0, p0[None]])
    e_p = jnp.zeros(x0.shape[0], dtype=jnp.float64).at[-1].set(1.0)
    if tangent0 is None:
        return x0, direction * e_p, e_p, jnp.asarray(bounds)
    t_ref = direction * jnp.asarray(tangent0, dtype=jnp.float64)
    return x0, t_ref, w * t_ref, jnp.asarray(bounds)


def continue_branch(
    problem: ContinuationProblem,
    u0,
    p0,
    algorithm: PseudoArclength,
    direction: int = 1,
    p_bounds=None,
    tangent0=None,
    callback: Callable | None = None,
    max_points: int | None = None,
    ds0=None,
    jacobian0=None,
) -> Branch:
    """Follow a branch of `F(u, p, args) = 0` from `(u0, p0)` by pseudo-arclength.

    A Python loop over one jitted step (compiled once per problem structure and
    algorithm; new `args` arrays, start points or bounds do not retrace). After the
    loop, folds and branch points are detected and located (see `special_points`).

    **Arguments:**

    - `problem`: a `ContinuationProblem`.
    - `u0`, `p0`: start guess, shape `(N,)` and scalar (float64). Corrected first: at
      fixed `p0`, or on the hyperplane through `(u0, p0)` normal to `W tangent0`.
    - `algorithm`: a `PseudoArclength`.
    - `direction`: `+1`/`-1`: initial `dp/ds` sign (or the sign applied to `tangent0`).
    - `p_bounds`: `(pmin, pmax)`; the branch stops on a bound (landed exactly by Newton
      at fixed `p`). Default unbounded.
    - `tangent0`: optional initial tangent `(du/ds, dp/ds)`, shape `(N + 1,)`; needed
      to start at a fold or at a branch point.
    - `callback`: optional `callback(index, u, p)` called with NumPy values for each
      accepted point, in order (progress bars, writing points to disk).
    - `max_points`: overrides `algorithm.max_points` (a host-loop bound: no recompilation).
    - `ds0`: overrides the first step's `algorithm.steps.ds` (traced: no recompilation),
      e.g. the last step of a branch continued in pieces.
    - `jacobian0`: optional `[F_u F_p]` at `(u0, p0)` in the form of the problem's route,
      of this problem or of a nearby one (`Branch.last_jacobian` of the piece before, on
      a coarser discretisation of the same unknowns): a corrector that reuses the
      Jacobian (chord, Broyden) then starts from it, and the start solve falls back to
      Newton where that does not converge (same compiled step).

    **Returns:** a `Branch` (NumPy arrays) with `result` the `RESULTS` reason.

    **Raises:** `ValueError` for wrong shapes/dtypes, non-square residuals, bad
    `direction`, `p_bounds`, `weights`, `tangent0` or `jacobian0`.
    """
    x0, t_ref, normal, bounds = _prepare(
        problem, u0, p0, algorithm, direction, p_bounds, tangent0, on_host=True
    )
    if jacobian0 is not None:
        _check_jacobian(problem, x0, jacobian0)
    ds0 = to_device(algorithm.steps.ds if ds0 is None else ds0, jnp.float64)
    # the arrays every step takes, on the device once (host arrays would be transferred
    # again at each step's call)
    bounds, normal, arc = to_device(bounds), to_device(normal), to_device(False)
    pt = step(problem, algorithm, x0, t_ref, ds0, bounds, to_device(True), normal, J=jacobian0)
    rows = []

    def take(pt):
        row = jax.device_get(
            (pt.x, pt.t, pt.ds_used, pt.newton_steps, pt.residual_norm, pt.sigma_min, pt.det_sign)
        )
        rows.append(row)
        if callback is not None:
            callback(len(rows) - 1, np.asarray(row[0][:-1]), float(row[0][-1]))

    if bool(pt.record):
        take(pt)
    stop = pt.stop
    if bool(stop == RESULTS.initial_point_failed):
        stop = _start_result(problem, x0, stop)
    while bool(stop == RESULTS.successful):
        if len(rows) >= (algorithm.max_points if max_points is None else max_points):
            stop = RESULTS.max_points
            break
        pt = step(
            problem, algorithm, pt.x, pt.t, pt.ds_next, bounds, arc, normal, pt.J, pt.kappa
        )
        if bool(pt.record):
            take(pt)
        stop = pt.stop

    n = x0.shape[0] - 1
    m = len(rows)
    if m:
        cols = [np.stack([np.asarray(r[k]) for r in rows]) for k in range(7)]
    else:
        cols = [
            np.zeros((0, n + 1)),
            np.zeros((0, n + 1)),
            np.zeros(0),
            np.zeros(0, dtype=np.int64),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
        ]
    xs, ts, dss, steps, res, sig, sgn = cols
    branch = branch_from_rows(xs, ts, dss, steps, res, sig, sgn, np.ones(m, dtype=bool),
                              _status_per_point(m, stop), stop)
    specials = find_special_points(problem, branch, algorithm)
    # `pt.J` is the Jacobian at the last accepted point (a step that records no point
    # keeps the one it was given)
    return eqx.tree_at(lambda b: (b.special_points, b.last_jacobian), branch,
                       (specials, pt.J if m else None), is_leaf=lambda v: v is None)


def _check_jacobian(problem, x0, J):
    """`ValueError` unless `J` has the form of `problem`'s Jacobians at `x0`."""
    want = jax.eval_shape(lambda: no_jacobian(problem, x0))
    got = jax.tree.map(lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a)), J)
    if jax.tree.structure(got) != jax.tree.structure(want) or any(
            (g.shape, g.dtype) != (w.shape, w.dtype) for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want))):
        raise ValueError(f"jacobian0 must have the form of the problem's Jacobian, {want}, got {got}.")


_start_result = eqx.filter_jit(start_result)


def _status_per_point(m, stop):
    """`successful` on every point but the last, which carries the stop reason."""
    if m == 0:
        return jax.tree_util.tree_map(lambda v: np.zeros((0,), np.asarray(v).dtype), RESULTS.successful)
    items = [RESULTS.successful] * (m - 1) + [stop]
    return jax.tree_util.tree_map(lambda *v: np.stack([np.asarray(a) for a in v]), *items)


@eqx.filter_jit
def continue_branch_fixed(
    problem: ContinuationProblem,
    u0,
    p0,
    algorithm: PseudoArclength,
    num_points: int,
    direction: int = 1,
    p_bounds=None,
    tangent0=None,
) -> Branch:
    """Fixed-shape continuation (`jax.lax.scan` of `num_points - 1` steps): runs under
    `jax.vmap` and `jax.jit`.

    Same algorithm and arguments as `continue_branch` (no callback), but every array has
    `num_points` rows: once the branch stops, later rows repeat the last valid point with
    `valid = False`, and `status` holds the stop reason. Running out of rows gives
    `result = RESULTS.max_points`. No special points are located (`special_points = ()`);
    use `first_fold`, which is also vmappable. All solves use `throw=False`, so one
    failing member of a batch does not raise for the others.

    **Arguments:** as `continue_branch`, plus `num_points` (static int >= 1).

    **Returns:** a `Branch` of JAX arrays of leading size `num_points`.
    """
    if int(num_points) < 1:
        raise ValueError(f"num_points must be an integer >= 1, got {num_points!r}.")
    x0, t_ref, normal, bounds = _prepare(
        problem, u0, p0, algorithm, direction, p_bounds, tangent0
    )
    nan = jnp.array(jnp.nan, dtype=jnp.float64)
    pt0 = Point(
        x=x0,
        t=t_ref,
        J=no_jacobian(problem, x0),
        ds_next=jnp.asarray(algorithm.steps.ds, dtype=jnp.float64),
        ds_used=nan,
        newton_steps=jnp.zeros((), dtype=jnp.int64),
        residual_norm=nan,
        sigma_min=nan,
        det_sign=nan,
        record=jnp.array(False),
        stop=RESULTS.successful,
        kappa=jnp.zeros_like(x0),
    )
    pt0 = jax.tree_util.tree_map(jnp.asarray, pt0)

    def body(carry, k):
        pt, stop = carry
        first = k == 0
        active = first | (stop == RESULTS.successful)

        def go(pt):
            return _step(problem, algorithm, pt.x, pt.t, pt.ds_next, bounds, first, normal, pt.J, pt.kappa,
                         jnp.array(False), jnp.array(False))

        def frozen(pt):
            return eqx.tree_at(lambda q: (q.record, q.stop), pt, (jnp.array(False), stop))

        new = jax.lax.cond(active, go, frozen, pt)
        # `first` is the scan's index, not batched: under `vmap` the start's residual stays
        # behind a `cond` (evaluated once, at the start)
        new_stop = jax.lax.cond(first, lambda s: start_result(problem, x0, s), lambda s: s, new.stop)
        new_stop = RESULTS.where(active, new_stop, stop)
        row = (new.x, new.t, new.ds_used, new.newton_steps, new.residual_norm,
               new.sigma_min, new.det_sign, new.record & active, new_stop)
        return (new, new_stop), row

    (_, stop), rows = jax.lax.scan(
        body, (pt0, RESULTS.successful), jnp.arange(int(num_points))
    )
    xs, ts, dss, steps, res, sig, sgn, valid, status = rows
    result = RESULTS.where(stop == RESULTS.successful, RESULTS.max_points, stop)
    return branch_from_rows(xs, ts, dss, steps, res, sig, sgn, valid, status, result)
