"""Closed-form thresholds (sec. 5)."""

import jax
import numpy as np
import pytest

from bistrip_jax import analysis, base_state, model

from .helpers import DEFAULT_SCENE


def test_default_scene_ridge_threshold():
    # paper sec. 7: 0.177; eq:RidgeModeCriterion gives 0.17751. 1e-4 = rounding of 0.1775.
    assert abs(analysis.ridge_threshold(155.0, 0.535, 2) - 0.1775) < 1e-4


def test_default_scene_centerline_threshold_from_the_equation():
    """The paper quotes 2.612; eq:centerlineModeCriterion gives
    beta_n = beta0 + 7 tan(beta0)/(2 Kr_bar) = 0.54838 (docs/discrepancies.md)."""
    b = analysis.centerline_threshold(155.0, 0.535, 2)
    np.testing.assert_allclose(b, 0.535 + 7 * np.tan(0.535) / 310.0, rtol=1e-14)
    assert abs(b - 0.5484) < 1e-4
    # the quoted 2.612 is the same equation with Kr_bar = 1 (2.6093 at beta0 = 0.535)
    assert abs(analysis.centerline_threshold(1.0, 0.535, 2) - 2.612) < 5e-3


@pytest.mark.parametrize("Kr, b0", [(155.0, 0.535), (40.0, 0.9), (3.0, 0.2), (1e4, 1.4)])
@pytest.mark.parametrize("n", [2, 3, 5, 11])
def test_thresholds_solve_the_prestress_criteria(Kr, b0, n):
    """Independent route: at the returned beta_n the prestress M_II^0
    (eq:momentPreStress-Explicit) satisfies the criteria of sec. 5 as written there:
    eq:centerlineModeCriterion-Pre, M_II^0 r0 / (4 B) + (n^2 - 1) = 0, and the ridge
    criterion in the form of eq:strainIncrements-II-DiffEq, whose bracket must equal -n^2
    for psi_II ~ exp(i n s)."""
    bc = analysis.centerline_threshold(Kr, b0, n)
    assert abs(base_state.prestress_moment(Kr, b0, bc) / 4 + (n**2 - 1)) < 1e-9 * n**2
    br = analysis.ridge_threshold(Kr, b0, n)
    t = np.tan(b0)
    bracket = t**2 / 2 + Kr - 0.5 * (t + 1 / (np.sin(b0) * np.cos(b0))) * (2 * b0 - 2 * br) * Kr
    assert abs(bracket + n**2) < 1e-9 * (Kr + n**2)
    # which side: ridge overcurved, centerline undercurved (sec. 5.6, 5.7)
    assert base_state.prestress_moment(Kr, b0, br) > 0 > base_state.prestress_moment(Kr, b0, bc)


def test_broadcasting_and_ordering():
    Kr = np.array([1.0, 155.0, 1e6])[:, None, None]
    b0 = np.array([0.1, 0.535, 1.5])[None, :, None]
    n = np.arange(2, 7)[None, None, :]
    r = analysis.ridge_threshold(Kr, b0, n)
    c = analysis.centerline_threshold(Kr, b0, n)
    assert r.shape == c.shape == (3, 3, 5)
    assert np.all(np.diff(r, axis=-1) < 0) and np.all(np.diff(c, axis=-1) > 0)
    rm, cm, tm = jax.jit(analysis.threshold_map)(Kr, b0, n)
    np.testing.assert_allclose(rm, r, rtol=1e-13)  # jit fuses ops: last-digit round-off
    np.testing.assert_allclose(cm, c, rtol=1e-13)
    np.testing.assert_allclose(tm[..., 0], base_state.transition_beta_n(Kr[..., 0], b0[..., 0]), rtol=1e-13)


def test_threshold_table_first_instabilities_and_admissibility():
    t = analysis.threshold_table(155.0, 0.535, n_max=4)
    dec, inc = t.first
    assert (dec.family, dec.n) == ("ridge", 2) and abs(dec.beta_n - t.ridge[0]) < 1e-15
    assert (inc.family, inc.n) == ("centerline", 2) and abs(inc.beta_n - t.centerline[0]) < 1e-15
    assert t.centerline_admissible.all()
    # soft ridge: the centerline threshold beta0 + 7 tan(beta0)/2 exceeds pi/2
    soft = analysis.threshold_table(1.0, 0.535, n_max=3)
    assert not soft.centerline_admissible[0] and not soft.first[1].admissible


@pytest.mark.parametrize(
    "args, match",
    [
        ((155.0, 0.0, 2), "beta0 must lie in"),
        ((155.0, 1.58, 2), "beta0 must lie in"),
        ((-1.0, 0.5, 2), "Kr_bar must be finite and > 0"),
        ((float("inf"), 0.5, 2), "Kr_bar must be finite"),
        ((155.0, 0.5, 1), "n must be an integer >= 2"),
        ((155.0, 0.5, 2.5), "n must be an integer >= 2"),
    ],
)
@pytest.mark.parametrize("fn", [analysis.ridge_threshold, analysis.centerline_threshold])
def test_bad_input(fn, args, match):
    with pytest.raises(ValueError, match=match):
        fn(*args)
