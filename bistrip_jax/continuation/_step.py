r"""One step of pseudo-arclength continuation: the single jitted function of a branch.

With `x = (u, p)` in `R^{N+1}` and `W = diag(weights)`:

- predictor: `x_pred = x_k + ds t_k`, `t_k` the unit (`t^T W t = 1`) null vector of
  `J = [F_u F_p]`, oriented so that `t_k^T W t_{k-1} > 0`; the corrector starts there
  (`StepControl.predictor = "tangent"`) or at `x_pred + ds^2 kappa_k / 2`
  (`"quadratic"`), `kappa_k = (t_k - t_{k-1}) / ds_{k-1}` (`Point.kappa`);
- corrector: the algorithm's `AbstractCorrector` on `[F(x); t_k^T W (x - x_pred)] = 0`:
  `NewtonCorrector`, or `ChordCorrector` / `BroydenCorrector` with the fixed first
  matrix `[J_k; t_k^T W]`, where `J_k` is the Jacobian at `x_k` that the tangent already
  needed: each corrector step is then one residual evaluation and one triangular solve
  instead of one Jacobian (Broyden adds rank-one secant updates of that matrix);
- acceptance: the corrector converged, `max|F| <= residual_tol` (checked by us),
  finite, `|x - x_pred|_W <= max_corrector_distance * ds`, and the new tangent turned by
  less than `arccos(min_tangent_cos)`; otherwise `ds` is halved and the step retried, and
  the branch stops when `ds < ds_min`;
- step growth: `ds *= step_growth` (up to `ds_max`) after a corrector of at most
  `easy_newton_steps` steps.

The weighted norm is the fix for unknowns of very different scales (`DESIGN.md`:
`dLambda_+/dbeta_n ~ -600`): with weights `w_i ~ 1/scale_i^2` a step of length `ds`
moves every scaled unknown by `O(ds)`.

Only forward-mode AD is used (`jax.jacfwd` or `jax.linearize`, inside the corrector's root
find), with the transpose of the linearisation on the block route.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PyTree

from .._arrays import host_zeros, to_device
from .._export_cache import export_jit
from ._branch import RESULTS
from ._problem import accepted, all_finite, branch_test_functions, tangent_from_jacobian, wnorm


class StepMode(eqx.Enumeration):
    """What the corrector of one attempt solves."""

    arc = "pseudo-arclength step: on the hyperplane normal to W t through x + ds t"
    landing = "landing on a bound of p: at fixed p, from the interpolated crossing"
    start = "start solve: on the hyperplane normal0 . (y - x) = 0 through x"


class _Attempt(eqx.Module):
    """One corrector attempt's outcome."""

    x: Float[Array, " N1"]
    t: Float[Array, " N1"]
    J: PyTree  # [F_u F_p] at x, from the tangent's linearisation, in the route's form
    residual_norm: Float[Array, ""]
    steps: Int[Array, ""]
    ok: Bool[Array, ""]

    @classmethod
    def placeholder(cls, problem, n1, dtype):
        """Zeros of an attempt's shapes, built directly: `jax.eval_shape` of the attempt
        would trace the whole corrector and tangent a second time (measured: about half of
        the step's trace time, which a warm run pays too)."""
        return cls(x=jnp.zeros(n1, dtype), t=jnp.zeros(n1, dtype), J=problem.linear_algebra.zeros(n1, dtype),
                   residual_norm=jnp.zeros((), dtype), steps=jnp.zeros((), jnp.asarray(0).dtype),
                   ok=jnp.array(False))


class _StepState(eqx.Module):
    """The carry of the step's `while_loop`.

    `mode`: the next attempt's `StepMode`; `ds`: its step; `x_land`: the landing guess
    (mode `landing`); `past`: a step went past a bound; `done`: stop the loop;
    `use_jacobian`: the next attempt iterates with the previous point's Jacobian (a
    corrector with `reuses_jacobian`); `by_jacobian`: the last attempt did; `last`: the
    last attempt.
    """

    mode: StepMode
    ds: Float[Array, ""]
    x_land: Float[Array, " N1"]
    past: Bool[Array, ""]
    done: Bool[Array, ""]
    use_jacobian: Bool[Array, ""]
    by_jacobian: Bool[Array, ""]
    last: _Attempt


class Point(eqx.Module):
    """One step's outcome (the jitted step returns it).

    `x`, `t`, `J`: the point, its tangent and its Jacobian `[F_u F_p]` in the form of the
    problem's route (the chord corrector's matrix for the next step); `record`: whether
    `x` is a new point of the branch; `stop`: a `RESULTS`; `kappa`: `(t - t_prev) / ds`,
    the branch's curvature estimate at `x` for the next step's quadratic predictor (zeros
    at a start point; the input's where no point was recorded).
    """

    x: Float[Array, " N1"]
    t: Float[Array, " N1"]
    J: PyTree
    ds_next: Float[Array, ""]
    ds_used: Float[Array, ""]
    newton_steps: Int[Array, ""]
    residual_norm: Float[Array, ""]
    sigma_min: Float[Array, ""]
    det_sign: Float[Array, ""]
    record: Bool[Array, ""]
    stop: RESULTS
    kappa: Float[Array, " N1"]


def _step(problem, alg, x, t, ds, bounds, start, normal0, J, kappa, start_with_jacobian, evaluate):
    """One point of a branch: the single jitted function of a continuation.

    - `start = False`: one accepted pseudo-arclength step from `(x, t)` with step
      halving from `ds`; a step past a bound of `bounds` is followed by a landing solve
      at fixed `p` on the bound (same corrector, other hyperplane).
    - `start = True`: solve on the hyperplane `normal0 . (y - x) = 0` from `x`, tangent
      oriented along `t` (start point, switched point, or a probe when locating special
      points).  With `start_with_jacobian` (traced), a corrector that reuses the
      Jacobian first iterates with `J` (a Jacobian at `x` of a nearby problem, e.g. a
      coarser discretisation of the same unknowns) and falls back to Newton.
    - `evaluate` (traced, with `start`): no step; the point's `J` is the Jacobian at `x`
      (the corrector's evaluation at its first iterate, :func:`jacobian_at`), the rest
      is that of a failed start.

    Every mode is one `while_loop` around one corrector, so a whole branch compiles a
    single Newton solve. `start` is traced: starting does not retrace.

    A corrector that reuses the Jacobian (`ChordCorrector`): a pseudo-arclength step
    first tries the chord method with `J`, the Jacobian at `x` (the previous step's
    tangent computed it); if that fails, half the step (chord again) while the half is at
    least `steps.ds`, else the same step with Newton, and if that fails too, half the step
    (chord first again).  A start solve uses Newton (`J` is then unused) unless
    `start_with_jacobian`: a start guess can be far from the branch, where the chord
    method diverges (measured on the ring's branch switch: NaN after 6 chord steps where
    Newton converges in 5).

    **Returns:** a `Point`.
    """
    n1 = x.shape[0]
    w = alg.weights_for(n1, x.dtype)
    e_p = jnp.zeros(n1, dtype=x.dtype).at[-1].set(1.0)
    p_lo, p_hi = bounds[0], bounds[1]
    evaluate = jnp.asarray(evaluate, dtype=bool)
    start = jnp.asarray(start, dtype=bool) | evaluate
    sc = alg.steps
    reuse = alg.corrector.reuses_jacobian
    quadratic = sc.predictor == "quadratic"
    kappa = jnp.where(start, 0.0, kappa)
    J_x = J

    def attempt(mode, ds, x_land, use_jacobian):
        is_arc = mode == StepMode.arc
        x_pred = jnp.where(is_arc, x + ds * t, jnp.where(mode == StepMode.landing, x_land, x))
        normal = jnp.where(is_arc, w * t, jnp.where(mode == StepMode.landing, e_p, normal0))
        x_guess = x_pred + jnp.where(is_arc, 0.5 * ds**2, 0.0) * kappa if quadratic else x_pred
        # the corrector ends with the residual and Jacobian at its root (its last evaluation,
        # the tangent's Jacobian); one that did not converge is rejected whatever its residual
        c = alg.corrector.correct(problem, alg.newton, x_guess, normal, x_pred, J, use_jacobian, evaluate)
        xn, steps, converged, Jn = c.x, c.num_steps, c.converged, c.jacobian
        # a step's tangent solves with the corrector's last bordered matrix, [J; (W t)^T]
        # (its factorisation at xn); a start's or a landing's borders it with W t itself
        tn = jax.lax.cond(
            converged, lambda: tangent_from_jacobian(problem, Jn, t, w, t_lu=jax.lax.cond(
                is_arc, lambda: problem.linear_algebra.solve(c.factorisation, e_p),
                lambda: problem.linear_algebra.bordered_solve(Jn, w * t, e_p))),
            lambda: t)
        Fn = jnp.where(converged, c.residual, jnp.inf)
        res, ok = accepted(alg.newton, xn, Fn, normal, x_pred, converged)
        ok = ok & all_finite(tn)
        arc_ok = (jnp.sum(w * tn * t) >= sc.min_tangent_cos) & (
            wnorm(w, xn - x_pred) <= sc.max_corrector_distance * ds
        )
        ok = ok & (arc_ok | ~is_arc)
        return _Attempt(x=xn, t=tn, J=Jn, residual_norm=res, steps=jnp.asarray(steps), ok=ok)

    def cond(c: _StepState):
        return ~c.done

    def body(c: _StepState):
        mode, ds = c.mode, c.ds
        a = attempt(mode, ds, c.x_land, c.use_jacobian)
        xn, ok = a.x, a.ok
        is_arc = mode == StepMode.arc
        # the chord failed: a shorter step with the chord again while it is at least the
        # initial step `steps.ds`, else the same step with Newton (measured on the ridge
        # branch as beta localises, Tsit5 32 x 64: a Newton step 1.2-2.3 s, a failed chord
        # 0.15 s and a chord step 0.2-0.3 s, so two half steps cost a third of one Newton step)
        fallback = ~ok & c.use_jacobian & (~is_arc | (0.5 * ds < sc.ds))
        past = is_arc & ok & ((xn[-1] > p_hi) | (xn[-1] < p_lo))
        pb = jnp.where(xn[-1] > p_hi, p_hi, p_lo)
        theta = (pb - x[-1]) / jnp.where(past, xn[-1] - x[-1], 1.0)
        x_land = (x + theta * (xn - x)).at[-1].set(pb)
        retry = is_arc & ~ok & (0.5 * ds >= sc.ds_min) & ~fallback
        return _StepState(
            mode=StepMode.where(past, StepMode.landing, mode),
            ds=jnp.where(retry, 0.5 * ds, ds),
            x_land=jnp.where(past, x_land, c.x_land),
            past=c.past | past,
            done=~(retry | past | fallback),
            use_jacobian=jnp.asarray(reuse) & ~fallback,
            by_jacobian=c.use_jacobian,
            last=a,
        )

    init = _StepState(
        mode=StepMode.where(start, StepMode.start, StepMode.arc),
        ds=jnp.asarray(ds, dtype=x.dtype),
        x_land=x,
        past=jnp.array(False),
        done=jnp.array(False),
        use_jacobian=jnp.asarray(reuse) & (~start | jnp.asarray(start_with_jacobian, dtype=bool)),
        by_jacobian=jnp.array(False),
        last=_Attempt.placeholder(problem, n1, x.dtype),
    )
    c = jax.lax.while_loop(cond, body, init)
    a = c.last
    xn, tn, ok, past = a.x, a.t, a.ok, c.past
    sig, sgn = branch_test_functions(problem, a.J, tn, w, alg.detection.branch_points)

    outside = (xn[-1] < p_lo) | (xn[-1] > p_hi)
    # a failed start is `initial_point_failed`; `start_result` tells a non-finite start apart
    stop_start = RESULTS.where(ok, RESULTS.successful, RESULTS.initial_point_failed)
    stop_start = RESULTS.where(ok & outside, RESULTS.p_bound, stop_start)
    stop_arc = RESULTS.where(ok | past, RESULTS.successful, RESULTS.step_too_small)
    stop_arc = RESULTS.where(past, RESULTS.p_bound, stop_arc)
    stop = RESULTS.where(start, stop_start, stop_arc)
    record = ok & jnp.where(start, ~outside, True)
    stop = RESULTS.where(record & (stop == RESULTS.successful) & problem.stop(xn), RESULTS.stop_condition, stop)
    if problem.stop_at_turn is not None:
        turned = record & ~start & (tn[-1] * t[-1] < 0)
        stop = RESULTS.where(turned & (stop == RESULTS.successful) & problem.stop_turn(xn), RESULTS.stop_condition, stop)

    ds_ok = c.ds
    easy = a.steps <= sc.easy_newton_steps
    ds_next = jnp.where(easy, jnp.minimum(ds_ok * sc.step_growth, sc.ds_max), ds_ok)
    if reuse:
        # accepted by the Newton fallback: the step was past the chord's basin, so the next
        # one is shorter (a failed chord costs its max_steps residuals for nothing)
        ds_next = jnp.where(c.by_jacobian, ds_next, jnp.maximum(ds_ok / sc.step_growth, sc.ds_min))
    ds_next = jnp.where(start, jnp.asarray(ds, dtype=x.dtype), ds_next)  # a start: the step it was given
    return Point(
        x=jnp.where(record, xn, x),
        t=jnp.where(record, tn, t),
        J=jax.tree.map(lambda a, b: jnp.where(record | evaluate, a, b), a.J, J_x),
        ds_next=ds_next,
        ds_used=jnp.where(start, 0.0, ds_ok),
        newton_steps=a.steps,
        residual_norm=a.residual_norm,
        sigma_min=sig,
        det_sign=sgn,
        record=record,
        stop=stop,
        kappa=jnp.where(record & ~start & ~past, (tn - t) / ds_ok, jnp.where(record, 0.0, kappa)),
    )


_step_compiled = export_jit(_step)


def start_result(problem, x0, stop):
    """The reason a start solve from `x0` stopped: `stop` (a `RESULTS`, the step's), or
    `nonfinite` where the start failed and the residual at `x0` itself is not finite.
    Traced (vmappable); the step does not evaluate that residual (one copy of the
    residual's integration less in its program), so a failed start asks for it here."""
    failed = stop == RESULTS.initial_point_failed
    finite = jax.lax.cond(failed, lambda x: all_finite(problem.F(x)), lambda x: jnp.array(True), x0)
    return RESULTS.where(failed & ~finite, RESULTS.nonfinite, stop)


def no_jacobian(problem, x):
    """The placeholder `J` of a step that has no Jacobian at `x` yet: zeros in the form of
    the problem's route (dense: `(N, N + 1)`)."""
    return problem.linear_algebra.zeros(x.shape[0], x.dtype)


def step(problem, alg, x, t, ds, bounds, start, normal0, J=None, kappa=None, evaluate=False) -> Point:
    """The jitted :func:`_step` (exported and cached); `J`: the Jacobian at `x` for a
    corrector that reuses it, or `None` (zeros; same compiled code either way).  A start
    solve (`start` true) given `J` iterates with it first; `evaluate`: no step, the
    Jacobian at `x` (:func:`_step`; the same compiled code)."""
    start_with_jacobian = to_device(J is not None)
    # zeros on the host: the exported step transfers them (eager zeros are a program each)
    J = host_zeros(lambda: no_jacobian(problem, x)) if J is None else J
    kappa = np.zeros(jnp.shape(x), jnp.result_type(x)) if kappa is None else kappa
    return _step_compiled(problem, alg, x, t, ds, bounds, start, normal0, J, kappa, start_with_jacobian,
                          to_device(evaluate))


def jacobian_at(problem, alg, x):
    """`J = [F_u F_p]` at `x` in the form of `problem.linear_algebra` (dense: `(N, N + 1)`),
    from the jitted step in `evaluate` mode (its corrector's one evaluation at `x`, no
    step): the Jacobian of a point where no solve is wanted (e.g. a branch point, whose
    bordered systems are singular) with the continuation's own program, not one of its
    own."""
    zeros = np.zeros(jnp.shape(x), jnp.result_type(x))
    e_p = zeros.copy()
    e_p[-1] = 1.0
    return step(problem, alg, x, zeros, to_device(alg.steps.ds, zeros.dtype), to_device([-np.inf, np.inf]),
                to_device(True), e_p, evaluate=True).J


def hyperplane_solve(problem, alg, x0, t_ref, normal) -> Point:
    """The jitted step in start mode: the point on `normal . (y - x0) = 0` from `x0`, its
    tangent oriented along `t_ref`, unbounded in `p` (the probes of special-point
    searches)."""
    ds0 = to_device(alg.steps.ds, jnp.float64)
    free = to_device([-np.inf, np.inf])
    return step(problem, alg, x0, t_ref, ds0, free, to_device(True), normal)
