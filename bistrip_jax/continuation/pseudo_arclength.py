r"""Pseudo-arclength continuation of `F(u, p, args) = 0` (Keller), on optimistix Newton.

With `x = (u, p)` in `R^{N+1}` and `W = diag(weights)`:

- predictor: `x_pred = x_k + ds t_k`, `t_k` the unit (`t^T W t = 1`) null vector of
  `J = [F_u F_p]`, oriented so that `t_k^T W t_{k-1} > 0`;
- corrector: `optimistix.Newton` on `[F(x); t_k^T W (x - x_pred)] = 0`, or
  (`corrector="chord"`) `optimistix.Chord` with the fixed matrix `[J_k; t_k^T W]`, where
  `J_k` is the Jacobian at `x_k` that the tangent already needed: each corrector step is
  then one residual evaluation and one triangular solve instead of one Jacobian;
- acceptance: Newton converged, `max|F| <= residual_tol` (checked by us), finite,
  `|x - x_pred|_W <= max_corrector_distance * ds`, and the new tangent turned by less
  than `arccos(min_tangent_cos)`; otherwise `ds` is halved and the step retried, and the
  branch stops when `ds < ds_min`;
- step growth: `ds *= step_growth` (up to `ds_max`) after a corrector of at most
  `easy_newton_steps` steps.

The weighted norm is the fix for unknowns of very different scales (`DESIGN.md`:
`dLambda_+/dbeta_n ~ -600`): with weights `w_i ~ 1/scale_i^2` a step of length `ds`
moves every scaled unknown by `O(ds)`.

Only forward-mode AD is used (`jax.jacfwd`, and `jax.linearize` inside
`optimistix.Newton`).
"""

import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._config import check_x64
from .._export_cache import export_jit
from .branch import STOP, Branch
from .problem import (
    ContinuationProblem,
    accepted,
    all_finite,
    branch_test_functions,
    corrector,
    tangent,
    wnorm,
)


class PseudoArclength(eqx.Module):
    """Pseudo-arclength continuation with adaptive steps (the algorithm object).

    **Arguments:**

    - `ds`: initial arclength step (weighted norm). `ds_min`, `ds_max`: bounds on it.
    - `max_points`: most points of a branch from `continue_branch` (start included).
    - `newton_rtol`, `newton_atol`: optimistix Newton tolerances (step `<= atol + rtol
      |x|` and max-norm of the previous residual `<= atol`).
    - `newton_max_steps`: Newton iterations per corrector.
    - `corrector`: `"newton"` (default) or `"chord"` (module docstring): one Jacobian per
      point instead of one per Newton step, at the price of linear convergence (more, but
      cheap, steps; at most `chord_max_steps`).
    - `residual_tol`: a point is accepted only if `max|F| <=` this at the returned
      point (default: `newton_atol`).
    - `weights`: `W = diag(weights)`, shape `(N + 1,)` (last entry for `p`), positive;
      default all ones. Choose `w_i ~ 1 / (typical size of du_i/dp)^2`.
    - `step_growth`, `easy_newton_steps`: grow `ds` by this factor after a corrector
      that took at most this many steps (optimistix counts the confirming step: an
      exact guess takes 2, a quadratic convergence from a 1e-2 guess to 1e-12 takes 4).
    - `min_tangent_cos`: reject a step whose tangent turns by more than `arccos` of it.
    - `max_corrector_distance`: reject a step whose corrector moved farther than this
      times `ds` from the predictor.
    - `detect_branch_points`: compute `sigma_min` and `det_sign` at each point (one SVD
      and one LU per point) and look for branch points; `detect_folds`: look for folds.
    - `null_rtol`: relative tolerance for a singular value to count as zero (branch
      point acceptance, null-space dimension).
    - `dip_ratio`: a sampled local minimum of `sigma_min` is a branch-point candidate
      when it is below `dip_ratio` times the larger of its two neighbours.
    - `locate_rtol`, `locate_atol`, `locate_max_steps`: tolerances of the golden-section
      search used to locate branch points.

    **Raises:** `ValueError` for non-positive steps or tolerances, `ds` outside
    `[ds_min, ds_max]`, or non-positive weights.
    """

    ds: float = 1e-2
    ds_min: float = 1e-8
    ds_max: float = 1e-1
    max_points: int = eqx.field(default=1000, static=True)
    newton_rtol: float = 1e-10
    newton_atol: float = 1e-10
    newton_max_steps: int = eqx.field(default=20, static=True)
    corrector: str = eqx.field(default="newton", static=True)
    chord_max_steps: int = eqx.field(default=40, static=True)
    residual_tol: float | None = None
    weights: Float[Array, " N1"] | None = None
    step_growth: float = 1.5
    easy_newton_steps: int = 4
    min_tangent_cos: float = 0.8
    max_corrector_distance: float = 1.0
    detect_folds: bool = eqx.field(default=True, static=True)
    detect_branch_points: bool = eqx.field(default=True, static=True)
    null_rtol: float = 1e-6
    dip_ratio: float = 0.5
    locate_rtol: float = 1e-13
    locate_atol: float = 1e-14
    locate_max_steps: int = eqx.field(default=200, static=True)

    def __check_init__(self):
        for name in (
            "ds",
            "ds_min",
            "ds_max",
            "newton_rtol",
            "newton_atol",
            "null_rtol",
            "locate_atol",
            "max_corrector_distance",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"PseudoArclength: {name} must be a finite number > 0, got {v!r}.")
        if not (self.ds_min <= self.ds <= self.ds_max):
            raise ValueError(
                "PseudoArclength: need ds_min <= ds <= ds_max, got "
                f"ds_min={self.ds_min!r}, ds={self.ds!r}, ds_max={self.ds_max!r}."
            )
        if self.residual_tol is not None and not self.residual_tol > 0:
            raise ValueError(f"PseudoArclength: residual_tol must be > 0, got {self.residual_tol!r}.")
        if self.step_growth < 1:
            raise ValueError(f"PseudoArclength: step_growth must be >= 1, got {self.step_growth!r}.")
        if self.corrector not in ("newton", "chord"):
            raise ValueError(f"PseudoArclength: corrector must be 'newton' or 'chord', got {self.corrector!r}.")
        if self.max_points < 1 or self.newton_max_steps < 1 or self.chord_max_steps < 1:
            raise ValueError(
                "PseudoArclength: max_points, newton_max_steps and chord_max_steps must be >= 1, "
                f"got {self.max_points!r}, {self.newton_max_steps!r} and {self.chord_max_steps!r}."
            )
        if not (-1 <= self.min_tangent_cos < 1):
            raise ValueError(
                f"PseudoArclength: min_tangent_cos must lie in [-1, 1), got {self.min_tangent_cos!r}."
            )
        if self.weights is not None and not isinstance(self.weights, jax.core.Tracer):
            w = np.asarray(self.weights)
            if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ValueError(
                    "PseudoArclength: weights must be a 1-D array of finite positive "
                    f"numbers of shape (N + 1,), got {w!r}."
                )


class _Point(eqx.Module):
    """One step's outcome (internal; the jitted step returns it)."""

    x: Float[Array, " N1"]
    t: Float[Array, " N1"]
    J: Float[Array, "N N1"]  # [F_u F_p] at x (the chord corrector's matrix for the next step)
    ds_next: Float[Array, ""]
    ds_used: Float[Array, ""]
    newton_steps: Int[Array, ""]
    residual_norm: Float[Array, ""]
    sigma_min: Float[Array, ""]
    det_sign: Float[Array, ""]
    record: Bool[Array, ""]
    stop: STOP


def _weights(alg, n1, dtype):
    if alg.weights is None:
        return jnp.ones(n1, dtype=dtype)
    return jnp.asarray(alg.weights, dtype=dtype)


def _step(problem, alg, x, t, ds, bounds, start, normal0, J):
    """One point of a branch: the single jitted function of a continuation.

    - `start = False`: one accepted pseudo-arclength step from `(x, t)` with step
      halving from `ds`; a step past a bound of `bounds` is followed by a landing solve
      at fixed `p` on the bound (same corrector, other hyperplane).
    - `start = True`: solve on the hyperplane `normal0 . (y - x) = 0` from `x`, tangent
      oriented along `t` (start point, switched point, or a probe when locating branch
      points).

    Both modes are one `while_loop` around one corrector, so a whole branch compiles a
    single Newton solve. `start` is traced: starting does not retrace.

    Chord corrector (`alg.corrector == "chord"`): a pseudo-arclength step first tries
    the chord method with `J`, the Jacobian at `x` (the previous step's tangent computed
    it); if that fails, half the step (chord again) while the half is at least `alg.ds`,
    else the same step with Newton, and if that fails too, half the step (chord first
    again).  A start solve uses Newton (`J` is then unused): a start guess
    can be far from the branch, where the chord method diverges (measured on the ring's
    branch switch: NaN after 6 chord steps where Newton converges in 5).

    **Returns:** a `_Point`; `record` says whether `x` is a new point of the branch.
    """
    n1 = x.shape[0]
    w = _weights(alg, n1, x.dtype)
    e_p = jnp.zeros(n1, dtype=x.dtype).at[-1].set(1.0)
    p_lo, p_hi = bounds[0], bounds[1]
    start = jnp.asarray(start, dtype=bool)
    # modes: 0 pseudo-arclength, 1 landing on a bound, 2 hyperplane solve (start)
    mode0 = jnp.where(start, 2, 0)

    chord = alg.corrector == "chord"
    J_x = J

    def attempt(mode, ds, x_land, use_chord):
        is_arc = mode == 0
        x_pred = jnp.where(is_arc, x + ds * t, jnp.where(mode == 1, x_land, x))
        normal = jnp.where(is_arc, w * t, jnp.where(mode == 1, e_p, normal0))
        if chord:
            def corrected(Jx):
                xc, sc, conv = corrector(problem, alg, x_pred, normal, x_pred, Jx)
                return xc, jnp.asarray(sc, dtype=jnp.asarray(0).dtype), conv

            xn, steps, converged = jax.lax.cond(use_chord, corrected, lambda _: corrected(None), J)
        else:
            xn, steps, converged = corrector(problem, alg, x_pred, normal, x_pred)
        # the residual at xn comes with the tangent's Jacobian (one forward pass)
        tn, Jn, Fn = tangent(problem, xn, t, w)
        res, ok = accepted(alg, xn, Fn, normal, x_pred, converged)
        ok = ok & all_finite(tn)
        arc_ok = (jnp.sum(w * tn * t) >= alg.min_tangent_cos) & (
            wnorm(w, xn - x_pred) <= alg.max_corrector_distance * ds
        )
        ok = ok & (arc_ok | ~is_arc)
        return xn, tn, Jn, res, jnp.asarray(steps), ok

    def cond(carry):
        return ~carry["done"]

    def body(c):
        mode, ds = c["mode"], c["ds"]
        use_chord = c["use_chord"]
        xn, tn, J, res, steps, ok = attempt(mode, ds, c["x_land"], use_chord)
        is_arc = mode == 0
        # chord failed: a shorter step with the chord again while it is at least the initial
        # step `alg.ds`, else the same step with Newton (measured on the ridge branch as beta
        # localises, Tsit5 32 x 64: a Newton step 1.2-2.3 s, a failed chord 0.15 s and a
        # chord step 0.2-0.3 s, so two half steps cost a third of one Newton step)
        fallback = ~ok & use_chord & (~is_arc | (0.5 * ds < alg.ds))
        past = is_arc & ok & ((xn[-1] > p_hi) | (xn[-1] < p_lo))
        pb = jnp.where(xn[-1] > p_hi, p_hi, p_lo)
        theta = (pb - x[-1]) / jnp.where(past, xn[-1] - x[-1], 1.0)
        x_land = (x + theta * (xn - x)).at[-1].set(pb)
        retry = is_arc & ~ok & (0.5 * ds >= alg.ds_min) & ~fallback
        return dict(
            mode=jnp.where(past, 1, mode),
            ds=jnp.where(retry, 0.5 * ds, ds),
            x_land=jnp.where(past, x_land, c["x_land"]),
            past=c["past"] | past,
            done=~(retry | past | fallback),
            use_chord=jnp.asarray(chord) & ~fallback,
            by_chord=use_chord,
            xn=xn,
            tn=tn,
            J=J,
            res=res,
            steps=steps,
            ok=ok,
        )

    # placeholders of attempt's outputs (xn, tn, J, res, steps): built directly, since
    # jax.eval_shape(attempt) would trace the whole corrector and tangent a second time
    # (measured: about half of the step's trace time, which a warm run pays too)
    zeros = [jnp.zeros(n1, x.dtype), jnp.zeros(n1, x.dtype), jnp.zeros((n1 - 1, n1), x.dtype),
             jnp.zeros((), x.dtype), jnp.zeros((), jnp.asarray(0).dtype)]
    init = dict(
        mode=mode0,
        ds=jnp.asarray(ds, dtype=x.dtype),
        x_land=x,
        past=jnp.array(False),
        done=jnp.array(False),
        use_chord=jnp.asarray(chord) & ~start,
        by_chord=jnp.array(False),
        xn=zeros[0],
        tn=zeros[1],
        J=zeros[2],
        res=zeros[3],
        steps=zeros[4],
        ok=jnp.array(False),
    )
    c = jax.lax.while_loop(cond, body, init)
    xn, tn, J, ok, past = c["xn"], c["tn"], c["J"], c["ok"], c["past"]
    sig, sgn = branch_test_functions(J, tn, w, alg.detect_branch_points)

    outside = (xn[-1] < p_lo) | (xn[-1] > p_hi)
    finite0 = all_finite(problem.F(x))
    stop_start = STOP.where(ok, STOP.running, STOP.initial_point_failed)
    stop_start = STOP.where(~finite0, STOP.nonfinite, stop_start)
    stop_start = STOP.where(ok & outside, STOP.p_bound, stop_start)
    stop_arc = STOP.where(ok | past, STOP.running, STOP.step_too_small)
    stop_arc = STOP.where(past, STOP.p_bound, stop_arc)
    stop = STOP.where(start, stop_start, stop_arc)
    record = ok & jnp.where(start, ~outside, True)
    stop = STOP.where(record & (stop == STOP.running) & problem.stop(xn), STOP.stop_condition, stop)
    if problem.stop_at_turn is not None:
        turned = record & ~start & (tn[-1] * t[-1] < 0)
        stop = STOP.where(turned & (stop == STOP.running) & problem.stop_turn(xn), STOP.stop_condition, stop)

    ds_ok = c["ds"]
    easy = c["steps"] <= alg.easy_newton_steps
    ds_next = jnp.where(easy, jnp.minimum(ds_ok * alg.step_growth, alg.ds_max), ds_ok)
    if chord:
        # accepted by the Newton fallback: the step was past the chord's basin, so the next
        # one is shorter (a failed chord costs chord_max_steps residuals for nothing)
        ds_next = jnp.where(c["by_chord"], ds_next,
                            jnp.maximum(ds_ok / alg.step_growth, alg.ds_min))
    ds_next = jnp.where(start, jnp.asarray(alg.ds, dtype=x.dtype), ds_next)
    return _Point(
        x=jnp.where(record, xn, x),
        t=jnp.where(record, tn, t),
        J=jnp.where(record, J, J_x),
        ds_next=ds_next,
        ds_used=jnp.where(start, 0.0, ds_ok),
        newton_steps=c["steps"],
        residual_norm=c["res"],
        sigma_min=sig,
        det_sign=sgn,
        record=record,
        stop=stop,
    )


_step_compiled = export_jit(_step)


def no_jacobian(x):
    """The placeholder `J` of a step that has no Jacobian at `x` yet, `(N, N + 1)` zeros."""
    return jnp.zeros((x.shape[0] - 1, x.shape[0]), dtype=x.dtype)


def _step_jit(problem, alg, x, t, ds, bounds, start, normal0, J=None):
    """The jitted :func:`_step`; `J`: the Jacobian at `x` for the chord corrector of a
    pseudo-arclength step, or `None` for a start solve (same compiled code either way)."""
    J = no_jacobian(x) if J is None else J
    return _step_compiled(problem, alg, x, t, ds, bounds, start, normal0, J)


def _prepare(problem, u0, p0, alg, direction, p_bounds, tangent0):
    """Python-level checks and the start arrays (shared by both drivers)."""
    check_x64()
    if not isinstance(problem, ContinuationProblem):
        raise ValueError(f"problem must be a ContinuationProblem, got {type(problem).__name__}.")
    if not isinstance(alg, PseudoArclength):
        raise ValueError(f"algorithm must be a PseudoArclength, got {type(alg).__name__}.")
    for name, v in (("u0", u0), ("p0", p0)):
        dt = jnp.result_type(v)
        if jnp.issubdtype(dt, jnp.floating) and dt != jnp.float64:
            raise ValueError(f"{name} must be float64 (got {dt}); the package runs in float64.")
    u0 = jnp.asarray(u0, dtype=jnp.float64)
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    if u0.ndim != 1 or p0.ndim != 0:
        raise ValueError(
            f"u0 must have shape (N,) and p0 be a scalar, got shapes {u0.shape} and {p0.shape}."
        )
    n = u0.shape[0]
    out = jax.eval_shape(problem.residual, u0, p0, problem.args)
    if getattr(out, "shape", None) != (n,):
        raise ValueError(
            f"residual(u, p, args) must return shape (N,) = ({n},) for u of shape ({n},), "
            f"got {getattr(out, 'shape', out)}. Continuation needs a square system: add "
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
    bounds = jnp.stack([jnp.asarray(lo, jnp.float64), jnp.asarray(hi, jnp.float64)])
    x0 = jnp.concatenate([u0, p0[None]])
    e_p = jnp.zeros(n + 1, dtype=jnp.float64).at[-1].set(1.0)
    if tangent0 is None:
        t_ref = direction * e_p
        normal = e_p
    else:
        t_ref = jnp.asarray(tangent0, dtype=jnp.float64)
        if t_ref.shape != (n + 1,):
            raise ValueError(
                f"tangent0 must have shape (N + 1,) = ({n + 1},) (du/ds then dp/ds), got {t_ref.shape}."
            )
        t_ref = direction * t_ref
        w = _weights(alg, n + 1, jnp.float64)
        normal = w * t_ref
    return x0, t_ref, normal, bounds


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

    **Returns:** a `Branch` (NumPy arrays) with `result` the `STOP` reason.

    **Raises:** `ValueError` for wrong shapes/dtypes, non-square residuals, bad
    `direction`, `p_bounds`, `weights` or `tangent0`.
    """
    x0, t_ref, normal, bounds = _prepare(
        problem, u0, p0, algorithm, direction, p_bounds, tangent0
    )
    ds0 = jnp.asarray(algorithm.ds, dtype=jnp.float64)
    pt = _step_jit(problem, algorithm, x0, t_ref, ds0, bounds, jnp.array(True), normal)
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
    while bool(stop == STOP.running):
        if len(rows) >= (algorithm.max_points if max_points is None else max_points):
            stop = STOP.max_points
            break
        pt = _step_jit(
            problem, algorithm, pt.x, pt.t, pt.ds_next, bounds, jnp.array(False), normal, pt.J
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
    stop_np = stop
    branch = Branch(
        u=xs[:, :-1],
        p=xs[:, -1],
        tangents=ts,
        ds=dss,
        newton_steps=steps,
        residual_norm=res,
        sigma_min=sig,
        det_sign=sgn,
        valid=np.ones(m, dtype=bool),
        status=_status_per_point(m, stop_np),
        result=stop_np,
    )
    from .special_points import find_special_points

    specials = find_special_points(problem, branch, algorithm)
    return eqx.tree_at(lambda b: b.special_points, branch, specials)


def _status_per_point(m, stop):
    """`running` on every point but the last, which carries the stop reason."""
    if m == 0:
        return jax.tree_util.tree_map(lambda v: np.zeros((0,), np.asarray(v).dtype), STOP.running)
    items = [STOP.running] * (m - 1) + [stop]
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
    `result = STOP.max_points`. No special points are located (`special_points = ()`);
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
    pt0 = _Point(
        x=x0,
        t=t_ref,
        J=no_jacobian(x0),
        ds_next=jnp.asarray(algorithm.ds, dtype=jnp.float64),
        ds_used=nan,
        newton_steps=jnp.zeros((), dtype=jnp.int64),
        residual_norm=nan,
        sigma_min=nan,
        det_sign=nan,
        record=jnp.array(False),
        stop=STOP.running,
    )
    pt0 = jax.tree_util.tree_map(jnp.asarray, pt0)

    def body(carry, k):
        pt, stop = carry
        first = k == 0
        active = first | (stop == STOP.running)

        def go(pt):
            return _step(problem, algorithm, pt.x, pt.t, pt.ds_next, bounds, first, normal, pt.J)

        def frozen(pt):
            return eqx.tree_at(lambda q: (q.record, q.stop), pt, (jnp.array(False), stop))

        new = jax.lax.cond(active, go, frozen, pt)
        new_stop = STOP.where(active, new.stop, stop)
        row = (new.x, new.t, new.ds_used, new.newton_steps, new.residual_norm,
               new.sigma_min, new.det_sign, new.record & active, new_stop)
        return (new, new_stop), row

    (_, stop), rows = jax.lax.scan(
        body, (pt0, STOP.running), jnp.arange(int(num_points))
    )
    xs, ts, dss, steps, res, sig, sgn, valid, status = rows
    result = STOP.where(stop == STOP.running, STOP.max_points, stop)
    return Branch(
        u=xs[:, :-1],
        p=xs[:, -1],
        tangents=ts,
        ds=dss,
        newton_steps=steps,
        residual_norm=res,
        sigma_min=sig,
        det_sign=sgn,
        valid=valid,
        status=status,
        result=result,
    )
