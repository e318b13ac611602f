"""Tests of `bistrip_jax.continuation` on toy residuals (no strips).

Every expected number is a closed form of the toy problem. Newton tolerances are
`1e-12` unless stated, so a converged point has `max|F| <= 1e-12`; location errors are
compared with `1e-10` (fold: the zero of `dp/ds` in arclength to `locate_atol = 1e-14`,
then one corrector at `1e-12`) or `1e-8` (branch point, golden search to `locate_atol`
in arclength on a V-shaped `sigma_min`, then one corrector at `1e-12`).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax.continuation import (
    RESULTS,
    BroydenCorrector,
    ChordCorrector,
    ContinuationProblem,
    Detection,
    NewtonCorrector,
    NewtonSettings,
    PseudoArclength,
    StepControl,
    continue_branch,
    continue_branch_fixed,
    count_sign_changes,
    first_fold,
    jacobian_at,
    switch_branch,
)

NEWTON = NewtonSettings(rtol=1e-12, atol=1e-12)


def _alg(max_points=1000, corrector=None, weights=None, **steps):
    """A `PseudoArclength` with Newton at 1e-12 and the given step control."""
    return PseudoArclength(corrector=corrector or NewtonCorrector(), newton=NEWTON,
                           steps=StepControl(**steps), weights=weights, max_points=max_points)


# --- toy residuals (module level: one compilation per residual for the whole file) ---


def pitchfork(u, p, args):
    """`x**3 - p x`: trivial branch x = 0, branch point at p = 0, x**2 = p beyond."""
    return u**3 - p * u


def pitchfork_2d(u, p, args):
    """`(x**3 - p x, y - x**2)`: simple branch point at p = 0, null vector (1, 0)."""
    x, y = u[0], u[1]
    return jnp.stack([x**3 - p * x, y - x**2])


def o2_pitchfork(u, p, args):
    """`(p - x**2 - y**2) (x, y)`: O(2)-symmetric, double branch point at p = 0."""
    return (p - jnp.sum(u**2)) * u


def circle(u, p, args):
    """`x**2 + p**2 - 1`: folds at p = +-1, x = 0."""
    return u**2 + p**2 - 1.0


def s_curve(u, p, args):
    """`p - x + a x**3`: folds at x = +-1/sqrt(3a), p = -+2/(3 sqrt(3a))."""
    return p - u + args * u**3


def scaled_line(u, p, args):
    """`(s a - 600 (p + 0.1 p**2)) / s`: with s = 1, `da/dp ~ 600`; with s = 600 the
    same curve in the scaled unknown `b = a / 600`."""
    s = args
    return (s * u - 600.0 * (p + 0.1 * p**2)) / s


def stoppable_line(u, p, args):
    """`u - p`, non-finite for `p > args['nan_above']`."""
    return jnp.where(p > args["nan_above"], jnp.nan, u - p)


def stop_when(u, p, args):
    return u[0] > args["stop_above"]


def _fold_p(a):
    return 2.0 / (3.0 * math.sqrt(3.0 * a))


# --- branch points and switching ---


def test_pitchfork_branch_point_and_switch():
    problem = ContinuationProblem(pitchfork)
    alg = _alg(100, ds=0.05, ds_max=0.1)
    branch = continue_branch(problem, jnp.zeros(1), -0.47, alg, p_bounds=(-0.5, 0.5))
    assert branch.result == RESULTS.p_bound
    # the branch lands exactly on the bound (Newton at fixed p = 0.5)
    assert branch.p[-1] == 0.5
    bps = branch.branch_points()
    assert len(bps) == 1 and not branch.folds()
    bp = bps[0]
    # closed form (0, 0); 1e-8 from the golden search (see module docstring)
    assert abs(bp.p) < 1e-8 and abs(bp.u[0]) < 1e-8
    assert bp.null_dim == 1
    assert abs(abs(bp.right_null_vectors[0, 0]) - 1.0) < 1e-12  # N = 1: v = +-1
    # a simple branch point: the bordered determinant changes sign there
    assert "det_sign" in bp.detected_by
    assert count_sign_changes(branch.det_sign) == 1

    for amp in (0.1, -0.1):
        new = switch_branch(
            problem, bp.u, bp.p, bp.right_null_vectors[:, 0] * np.sign(bp.right_null_vectors[0, 0]),
            alg, amp, tangent_old=bp.tangent, p_bounds=(-0.5, 0.5),
        )
        assert new.result == RESULTS.p_bound and new.num_points > 3
        x, p = new.u[:, 0], new.p
        # on x**2 = p: |x**2 - p| = |F| / |x| <= 1e-12 / 0.1 (x >= 0.1 on the new branch)
        assert np.all(np.abs(x) >= 0.099)
        assert np.all(np.sign(x) == np.sign(amp))
        assert np.max(np.abs(x**2 - p)) < 1e-10
        assert abs(p[-1] - 0.5) < 1e-15


def _branch_point_at_origin(F):
    """Follow `F` in 2-D from `(0, 0, p = -0.47)` up to `p = 0.5`: the problem, the
    algorithm, the branch and its one branch point, which must be at the origin."""
    problem = ContinuationProblem(F)
    alg = _alg(100, ds=0.05, ds_max=0.1)
    branch = continue_branch(problem, jnp.zeros(2), -0.47, alg, p_bounds=(-0.5, 0.5))
    (bp,) = branch.branch_points()
    assert abs(bp.p) < 1e-8 and np.max(np.abs(bp.u)) < 1e-8
    return problem, alg, branch, bp


def test_pitchfork_2d_branch_point_null_vectors():
    problem, alg, _, bp = _branch_point_at_origin(pitchfork_2d)
    assert bp.null_dim == 1
    # F_u(0, 0) = [[0, 0], [0, 1]]: right null vector (1, 0), left null vector (1, 0)
    assert np.allclose(np.abs(bp.right_null_vectors[:, 0]), [1.0, 0.0], atol=1e-8)
    assert np.allclose(np.abs(bp.left_null_vectors[:, 0]), [1.0, 0.0], atol=1e-8)
    new = switch_branch(
        problem, bp.u, bp.p, bp.right_null_vectors[:, 0], alg, 0.1,
        tangent_old=bp.tangent, p_bounds=(-0.5, 0.4),
    )
    x, y, p = new.u[:, 0], new.u[:, 1], new.p
    assert new.result == RESULTS.p_bound
    # new branch: x**2 = p, y = x**2 (|x| >= 0.1 so the error is <= 1e-12 / 0.1)
    assert np.all(np.abs(x) >= 0.099)
    assert np.max(np.abs(x**2 - p)) < 1e-10 and np.max(np.abs(y - x**2)) < 1e-11


def test_a_switch_takes_its_first_step_at_ds0():
    """`switch_branch(ds0=...)`: the first arc step after the switched point is `ds0`
    (the default: `steps.ds`), on the same new branch `x**2 = p`."""
    problem, alg, _, bp = _branch_point_at_origin(pitchfork_2d)
    for ds0, first in ((None, alg.steps.ds), (0.08, 0.08)):
        new = switch_branch(problem, bp.u, bp.p, bp.right_null_vectors[:, 0], alg, 0.1,
                            tangent_old=bp.tangent, p_bounds=(-0.5, 0.4), max_points=3, ds0=ds0)
        assert new.num_points == 3 and float(new.ds[1]) == first
        x, p = new.u[:, 0], new.p
        assert np.max(np.abs(x**2 - p)) < 1e-10


def test_o2_double_branch_point_reports_null_dim_2():
    _, _, branch, bp = _branch_point_at_origin(o2_pitchfork)
    assert bp.null_dim == 2
    assert bp.right_null_vectors.shape == (2, 2)
    # two eigenvalues cross together: the determinant keeps its sign (det = p**2), so only
    # the sigma_min dip finds this point
    assert count_sign_changes(branch.det_sign) == 0
    assert bp.detected_by == "sigma_min"


# --- folds ---


def test_circle_folds_and_turning_back():
    problem = ContinuationProblem(circle)
    alg = _alg(40, ds=0.1, ds_max=0.2)
    branch = continue_branch(problem, jnp.ones(1), 0.0, alg)
    assert branch.result == RESULTS.max_points and branch.num_points == 40
    folds = branch.folds()
    assert len(folds) >= 2 and not branch.branch_points()
    for f in folds:
        # closed form (x, p) = (0, +-1) (module docstring: 1e-10)
        assert f.located and abs(f.u[0]) < 1e-10 and abs(abs(f.p) - 1.0) < 1e-10
        assert f.null_dim == 1
    assert {round(f.p) for f in folds} == {-1, 1}
    # it passes around the fold: p goes up to 1, then back
    dp = np.diff(branch.p)
    assert dp[0] > 0 and np.any(dp < 0)
    assert np.max(branch.p) <= 1.0 and np.max(np.abs(branch.u[:, 0] ** 2 + branch.p**2 - 1)) < 1e-12


def test_a_folds_tangent_and_null_count_need_no_svd_of_j():
    """The dense route's fold data on the host (`_special_points._host_info` at a fold):
    the tangent from the bordered solve `[[J], [(W t_ref)^T]] t = e_{N+1}` is the null
    vector of `J` that its SVD gives (to round-off: ~1e-13 here, where J's smallest
    singular value is ~1e-3 of its largest), and the scale of `F_u`'s null-space count,
    taken between bounds of `J`'s largest singular value, counts what that value counts,
    also where a singular value lies between the bounds (the exact value then)."""
    from bistrip_jax.continuation._special_points import _bordered_tangent, _largest_singular_value_for

    rng = np.random.default_rng(3)
    n = 40
    w = rng.uniform(0.5, 2.0, n + 1)
    for _ in range(5):
        J = rng.standard_normal((n, n + 1))
        _, _, Vt = np.linalg.svd(J)
        t_svd = Vt[-1]
        t_ref = t_svd + 0.1 * rng.standard_normal(n + 1)
        t = _bordered_tangent(J, t_ref, w)
        assert np.sum(w * t * t_ref) > 0
        t, t_svd = t / np.linalg.norm(t), t_svd * np.sign(t_svd @ t)
        assert np.max(np.abs(t - t_svd)) < 1e-10
        assert np.max(np.abs(J @ t)) < 1e-12 * np.linalg.norm(J, 2)
    # a rank-deficient bordered matrix (the border in the row space of J): no tangent
    J = rng.standard_normal((n, n + 1))
    assert _bordered_tangent(J, J[0] / w, w) is None
    # F_u with singular values spread over 12 decades, J its columns plus F_p
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = np.logspace(0, -12, n)
    Fu = U @ np.diag(S) @ V.T
    for fp_scale in (0.1, 3.0):
        J = np.column_stack([Fu, fp_scale * rng.standard_normal(n)])
        exact = np.linalg.svd(J, compute_uv=False)[0]
        for rtol in (1e-4, 1e-6, 1e-9):
            scale = _largest_singular_value_for(J, S, rtol)
            assert np.sum(S <= rtol * scale) == np.sum(S <= rtol * exact)
        # a singular value between rtol times the two bounds: the exact value decides
        lo, hi = max(S[0], np.linalg.norm(J[:, -1])), math.hypot(S[0], np.linalg.norm(J[:, -1]))
        S2 = S.copy()
        S2[n // 2] = 1e-4 * 0.5 * (lo + hi)
        assert lo < hi and _largest_singular_value_for(J, S2, 1e-4) == exact


def test_s_curve_folds_and_bound():
    problem = ContinuationProblem(s_curve, args=jnp.array(1.0))
    alg = _alg(200, ds=0.1, ds_max=0.2)
    branch = continue_branch(problem, jnp.array([1.5]), -1.875, alg, p_bounds=(-2.0, 2.0))
    assert branch.result == RESULTS.p_bound
    assert branch.p[-1] == 2.0  # landed exactly on pmax
    folds = branch.folds()
    assert len(folds) == 2
    x_f = 1.0 / math.sqrt(3.0)
    assert abs(folds[0].u[0] - x_f) < 1e-10 and abs(folds[0].p - _fold_p(1.0)) < 1e-10
    assert abs(folds[1].u[0] + x_f) < 1e-10 and abs(folds[1].p + _fold_p(1.0)) < 1e-10
    assert count_sign_changes(branch.tangents[:, -1]) == 2


def test_a_fold_search_with_a_p_tolerance_stops_early_within_it(monkeypatch):
    """`Detection.locate_ptol`: the host fold search stops at the first probe whose slope
    `t_p` puts it `t_p^2 / (2 c)` within `locate_ptol` of the turn in `p`. On the s-curve
    the located folds are within twice that tolerance of the closed form (the estimate's
    `c` comes from the bracket's ends; measured 3.7e-12 for 1e-9), and the search takes
    fewer probes than with the arclength tolerance alone (measured 5 against 10 for the
    two folds)."""
    from bistrip_jax.continuation import _special_points as sp

    probes = []
    inner = sp.hyperplane_solve

    def counted(*args):
        probes.append(1)
        return inner(*args)

    monkeypatch.setattr(sp, "hyperplane_solve", counted)
    problem = ContinuationProblem(s_curve, args=jnp.array(1.0))
    found = {}
    for ptol in (0.0, 1e-9):
        alg = eqx.tree_at(lambda a: a.detection, _alg(200, ds=0.1, ds_max=0.2),
                          Detection(branch_points=False, locate_ptol=ptol))
        probes.clear()
        b = continue_branch(problem, jnp.array([1.5]), -1.875, alg, p_bounds=(-2.0, 2.0))
        folds = b.folds()
        assert len(folds) == 2 and all(f.located for f in folds)
        errors = [abs(folds[0].p - _fold_p(1.0)), abs(folds[1].p + _fold_p(1.0))]
        found[ptol] = (len(probes), max(errors))
    (n_tight, err_tight), (n_early, err_early) = found[0.0], found[1e-9]
    assert err_tight < 1e-12  # Brent to locate_atol = 1e-14 in s: p to round-off
    assert err_early <= 2 * 1e-9 + 1e-12
    assert n_early < n_tight


def test_chord_corrector_follows_the_same_curve_with_one_jacobian_per_point():
    # The chord corrector iterates with the Jacobian of the previous point: the points it
    # accepts must solve the same equation to the same tolerance, and the folds it brackets
    # must locate at the closed form exactly as Newton's do (the location reuses Newton).
    problem = ContinuationProblem(s_curve, args=jnp.array(1.0))
    newton = _alg(200, ds=0.1, ds_max=0.2)
    chord = _alg(200, ChordCorrector(), ds=0.1, ds_max=0.2, easy_newton_steps=8)
    runs = {}
    for name, alg in (("newton", newton), ("chord", chord)):
        b = continue_branch(problem, jnp.array([1.5]), -1.875, alg, p_bounds=(-2.0, 2.0))
        assert b.result == RESULTS.p_bound and b.p[-1] == 2.0
        # every accepted point is on the curve p = x - x^3 to Newton's tolerance (1e-12)
        assert np.max(np.abs(b.p - b.u[:, 0] + b.u[:, 0] ** 3)) <= 1e-12
        folds = b.folds()
        assert len(folds) == 2
        assert abs(folds[0].p - _fold_p(1.0)) < 1e-10 and abs(folds[1].p + _fold_p(1.0)) < 1e-10
        runs[name] = b
    # linear convergence: the chord takes more (cheap) corrector steps than Newton on
    # average, which is the trade it makes for not forming a Jacobian per step
    assert np.mean(runs["chord"].newton_steps[1:]) > np.mean(runs["newton"].newton_steps[1:])


def test_chord_falls_back_to_newton_where_the_chord_diverges():
    # x^2 + p^2 = 1 with a first step (0.3) too long for 8 chord steps to reach 1e-12 with
    # the previous point's Jacobian: that step is redone by Newton (4 steps, measured) and
    # the next one is shorter (0.2), where the chord converges; the branch goes round both
    # folds.  (With 3 chord steps every step falls back, and the shrinking steps never get
    # round: the fallback is for occasional failures.)
    problem = ContinuationProblem(circle)
    alg = _alg(30, ChordCorrector(max_steps=8), ds=0.3, ds_max=0.5)
    b = continue_branch(problem, jnp.ones(1), 0.0, alg)
    assert np.max(np.abs(b.u[:, 0] ** 2 + b.p**2 - 1)) < 1e-12
    assert {round(f.p) for f in b.folds()} == {-1, 1}
    # the fallback's trace: the second step was taken at 0.3 and the third at 0.3 / 1.5
    np.testing.assert_allclose(b.ds[1:3], [0.3, 0.2], rtol=1e-12)


def test_a_piece_started_from_the_last_jacobian_of_a_nearby_problem_lands_where_newton_does():
    # A branch in two pieces on two nearby problems (the s-curve at a = 1, then at
    # a = 1.001, as a coarse and a finer discretisation of the same unknowns): the second
    # piece's start solve iterates with the first piece's last Jacobian (`jacobian0`) and
    # must land on the point of Newton's start, to the tolerance (1e-12 on an O(1)
    # system: 1e-11 leaves a margin), and the piece must then follow the same points.
    alg = _alg(6, ChordCorrector(), ds=0.05, ds_max=0.05, step_growth=1.0)
    coarse = continue_branch(ContinuationProblem(s_curve, args=jnp.array(1.0)), jnp.array([1.5]), -1.875, alg)
    x = coarse.u[-1, 0]
    # the carried Jacobian is [F_u F_p] at the last point: closed form [-1 + 3 a x^2, 1]
    np.testing.assert_allclose(np.asarray(coarse.last_jacobian), [[-1.0 + 3.0 * x**2, 1.0]], rtol=1e-12)
    fine = ContinuationProblem(s_curve, args=jnp.array(1.001))

    def piece(J=None):
        return continue_branch(fine, coarse.u[-1], coarse.p[-1], alg, tangent0=coarse.tangents[-1], max_points=4,
                               jacobian0=J)

    newton = piece()
    J = coarse.last_jacobian
    for name, b in (("coarse Jacobian", piece(J)), ("Jacobian 10 % off", piece(1.1 * J)),
                    ("singular bordered matrix", piece(jnp.zeros_like(J)))):
        assert b.num_points == 4, name
        np.testing.assert_allclose(b.u, newton.u, rtol=0, atol=1e-11, err_msg=name)
        np.testing.assert_allclose(b.p, newton.p, rtol=0, atol=1e-11, err_msg=name)
    # the start iterated with the matrix given: 10 % off, the chord converges at a rate
    # ~0.1 where Newton converges quadratically, so it takes more steps
    assert piece(1.1 * J).newton_steps[0] > newton.newton_steps[0] + 2
    assert continue_branch(fine, coarse.u[-1], coarse.p[-1], alg).last_jacobian.shape == (1, 2)
    with pytest.raises(ValueError, match="jacobian0"):
        piece(jnp.zeros((2, 2)))


@pytest.mark.parametrize("corrector, predictor", [(ChordCorrector(), "tangent"), (BroydenCorrector(), "quadratic")],
                         ids=["chord", "broyden-quadratic"])
def test_fixed_matrix_correctors_under_vmap_equal_the_loop(corrector, predictor):
    # the fixed-shape driver carries the Jacobian (and the curvature of the quadratic
    # predictor) from step to step as the loop does
    a = jnp.array([0.8, 1.25])
    x0 = 1.5 / jnp.sqrt(a)
    p0 = x0 - a * x0**3
    alg = _alg(200, corrector, ds=0.1, ds_max=0.2, predictor=predictor)

    def run(ai, xi, pi):
        return continue_branch_fixed(ContinuationProblem(s_curve, args=ai), xi[None], pi, alg, 12,
                                     p_bounds=(-3.0, 3.0))

    batched = jax.vmap(run)(a, x0, p0)
    for k in range(2):
        single = continue_branch(ContinuationProblem(s_curve, args=a[k]), x0[k][None], p0[k], alg,
                                 p_bounds=(-3.0, 3.0))
        # same jitted step, same carried Jacobian: equal to rounding
        np.testing.assert_allclose(np.asarray(batched.p[k]), single.p[:12], rtol=0, atol=1e-12)


def test_newton_chord_and_broyden_correctors_give_the_same_branch():
    # Constant steps (no growth, and the fallback to Newton then keeps ds): the three
    # correctors solve the same bordered system on the same hyperplanes, so they must find
    # the same points, to their tolerance (1e-12 on a system of condition O(1) on this
    # piece of the s-curve: 1e-10 leaves a margin), and the same folds.
    problem = ContinuationProblem(s_curve, args=jnp.array(1.0))
    steps = dict(ds=0.05, ds_max=0.05, step_growth=1.0)
    runs = {name: continue_branch(problem, jnp.array([1.5]), -1.875, _alg(60, c, **steps), p_bounds=(-2.0, 2.0))
            for name, c in (("newton", NewtonCorrector()), ("chord", ChordCorrector()),
                            ("broyden", BroydenCorrector()))}
    newton = runs["newton"]
    for name in ("chord", "broyden"):
        b = runs[name]
        assert b.num_points == newton.num_points == 60
        np.testing.assert_allclose(b.u, newton.u, rtol=0, atol=1e-10)
        np.testing.assert_allclose(b.p, newton.p, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(b.ds, newton.ds)
        assert len(b.folds()) == len(newton.folds()) >= 1
        for f, g in zip(b.folds(), newton.folds()):
            assert abs(f.p - g.p) < 1e-12
    # and they are three methods: linear (chord), superlinear (Broyden), quadratic (Newton)
    total = {name: int(np.sum(b.newton_steps)) for name, b in runs.items()}
    assert total["chord"] > total["broyden"] > total["newton"], total


# --- scaled norm ---


def test_weighted_norm_keeps_steps_in_p():
    # constant steps (no growth) so the step in p per point is a direct measure
    base = dict(ds=0.05, ds_min=1e-6, ds_max=0.05, step_growth=1.0)
    p_bounds = (-1.0, 10.0)
    orig = ContinuationProblem(scaled_line, args=jnp.array(1.0))
    scaled = ContinuationProblem(scaled_line, args=jnp.array(600.0))
    unweighted = continue_branch(orig, jnp.zeros(1), 0.0, _alg(8, weights=jnp.ones(2), **base), p_bounds=p_bounds)
    weighted = continue_branch(
        orig, jnp.zeros(1), 0.0,
        _alg(8, weights=jnp.array([1.0 / 600.0**2, 1.0]), **base), p_bounds=p_bounds,
    )
    rescaled = continue_branch(scaled, jnp.zeros(1), 0.0, _alg(8, weights=jnp.ones(2), **base), p_bounds=p_bounds)
    dp_u, dp_w, dp_s = (np.diff(b.p) for b in (unweighted, weighted, rescaled))
    # weighted norm == unweighted norm on the scaled unknown b = a / 600: the same
    # iteration up to rounding and Newton's stopping point (<= 1e-12 absolute)
    np.testing.assert_allclose(dp_w, dp_s, rtol=1e-8)
    # and p moves by O(ds): dp = ds / sqrt(1 + (da/dp / 600)**2) ~ ds / sqrt(2) here
    assert np.all(dp_w > 0.3 * 0.05)
    # unweighted: dp ~ ds / 600, the collapse the weights fix
    assert np.all(dp_u < 0.05 / 500)


# --- stops ---


def _stop_problem(nan_above=np.inf, stop_above=np.inf):
    args = dict(nan_above=jnp.array(nan_above), stop_above=jnp.array(stop_above))
    return ContinuationProblem(stoppable_line, args=args, stop_condition=stop_when)


STOP_ALG = _alg(300, ds=0.05, ds_min=1e-6, ds_max=0.1)


def test_stop_max_points():
    b = continue_branch(_stop_problem(), jnp.zeros(1), 0.0, _alg(7))
    assert b.result == RESULTS.max_points and b.num_points == 7
    assert b.message == RESULTS[RESULTS.max_points]


def test_the_first_step_is_the_one_ds0_names():
    """`continue_branch(ds0=...)` (a branch continued in pieces): the first arc step is
    `ds0`, not `steps.ds`, and the step control goes on from it (on the line `u = p` every
    corrector is easy: each step grows by `step_growth` up to `ds_max`)."""
    alg = _alg(6, ds=0.01, ds_min=1e-6, ds_max=0.2, step_growth=1.5, easy_newton_steps=10)
    for ds0, first in ((None, 0.01), (0.08, 0.08)):
        b = continue_branch(_stop_problem(), jnp.zeros(1), 0.0, alg, ds0=ds0)
        want = [0.0] + [min(first * 1.5**k, 0.2) for k in range(5)]
        np.testing.assert_allclose(np.asarray(b.ds), want, rtol=1e-12)


def test_stop_condition():
    b = continue_branch(_stop_problem(stop_above=0.5), jnp.zeros(1), 0.0, STOP_ALG)
    assert b.result == RESULTS.stop_condition
    # the first point where it holds is kept, the one before does not satisfy it
    assert b.u[-1, 0] > 0.5 and b.u[-2, 0] <= 0.5
    # per-point status: an enumeration over points, compared elementwise
    assert np.asarray(b.status == RESULTS.stop_condition).tolist() == [False] * (b.num_points - 1) + [True]


def test_stop_step_too_small_on_nonfinite_residual():
    b = continue_branch(_stop_problem(nan_above=0.3), jnp.zeros(1), 0.0, STOP_ALG)
    assert b.result == RESULTS.step_too_small
    # no point past the NaN region is accepted; the last one is within a few ds_min
    # (times the arclength-to-p factor sqrt(2)) of p = 0.3
    assert np.all(b.p <= 0.3) and b.p[-1] > 0.3 - 1e-5
    assert np.all(np.isfinite(b.u)) and np.max(b.residual_norm) <= 1e-12


def test_stop_nonfinite_start():
    b = continue_branch(_stop_problem(nan_above=0.3), jnp.zeros(1), 0.5, STOP_ALG)
    assert b.result == RESULTS.nonfinite and b.num_points == 0


def test_a_nonfinite_start_and_a_failed_one_are_told_apart_on_both_routes():
    # The step reports a failed start; the residual at the start guess, evaluated only then,
    # makes it `nonfinite` (host loop and fixed-shape scan alike, also under vmap). A start
    # whose residual is finite but whose Newton cannot converge in 1 step stays
    # `initial_point_failed`.
    nan_start = (_stop_problem(nan_above=0.3), jnp.zeros(1), 0.5)
    assert continue_branch(*nan_start, STOP_ALG).result == RESULTS.nonfinite
    assert continue_branch_fixed(*nan_start, STOP_ALG, 5).result == RESULTS.nonfinite
    one_step = PseudoArclength(newton=NewtonSettings(rtol=1e-12, atol=1e-12, max_steps=1), steps=STOP_ALG.steps)
    far = (_stop_problem(), jnp.full(1, 1e6), 0.0)
    assert continue_branch(*far, one_step).result == RESULTS.initial_point_failed
    assert continue_branch_fixed(*far, one_step, 5).result == RESULTS.initial_point_failed
    batch = jax.vmap(lambda p0: continue_branch_fixed(_stop_problem(nan_above=0.3), jnp.zeros(1), p0, STOP_ALG, 5).result)
    codes = batch(jnp.array([0.0, 0.5]))
    assert np.asarray(codes == RESULTS.nonfinite).tolist() == [False, True]


def test_callback_receives_every_point():
    seen = []
    b = continue_branch(
        _stop_problem(), jnp.zeros(1), 0.0, _alg(7),
        callback=lambda i, u, p: seen.append((i, float(u[0]), p)),
    )
    assert [s[0] for s in seen] == list(range(7))
    np.testing.assert_array_equal([s[2] for s in seen], b.p)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="ds_min <= ds <= ds_max"):
        StepControl(ds=1.0, ds_max=0.5)
    with pytest.raises(ValueError, match="weights must be"):
        PseudoArclength(weights=jnp.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="must return shape"):
        continue_branch(
            ContinuationProblem(lambda u, p, a: jnp.concatenate([u, u])),
            jnp.zeros(1), 0.0, PseudoArclength(),
        )
    with pytest.raises(ValueError, match="float64"):
        continue_branch(_stop_problem(), jnp.zeros(1, dtype=jnp.float32), 0.0, PseudoArclength())


def test_a_declared_residual_size_is_checked_in_place_of_the_traced_shape():
    # `residual_size` replaces the traced shape check: a start point of another length is
    # refused all the same, and the branch is the one of the undeclared problem
    declared = ContinuationProblem(s_curve, args=jnp.array(1.0), residual_size=1)
    plain = ContinuationProblem(s_curve, args=jnp.array(1.0))
    alg = _alg(5, ds=0.05, ds_max=0.05)
    a, b = (continue_branch(pr, jnp.array([1.5]), -1.875, alg) for pr in (declared, plain))
    np.testing.assert_array_equal(a.p, b.p)
    with pytest.raises(ValueError, match="square system"):
        continue_branch(declared, jnp.array([1.5, 0.0]), -1.875, alg)
    for bad in (0, 1.0, True):
        with pytest.raises(ValueError, match="residual_size"):
            ContinuationProblem(s_curve, residual_size=bad)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: NewtonSettings(rtol=0.0), "NewtonSettings: rtol must be a finite number > 0, got 0.0"),
        (lambda: NewtonSettings(atol=math.inf), "NewtonSettings: atol must be a finite number > 0"),
        (lambda: NewtonSettings(max_steps=0), "NewtonSettings: max_steps must be >= 1, got 0"),
        (lambda: NewtonSettings(residual_tol=-1.0), "NewtonSettings: residual_tol must be > 0, got -1.0"),
        (lambda: StepControl(ds=-0.1), "StepControl: ds must be a finite number > 0, got -0.1"),
        (lambda: StepControl(ds_min=0.0), "StepControl: ds_min must be a finite number > 0"),
        (lambda: StepControl(max_corrector_distance=0.0), "StepControl: max_corrector_distance must be"),
        (lambda: StepControl(ds=0.5), "StepControl: need ds_min <= ds <= ds_max, got .*ds=0.5"),
        (lambda: StepControl(step_growth=0.9), "StepControl: step_growth must be >= 1, got 0.9"),
        (lambda: StepControl(min_tangent_cos=1.0), r"StepControl: min_tangent_cos must lie in \[-1, 1\)"),
        (lambda: Detection(null_rtol=0.0), "Detection: null_rtol must be a finite number > 0"),
        (lambda: Detection(locate_atol=-1e-9), "Detection: locate_atol must be a finite number > 0"),
        (lambda: Detection(locate_ptol=-1e-12), "Detection: locate_ptol must be a finite number >= 0"),
        (lambda: ChordCorrector(max_steps=0), "ChordCorrector: max_steps must be >= 1, got 0"),
        (lambda: PseudoArclength(max_points=0), "PseudoArclength: max_points must be >= 1, got 0"),
        (lambda: PseudoArclength(corrector="chord"), "PseudoArclength: corrector must be a AbstractCorrector"),
        (lambda: PseudoArclength(steps=dict(ds=0.1)), "PseudoArclength: steps must be a StepControl"),
        (lambda: PseudoArclength(weights=jnp.ones((2, 2))), "PseudoArclength: weights must be a 1-D array"),
    ],
)
def test_settings_are_checked_at_construction(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_continuation_modules_import_at_top_level():
    """The modules of `continuation/` never import from inside a function (the package's
    import graph is checked for cycles in tests/test_structure.py)."""
    import ast
    from pathlib import Path

    import bistrip_jax.continuation as pkg

    for path in Path(pkg.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                inner = [n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
                assert not inner, f"{path.name}: import inside {node.name}"


# --- fixed-shape variant ---


def test_fixed_variant_vmap_equals_loop_and_fold_matches():
    a = jnp.array([0.8, 1.0, 1.25])
    x0 = 1.5 / jnp.sqrt(a)
    p0 = x0 - a * x0**3
    alg = _alg(200, ds=0.1, ds_max=0.2)

    def run(ai, xi, pi):
        problem = ContinuationProblem(s_curve, args=ai)
        br = continue_branch_fixed(problem, xi[None], pi, alg, 30, p_bounds=(-3.0, 3.0))
        return br, first_fold(problem, br, alg)

    batched, folds = jax.vmap(run)(a, x0, p0)
    for k in range(a.shape[0]):
        # the loop: the adaptive driver, one member at a time (it runs the same jitted
        # step, so its first 30 points must be the fixed variant's, to rounding)
        single = continue_branch(
            ContinuationProblem(s_curve, args=a[k]), x0[k][None], p0[k], alg, p_bounds=(-3.0, 3.0)
        )
        # 30 rows are fewer than the branch needs to reach the bound: every row is
        # valid and the fixed variant stops with max_points
        assert single.num_points > 30 and bool(np.all(np.asarray(batched.valid[k])))
        assert bool(np.asarray(batched.result == RESULTS.max_points)[k])
        np.testing.assert_allclose(np.asarray(batched.u[k]), single.u[:30], rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(batched.p[k]), single.p[:30], rtol=0, atol=1e-12)
        # same first fold as the adaptive driver (both the zero of dp/ds in arclength to
        # 1e-14, by bisection and by Brent's method; p is quadratic in s there)
        assert bool(folds.located[k])
        assert abs(single.folds()[0].p - float(folds.p[k])) < 1e-12
        # the null vector of F_u = 3 a x**2 - 1 (N = 1): +-1
        assert abs(abs(float(folds.null_vector[k, 0])) - 1.0) < 1e-12
        # and the closed form x = 1/sqrt(3a), p = 2/(3 sqrt(3a)) (module docstring: 1e-10)
        assert abs(float(folds.p[k]) - _fold_p(float(a[k]))) < 1e-10
        assert abs(float(folds.u[k, 0]) - 1.0 / math.sqrt(3.0 * float(a[k]))) < 1e-10


# --- compilation ---


def test_step_is_traced_once_per_branch():
    traces = []

    def make():
        def line(u, p, args):
            traces.append(1)  # runs only while JAX traces
            return u - args * p

        return line

    alg = _alg(40, ds=0.05)
    short = _alg(5, ds=0.05)
    line_a = make()
    b = continue_branch(ContinuationProblem(line_a, args=jnp.array(2.0)), jnp.zeros(1), 0.0, alg)
    n_long = len(traces)
    assert b.num_points == 40
    # same residual, new args values, start point and bounds: no new trace at all
    b = continue_branch(
        ContinuationProblem(line_a, args=jnp.array(3.0)), jnp.ones(1), 0.5, alg, p_bounds=(0.0, 1.0)
    )
    assert len(traces) == n_long and b.result == RESULTS.p_bound
    # a fresh residual on a 5-point branch traces exactly as often as the 40-point one:
    # the count does not depend on the number of steps
    traces.clear()
    continue_branch(ContinuationProblem(make(), args=jnp.array(2.0)), jnp.zeros(1), 0.0, short)
    assert len(traces) == n_long


def test_a_fold_search_cut_short_accepts_its_best_probe_only_when_p_is_pinned():
    """`_best_probe` (the fallback when a probe of the turning-point search fails): with
    p(s) = p* - c (s - s*)^2 / 2, a probe of slope t_p lies t_p^2 / (2 c) below p*; the best
    probe is accepted when that is below FOLD_P_TOL, not otherwise, and never without both
    ends of the bracket."""
    from types import SimpleNamespace

    from bistrip_jax.continuation import _special_points as sp

    c, s_star = 2e-2, 0.05  # p'' and the turn, as at the ring's covered circle (2.6e-3 / 0.12)

    def pt(s, ok=True):
        t_p = -c * (s - s_star)
        return SimpleNamespace(record=np.bool_(ok), t=np.array([0.0, t_p]), x=np.array([s, 1.0]))

    a, b = 0.0, 0.1
    near = s_star + 1e-6  # slope 2e-8: gap 1e-14
    cache = {a: pt(a), b: pt(b), near: pt(near), near + 1e-8: pt(near + 1e-8, ok=False)}
    x, ok = sp._best_probe(cache, a, b, np.array([b, 1.0]))
    assert ok and x[0] == near
    far = s_star + 1e-3  # slope 2e-5: gap 1e-8 > FOLD_P_TOL
    cache = {a: pt(a), b: pt(b), far: pt(far), far + 1e-8: pt(far + 1e-8, ok=False)}
    x, ok = sp._best_probe(cache, a, b, np.array([b, 1.0]))
    assert not ok and x[0] == b
    x, ok = sp._best_probe({a: pt(a), near: pt(near)}, a, b, np.array([b, 1.0]))
    assert not ok


@pytest.mark.parametrize("zone, located_within", [
    ((0.0425, 1e-3), 1e-15),  # Brent's first probe fails, the turn beside it: the search goes on to it
    ((0.0500, 2e-5), 1e-10),  # around the turn: the probes beside it pin p (gap <= 9e-12 < FOLD_P_TOL)
    ((0.0500, 3e-2), None),  # no probe beside it converges within the nudges: not located
])
def test_a_fold_search_goes_on_beside_a_probe_that_fails(monkeypatch, zone, located_within):
    """`_locate_fold_along_branch` on synthetic probes `p(s) = p* - c (s - s*)^2 / 2 -
    k (s - s*)^3` (the cubic term puts Brent's first, secant probe at 0.0425, off the turn
    s* = 0.05) whose solves fail within `r` of `s_f` (as next to a branch point on the
    branch, e.g. the ring's 5-covered circle): a failed probe does not end the search;
    the nearest probes beside it that converge (:data:`FOLD_NUDGES` of the bracket)
    re-bracket the turn where the sign change is on one side (then Brent goes on to
    `locate_atol`), and pin it by the best probe where it lies between them.  Where no
    probe beside it converges, the fold is not located (`x_b`, as before)."""
    from types import SimpleNamespace

    from bistrip_jax.continuation import _special_points as sp

    c, k, s_star, p_star = 2e-2, 2e-2, 0.05, 1.0
    s_f, r = zone
    probes = []

    def line(s):
        probes.append(s)
        e = s - s_star
        return SimpleNamespace(record=np.bool_(abs(s - s_f) >= r), t=np.array([0.0, -c * e - 3 * k * e**2]),
                               x=np.array([s, p_star - c * e**2 / 2 - k * e**3]))

    b = 0.1
    monkeypatch.setattr(sp, "_line_probes", lambda *args: (line, (0.0, b), b))
    xa, xb, ta, tb = line(0.0).x, line(b).x, line(0.0).t, line(b).t  # the branch's own points
    alg = _alg(10)  # locate_atol 1e-14, locate_ptol 0: Brent to the turn
    x, ok, _ = sp._locate_fold_along_branch(None, alg, xa, ta, xb, np.ones(2), tb)
    assert any(abs(s - s_f) < r for s in probes)  # a probe failed
    if located_within is None:
        assert not ok and np.array_equal(x, xb)
    else:
        assert ok and p_star - x[1] < located_within, (x, probes)
        assert len(probes) < 40


@pytest.mark.parametrize("corrector", [NewtonCorrector(), BroydenCorrector()], ids=["newton", "broyden"])
def test_jacobian_at_is_the_jacobian_where_no_solve_is_possible(corrector):
    # `jacobian_at`: the step's program in its evaluate mode, no step. At the pitchfork of
    # o2_pitchfork (u = 0, p = 0) F_u = 0 and every bordered system of a start solve is
    # singular; the Jacobian it returns is jax.jacfwd's there and elsewhere (the same
    # forward pass, compiled inside another program: equal to round-off, entries O(1)),
    # whatever the corrector.
    problem = ContinuationProblem(o2_pitchfork)
    alg = _alg(10, corrector)
    for x in (jnp.array([0.0, 0.0, 0.0]), jnp.array([0.3, -0.2, 0.15])):
        J = jacobian_at(problem, alg, x)
        np.testing.assert_allclose(np.asarray(J), np.asarray(problem.jacobian(x)), rtol=0, atol=1e-15)
        assert np.all(np.isfinite(np.asarray(J)))
