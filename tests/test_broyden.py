"""Broyden's method (`continuation.Broyden`) and the correctors and predictors built on it.

The root finder is checked against Broyden's update written out with dense matrices (an
independent route: explicit `B_k`, `numpy.linalg.solve`), and its convergence against
optimistix's chord and Newton on the same system; the quadratic predictor against the
tangent predictor on toy branches (closed forms). `BroydenCorrector` against the Newton
and chord correctors, and under `vmap`: `test_continuation.py`.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from bistrip_jax.continuation import (
    Broyden,
    BroydenCorrector,
    ChordCorrector,
    ContinuationProblem,
    NewtonCorrector,
    NewtonSettings,
    PseudoArclength,
    StepControl,
    continue_branch,
)
from bistrip_jax.continuation._step import step

A = np.array([[4.0, 1.0, 0.0, 0.5], [1.0, 3.0, 1.0, 0.0], [0.0, 1.0, 2.0, 0.3], [0.2, 0.0, 0.4, 3.5]])
B = np.array([1.0, 2.0, 3.0, -1.0])


def system(y, _):
    """A mildly nonlinear 4 x 4 system with a regular root near `A^{-1} b`."""
    return jnp.asarray(A) @ y + 0.3 * jnp.sin(y) ** 3 + 0.2 * y**2 - jnp.asarray(B)


def _explicit_broyden(y0, k):
    """`k` steps of Broyden's good method with dense matrices: `B_0` the Jacobian at
    `y0`, `s = -B^{-1} F(y)`, `B += (dF - B s) s^T / s^T s`."""
    f = lambda y: np.asarray(system(jnp.asarray(y), None))
    Bk = np.asarray(jax.jacfwd(system)(jnp.asarray(y0), None))
    y, fy = np.array(y0, dtype=float), f(y0)
    for _ in range(k):
        s = -np.linalg.solve(Bk, fy)
        y = y + s
        f_new = f(y)
        Bk = Bk + np.outer(f_new - fy - Bk @ s, s) / (s @ s)
        fy = f_new
    return y


def test_broyden_iterates_equal_the_explicit_rank_one_updates():
    # The limited-memory recursion (Sherman-Morrison on the stored steps) and the dense
    # update are the same iteration in exact arithmetic: iterates equal to round-off (the
    # system has condition ~5, so 1e-12 is a wide margin over 1e-16 per step).
    y0 = jnp.zeros(4)
    solver = Broyden(rtol=1e-30, atol=1e-30, history=8)  # never terminates early
    for k in range(1, 7):
        sol = optx.root_find(system, solver, y0, max_steps=k, throw=False)
        np.testing.assert_allclose(np.asarray(sol.value), _explicit_broyden(np.zeros(4), k), rtol=0, atol=1e-12)


def test_broyden_converges_faster_than_the_chord_from_the_same_matrix():
    # Same first matrix (the Jacobian at y0), same Cauchy termination: the chord converges
    # linearly, Broyden superlinearly, Newton quadratically with a new Jacobian a step.
    y0 = jnp.zeros(4)
    tol = dict(rtol=1e-12, atol=1e-12)
    steps = {}
    for name, solver in (("chord", optx.Chord(**tol)), ("broyden", Broyden(**tol, history=60)),
                         ("newton", optx.Newton(**tol))):
        sol = optx.root_find(system, solver, y0, max_steps=60, throw=False)
        assert sol.result == optx.RESULTS.successful, name
        assert np.max(np.abs(np.asarray(system(sol.value, None)))) < 1e-12
        steps[name] = int(sol.stats["num_steps"])
    assert steps["newton"] <= steps["broyden"] < steps["chord"], steps
    # a wide margin, not a tie: measured 6 / 10 / 41
    assert steps["broyden"] <= steps["chord"] // 2, steps


def test_broyden_reports_divergence_instead_of_a_value():
    # exp(5 y) = 1e-3 from y = -3: the first matrix (5 e^-15) sends the first step to
    # ~1e10 and the next residual overflows. The solve must end with a failure (a
    # non-finite iterate or linear solve), not a value flagged successful.
    def steep(y, _):
        return jnp.exp(5.0 * y) - 1e-3

    sol = optx.root_find(steep, Broyden(rtol=1e-10, atol=1e-10, history=40), jnp.full(2, -3.0),
                         max_steps=40, throw=False)
    assert sol.result != optx.RESULTS.successful
    assert int(sol.stats["num_steps"]) < 40  # stopped at the overflow, not at max_steps


# --- the corrector and the predictor on toy branches (closed forms) ---

NEWTON = NewtonSettings(rtol=1e-12, atol=1e-12)


def circle(u, p, args):
    """`x**2 + p**2 - 1`: the unit circle."""
    return u**2 + p**2 - 1.0


def circle_2d(u, p, args):
    """`(x**2 + y**2 + p**2 - 1, y - x p)`: a closed curve with folds in p."""
    x, y = u[0], u[1]
    return jnp.stack([x**2 + y**2 + p**2 - 1.0, y - x * p])


def _alg(max_points, corrector, **steps):
    return PseudoArclength(corrector=corrector, newton=NEWTON, steps=StepControl(**steps), max_points=max_points)


@pytest.mark.parametrize("corrector", [NewtonCorrector(), BroydenCorrector()], ids=["newton", "broyden"])
def test_the_quadratic_predictor_gives_the_same_points(corrector):
    # Same hyperplanes (the predictor moves only the first guess), constant steps: the same
    # points to the corrector's tolerance (1e-12; 1e-10 leaves a margin).
    problem = ContinuationProblem(circle_2d)
    steps = dict(ds=0.2, ds_max=0.2, step_growth=1.0)
    runs = {}
    for predictor in ("tangent", "quadratic"):
        alg = _alg(25, corrector, predictor=predictor, **steps)
        runs[predictor] = continue_branch(problem, jnp.array([1.0, 0.0]), 0.0, alg)
    t, q = runs["tangent"], runs["quadratic"]
    assert t.num_points == q.num_points == 25
    for b in (t, q):  # on the curve
        assert np.max(np.abs(b.u[:, 0] ** 2 + b.u[:, 1] ** 2 + b.p**2 - 1)) < 1e-12
        assert np.max(np.abs(b.u[:, 1] - b.u[:, 0] * b.p)) < 1e-12
    np.testing.assert_allclose(q.u, t.u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(q.p, t.p, rtol=0, atol=1e-10)


def test_the_quadratic_guess_is_third_order_and_kappa_is_the_curvature():
    # The unit circle x^2 + p^2 = 1 (W = I): its curvature vector at x is -x. The step's
    # `kappa` (t_k - t_{k-1}) / ds is a first-order estimate of it, and the quadratic guess
    # x + ds t + ds^2 kappa / 2 is O(ds^3) from the next point against O(ds^2) for the
    # tangent's: halving ds divides the two errors by ~8 and ~4 (bands [6, 10] and
    # [3.5, 4.5] leave room for the next order's terms).
    problem = ContinuationProblem(circle)
    bounds = jnp.array([-jnp.inf, jnp.inf])
    e_p = jnp.array([0.0, 1.0])
    errors = {}
    for ds in (0.1, 0.05):
        alg = _alg(10, NewtonCorrector(), ds=ds, ds_max=ds, step_growth=1.0, predictor="quadratic")
        pt = step(problem, alg, jnp.array([1.0, 0.0]), e_p, jnp.asarray(ds), bounds, jnp.array(True), e_p)
        np.testing.assert_array_equal(pt.kappa, 0.0)  # a start point has no curvature yet
        pt = step(problem, alg, pt.x, pt.t, pt.ds_next, bounds, jnp.array(False), e_p, pt.J, pt.kappa)
        assert np.linalg.norm(pt.kappa + pt.x) < ds  # first order: ~ds / 2
        nxt = step(problem, alg, pt.x, pt.t, pt.ds_next, bounds, jnp.array(False), e_p, pt.J, pt.kappa)
        tangent_guess = pt.x + ds * pt.t
        errors[ds] = (np.linalg.norm(tangent_guess - nxt.x),
                      np.linalg.norm(tangent_guess + 0.5 * ds**2 * pt.kappa - nxt.x))
    (t1, q1), (t2, q2) = errors[0.1], errors[0.05]
    assert 3.5 < t1 / t2 < 4.5, errors
    assert 6.0 < q1 / q2 < 10.0, errors
    assert q2 < 0.1 * t2, errors


@pytest.mark.parametrize("corrector", [NewtonCorrector(), ChordCorrector(), BroydenCorrector()],
                         ids=["newton", "chord", "broyden"])
def test_a_correction_ends_with_the_jacobian_and_residual_at_its_root(corrector):
    # Every corrector's root find ends with the residual and Jacobian at its root, which the
    # step's tangent uses: equal to `jax.jacfwd` of F there (an independent evaluation; the
    # same pass, so to round-off of this 2 x 3 system) and to F itself; the factorisation
    # solves with the bordered [J; n^T].
    problem = ContinuationProblem(circle_2d)
    x_prev = jnp.array([1.0, 0.0, 0.0])
    J0 = problem.jacobian(x_prev)
    t = jnp.array([0.0, 1.0, 1.0]) / jnp.sqrt(2.0)
    anchor = x_prev + 0.1 * t
    c = corrector.correct(problem, NEWTON, anchor, t, anchor, J0, jnp.array(True))
    assert bool(c.converged)
    x = c.x
    np.testing.assert_allclose(np.asarray(c.jacobian), np.asarray(problem.jacobian(x)), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(c.residual), np.asarray(problem.F(x)), rtol=0, atol=1e-15)
    assert np.max(np.abs(np.asarray(problem.F(x)))) < 1e-11 and abs(float(jnp.dot(t, x - anchor))) < 1e-11
    rhs = jnp.array([0.3, -0.2, 0.5])
    bordered = np.vstack([np.asarray(c.jacobian), np.asarray(t)[None]])
    y = problem.linear_algebra.solve(c.factorisation, rhs)
    np.testing.assert_allclose(bordered @ np.asarray(y), np.asarray(rhs), rtol=0, atol=1e-13)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="predictor"):
        StepControl(predictor="cubic")
    with pytest.raises(ValueError, match="max_steps"):
        BroydenCorrector(max_steps=0)
