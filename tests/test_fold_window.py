"""The ridge window map from fold curves (`maps.fold_window_map`): its folds against the
branch continuation's folds at the same grid points (an independent route: the zero of
`dp/ds` on the branch, no fold system), the statuses on both sides of the degenerate
point, the degenerate point against the fold curve's, and resume from a store.  Bad
input fails before any solve."""

import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax.base_state import RingParameters
from bistrip_jax.maps import FoldWindowSettings, fold_window_map, status
from bistrip_jax.maps._fold_window import _extrapolation_weights
from bistrip_jax.scenes import fold_curve
from bistrip_jax.scenes._ring import circle_bifurcations, follow_branch
from bistrip_jax.solvers import Shooting

SOLVED, SUPER = status.to_code(status.RESULTS.solved), status.to_code(status.RESULTS.supercritical)


def test_extrapolation_weights_reproduce_polynomials():
    # Lagrange weights through 1, 2, 3 points reproduce constants, lines and quadratics
    # exactly (to round-off), whatever the spacing; more history than `order + 1` is unused
    S = jnp.array([0.5, 0.46, 0.40])
    f = lambda s: 0.3 - 2.0 * s + 7.0 * s**2  # noqa: E731
    for n, order, exact in ((1, 2, lambda s: f(0.5)), (2, 2, None), (3, 2, f), (3, 1, None)):
        w = _extrapolation_weights(S, jnp.asarray(n), 0.34, order)
        k = min(n, order + 1)
        assert np.all(np.asarray(w)[k:] == 0.0)
        np.testing.assert_allclose(float(jnp.sum(w)), 1.0, rtol=0, atol=1e-14)
        if exact is not None:
            np.testing.assert_allclose(float(w @ f(S)), float(exact(0.34)), rtol=0, atol=1e-14)
    w = _extrapolation_weights(S, jnp.asarray(2), 0.34, 2)  # the line through two points
    np.testing.assert_allclose(float(w @ (1.0 + 3.0 * S)), 1.0 + 3.0 * 0.34, rtol=0, atol=1e-14)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(order=3), "order"), (dict(tol=0.1), "tol"), (dict(max_steps=0), "max_steps"),
    (dict(min_amplitude=0.0), "min_amplitude")])
def test_settings_reject_bad_values(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        FoldWindowSettings(**kwargs)


@pytest.mark.parametrize("workers", [0, 1.5, True])
def test_workers_must_be_a_positive_integer(workers):
    with pytest.raises(ValueError, match="workers"):
        fold_window_map([100.0], [0.4], workers=workers)


@pytest.mark.parametrize("Kr, b0, needle", [
    ([200.0, 100.0], [0.4, 0.5], "increase"), ([100.0], [0.4, 0.4], "distinct"),
    ([-1.0], [0.4], "Kr_bar"), ([100.0], [1.7], "beta0")])
def test_bad_grid_fails_before_any_solve(Kr, b0, needle):
    with pytest.raises(ValueError, match=needle):
        fold_window_map(Kr, b0)


class _DictStore:
    def __init__(self):
        self.tiles, self.saved = {}, 0

    def load(self, key, index):
        return self.tiles.get((key, index))

    def save(self, key, index, arrays, meta):
        self.tiles[(key, index)] = dict(arrays)
        self.saved += 1


@pytest.fixture(scope="module")
def small_map():
    sh = Shooting()  # the per-point window map's discretisation (32 x 8 Tsit5)
    Kr = np.array([120.0, 155.0, 200.0])
    b0 = np.linspace(0.25, 0.55, 7)  # spacing 0.05; the degenerate point of Kr 155 is near 0.272
    store = _DictStore()
    return sh, Kr, b0, store, fold_window_map(Kr, b0, FoldWindowSettings(shooting=sh), store=store)


@pytest.mark.slow
def test_folds_equal_the_branch_continuation_folds(small_map):
    sh, Kr, b0, _, m = small_map
    # the fold of the branch continuation (the diagram's route: switch at the branch point,
    # pseudo-arclength, fold located as the zero of dp/ds) at two grid points; both routes
    # solve the same discrete BVP, so they agree to their tolerances: 1e-7 (the issue's
    # target; the continuation locates its fold to ~1e-9 in beta_n)
    for i, j in ((1, 5), (2, 3)):
        params = RingParameters(Kr[i], b0[j], 0.0)
        bp = [b for b in circle_bifurcations(params, sh, (-1.5, 1.5), ns=(2,), families=("ridge",))][0]
        br = follow_branch(bp, params, sh)
        assert m["status"][i, j] == SOLVED
        assert abs(m["fold"][i, j] - br.folds[0]) < 1e-7, (i, j, m["fold"][i, j], br.folds[0])
    solved = m["status"] == SOLVED
    assert solved.sum() >= 12
    assert np.all(m["width"][solved] > 0)  # subcritical: the fold lies beyond the threshold
    assert np.all(np.abs(m["mu"][solved]) < 1e-4)


@pytest.mark.slow
def test_statuses_split_at_the_degenerate_point(small_map):
    sh, Kr, b0, _, m = small_map
    for i in range(Kr.size):
        d = m["degenerate_beta0"][i]
        assert np.isfinite(d), (i, m["status"][i])
        # every point above the row's degenerate point has its fold; every point below is
        # supercritical (the window has closed), a normal status, with NaN values
        assert np.all(m["status"][i, b0 > d] == SOLVED), (i, d, m["status"][i])
        assert np.all(m["status"][i, b0 < d] == SUPER), (i, d, m["status"][i])
        assert np.all(np.isnan(m["fold"][i, b0 < d]))
    # the degenerate beta0 grows as Kr_bar falls (44.2 at beta0 = 0.535, 0.272 at Kr 155)
    assert np.all(np.diff(m["degenerate_beta0"]) < 0)


@pytest.mark.slow
def test_degenerate_point_against_the_fold_curve(small_map):
    # the map's degenerate point (the zero of A^2 extrapolated linearly from the two
    # solved folds before it, 0.05 apart in beta0) against the fold curve's (folds
    # solved at fixed small amplitudes, extrapolated to 0: exact to ~1e-8).  The linear
    # extrapolation of A^2 errs by its curvature times the distance squared: the
    # tolerance 1e-2 is a fifth of the grid spacing (measured: see docs/maps.md)
    sh, Kr, b0, _, m = small_map
    curve = fold_curve(RingParameters(155.0, 0.45, 0.0), "ridge", 2, vary="beta0", to=0.2, shooting=sh)
    assert curve.degenerate is not None, curve.end_reason
    assert abs(m["degenerate_beta0"][1] - curve.degenerate["beta0"]) < 1e-2
    # its beta_n is the closed-form threshold at the estimate, next to the fold curve's
    assert abs(m["degenerate_beta_n"][1] - curve.degenerate["beta_n"]) < 2e-2


@pytest.mark.slow
def test_resume_loads_every_row(small_map):
    sh, Kr, b0, store, m = small_map
    saved = store.saved
    again = fold_window_map(Kr, b0, FoldWindowSettings(shooting=sh), store=store)
    assert store.saved == saved and again["info"]["loaded"] == list(range(Kr.size))
    for k in ("fold", "status", "degenerate_beta0"):
        np.testing.assert_array_equal(again[k], m[k])


@pytest.mark.slow
def test_row_chunks_on_threads_give_the_one_chain_map(small_map):
    # the fixture's map ran its 3 rows in 2 chunks on 2 threads (the default), the second
    # chunk's row without a reference row; one chain of rows predicts every row from the
    # previous one.  Different predictors, the same converged folds: Newton's last step
    # is below tol = 1e-6 and convergence quadratic, so they agree far below 1e-9
    sh, Kr, b0, _, m = small_map
    assert m["info"]["workers"] == 2
    one = fold_window_map(Kr, b0, FoldWindowSettings(shooting=sh), workers=1)
    np.testing.assert_array_equal(one["status"], m["status"])
    solved = m["status"] == SOLVED
    assert np.max(np.abs(one["fold"][solved] - m["fold"][solved])) < 1e-9
    assert np.max(np.abs(one["degenerate_beta0"] - m["degenerate_beta0"])) < 1e-6
