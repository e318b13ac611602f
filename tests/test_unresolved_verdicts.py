"""Stability verdicts the numerics cannot support are flagged *unresolved*, never counted
as a change of stability (`scenes.ring_diagram.resolved_points`, ``docs/stability.md``)."""

import numpy as np
import pytest

from bistrip_jax.base_state import RingParameters
from bistrip_jax.scenes._ring_diagram import (
    STABILITY_MU_TOL,
    DiagramSettings,
    RingBranchStability,
    resolved_points,
    ring_diagram,
)


def _stability(num, polished, mu):
    num, polished, mu = np.asarray(num), np.asarray(polished, dtype=bool), np.asarray(mu, dtype=float)
    P = len(num)
    z = np.zeros(P)
    return RingBranchStability(num_unstable=num, stable=(num == 0) & polished, polished=polished,
                               eigenvalues=np.zeros((P, 4)), kkt_sampled=z, kkt=z, shift_rayleigh=z,
                               beta_n_shift=z, abs_mu=np.abs(mu), resolved=resolved_points(polished, mu))


def test_resolved_is_polished_and_mu_within_the_tolerance():
    mu = np.array([0.0, STABILITY_MU_TOL, -STABILITY_MU_TOL, 1.01 * STABILITY_MU_TOL, -5e-5, 0.0])
    polished = np.array([True, True, True, True, True, False])
    np.testing.assert_array_equal(resolved_points(polished, mu), [True, True, True, False, False, False])
    with pytest.raises(ValueError, match=r"same shape, got \(6,\) and \(2,\)"):
        resolved_points(polished, mu[:2])
    with pytest.raises(ValueError, match="mu_tol must be a finite number > 0, got 0"):
        resolved_points(polished, mu, mu_tol=0)


def test_changes_are_counted_between_resolved_points_only():
    """The counts 2 -> 0 -> 2 -> 1 -> 2 of the n = 3 ridge branch past its fold, where the
    0 is an unpolished point and the 1 a point with |mu| = 2e-5: no change; the one real
    change (2 -> 3, both points resolved) is reported between its two points, across the
    unresolved point between them."""
    bn = np.linspace(0.0, -0.6, 7)
    s = _stability(num=[2, 2, 0, 2, 1, 2, 3], polished=[1, 1, 0, 1, 1, 1, 1],
                   mu=[1e-9, 1e-8, 2e-5, 1e-8, 2e-5, 5e-7, 3e-7])
    summary = s.summary(bn)
    assert summary["changes"] == [dict(between=[float(bn[5]), float(bn[6])], unstable_before=2, unstable_after=3)]
    assert summary["num_unresolved"] == 2 and summary["unresolved_points"] == [float(bn[2]), float(bn[4])]
    assert summary["unpolished_points"] == [float(bn[2])]
    assert summary["resolved"] == [True, True, False, True, False, True, True]
    arrays, meta = s.to_record()
    assert meta["num_unresolved"] == 2
    again = RingBranchStability.from_record(arrays)
    np.testing.assert_array_equal(again.resolved, s.resolved)
    with pytest.raises(ValueError, match=r"needs \['resolved'\]"):
        RingBranchStability.from_record({k: v for k, v in arrays.items() if k != "resolved"})
    # a resolved change on either side of an unresolved point is still found
    s2 = _stability(num=[1, 0, 0], polished=[1, 0, 1], mu=[0.0, 0.0, 0.0])
    assert s2.summary(bn[:3])["changes"][0]["between"] == [float(bn[0]), float(bn[2])]


def test_plot_marks_the_unresolved_points():
    from bistrip_jax.plotting._diagram import plot_diagram

    bn = np.linspace(0.2, -0.1, 6)
    b = dict(beta_n=bn, I_r=np.linspace(0.1, 0.6, 6), I_c=np.zeros(6), family="ridge", n=3, folds=[],
             bifurcation=0.166)
    bad = np.array([0, 0, 0, 1, 0, 1], dtype=bool)
    fig = plot_diagram({"ridge_n3": b}, [], (-0.2, 0.3), stability={"ridge_n3": np.ones(6, bool)},
                       unresolved={"ridge_n3": bad})
    for ax, key in zip(fig.axes, ("I_r", "I_c")):
        squares = [ln for ln in ax.lines if ln.get_marker() == "s" and len(ln.get_xdata())]
        assert len(squares) == 1
        np.testing.assert_array_equal(squares[0].get_xdata(), bn[bad])
        np.testing.assert_array_equal(squares[0].get_ydata(), b[key][bad])
    with pytest.raises(ValueError, match=r"unresolved\['ridge_n3'\] has 2 values for 6 points"):
        plot_diagram({"ridge_n3": b}, [], (-0.2, 0.3), unresolved={"ridge_n3": bad[:2]})


@pytest.mark.slow  # the n = 3 ridge branch and its stability: ~80 s on 2 cores (592 s at load average ~18)
def test_n3_ridge_branch_changes_stability_only_at_its_fold():
    """`bistrip diagram --n 3` on the default scene: past its fold the ridge n = 3 branch
    runs with |mu| up to ~5e-5 and its raw counts flip between neighbouring points
    (unpolished points, polishes that land elsewhere; measured 2 -> 0 -> 2 -> 1 -> 0 -> 2 at
    acf72ed, four flips on 20 points from the switch's first step, docs/numerics.md).  Every such
    point is unresolved; among the resolved ones the count changes once, 3 -> 2, at the
    fold (one eigenvalue through zero, as on the n = 2 branch: 1 -> 0 at its fold)."""
    params = RingParameters(155.0, 0.535, 0.535)
    d = ring_diagram(params, DiagramSettings(families=("ridge",), ns=(3,), workers=1))
    b, s = d.branches[0], d.stability[0]
    summary = s.summary(b.beta_n)
    raw_flips = int(np.sum(np.diff(s.num_unstable) != 0))
    assert raw_flips >= 3, raw_flips  # the symptom is there: two changes or more besides the fold's
    assert np.all(s.abs_mu[s.resolved] <= STABILITY_MU_TOL)
    assert not np.any(s.resolved & ~s.polished)
    assert len(summary["changes"]) == 1, summary["changes"]
    (change,) = summary["changes"]
    assert (change["unstable_before"], change["unstable_after"]) == (3, 2)
    (fold,) = b.folds
    lo, hi = sorted(change["between"])
    assert lo - 1e-3 <= fold <= hi + 1e-3, (fold, change)  # the two points about the fold
    assert summary["num_unresolved"] >= raw_flips


@pytest.mark.slow  # the adaptive n = 3 ridge branch and its stability: 132 s on 2 cores at load 3
def test_n3_ridge_branch_on_the_adaptive_mesh_is_resolved_everywhere():
    """`bistrip diagram --n 3 --mesh adaptive`: the mesh follows the localising profile past
    the fold, so the whole branch to beta_n = -0.2 has |mu| <= 1e-6 (measured: 3.5e-7 at
    most, 64 points), every point is resolved and polished, and the count of unstable
    directions changes exactly once, 3 -> 2 at the fold, where the third-lowest eigenvalue
    goes through zero (docs/stability.md): no raw flip anywhere."""
    from bistrip_jax.solvers import MeshAdaptation

    params = RingParameters(155.0, 0.535, 0.535)
    d = ring_diagram(params, DiagramSettings(families=("ridge",), ns=(3,), workers=1, max_points=200,
                                             mesh=MeshAdaptation()))
    b, s = d.branches[0], d.stability[0]
    assert float(b.beta_n[-1]) <= -0.2 + 1e-9, b.end_reason  # the whole range
    assert np.max(np.abs(b.mu)) <= STABILITY_MU_TOL
    assert np.all(s.resolved) and np.all(s.polished)
    assert int(np.sum(np.diff(s.num_unstable) != 0)) == 1
    (change,) = s.summary(b.beta_n)["changes"]
    assert (change["unstable_before"], change["unstable_after"]) == (3, 2)
    (fold,) = b.folds
    lo, hi = sorted(change["between"])
    assert lo - 1e-3 <= fold <= hi + 1e-3, (fold, change)
