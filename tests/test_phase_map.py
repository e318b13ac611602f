"""The stable-state map (scenes.phase_map, ``bistrip phase-map``)."""

import json
import math

import numpy as np
import pytest

from bistrip_jax import (
    FamilyBoundary,
    RingParameters,
    centerline_end,
    centerline_threshold,
    diagram_check,
    gamma_from_beta0,
    phase_map,
    ridge_threshold,
)
from bistrip_jax.cli.main import main
from bistrip_jax.scenes._phase_map import CENTERLINE, CIRCLE, RIDGE, UNKNOWN, region_labels

KR, BETA0 = 155.0, 0.535

#: the default scene's ridge fold (Dopri8 32 x 8, docs/criticality.md) and the degenerate
#: point of its fold curve in beta0 (tests/test_fold_curve.py)
FOLD_DEFAULT, BETA0_DEGENERATE = 0.1956087106832755, 0.27214


@pytest.mark.parametrize("argv, needle", [
    (["--Kr", "0"], "Kr_bar must be finite and > 0"),
    (["--Kr", "-3"], "Kr_bar must be finite and > 0"),
    (["--beta0-range", "0.5", "1.7"], "beta0 range must be A < B inside (0, pi/2)"),
    (["--beta0-range", "0.6", "0.5"], "beta0 range must be A < B"),
    (["--beta0-range", "0", "0.5"], "beta0 range must be A < B"),
    (["--gamma-range", "0", "1"], "gamma range must be A < B inside (0, 2*pi)"),
    (["--gamma", "--beta0-range", "0.2", "1.6"], "beta0 range must be A < B inside (0, pi/2)"),
    (["--beta0-range", "0.2", "0.3", "--gamma-range", "1", "2"], "not both"),
    (["--beta-n-range", "0", "2"], "beta_n range must be A < B inside [-pi/2, pi/2]"),
    (["--num-beta0", "1"], "--num-beta0 must be an integer >= 2"),
    (["--criticality-samples", "-1"], "--criticality-samples must be an integer >= 0"),
])
def test_cli_bad_input_exit_2_nothing_written(tmp_path, capsys, argv, needle):
    """Bad input fails in the argument checks, before any solve (each case takes
    milliseconds): exit 2, the message on stderr, nothing on stdout, no folder."""
    out = tmp_path / "out"
    assert main(["phase-map", *argv, "--out", str(out), "--json"]) == 2
    err = capsys.readouterr()
    assert needle in err.err and err.out == ""
    assert not out.exists()


def test_cli_out_an_existing_file_exit_2(tmp_path, capsys):
    """--out naming a file fails before any solve; the file is left as it was."""
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["phase-map", "--out", str(f)]) == 2
    assert "--out must be a folder" in capsys.readouterr().err and f.read_text() == "x"


def test_centerline_end_is_the_triply_covered_circles_threshold():
    """At the default scene the closed form equals the centerline branch's largest beta_n on
    the diagram, 1.269180 (docs/discrepancies.md, 7 digits quoted: 5e-7), and the
    centerline threshold of the circle of radius 1/3 written out (Kr_bar / 9,
    cos beta0' = cos beta0 / 3, n = 2/3: beta0' + (2 n^2 - 1) tan beta0' / (2 Kr_bar / 9)),
    to round-off."""
    e = float(centerline_end(KR, BETA0))
    assert abs(e - 1.269180) < 5e-7
    b = math.acos(math.cos(BETA0) / 3)
    assert abs(e - (b + (2 * (2 / 3) ** 2 - 1) * math.tan(b) / (2 * KR / 9))) < 1e-14


def _synthetic():
    """Boundaries without a solve: a ridge fold 0.02 above the threshold over beta0 >= 0.3
    (subcritical there, supercritical below), the centerline supercritical, and the ridge
    undetermined above 0.9."""
    b = np.linspace(0.3, 0.9, 7)
    ridge = FamilyBoundary(family="ridge", fold_beta0=b, fold_beta_n=np.asarray(ridge_threshold(KR, b, 2)) + 0.02,
                           known=(0.1, 0.9), subcritical=(0.3, 0.9), degenerate=(), end_reasons=(),
                           start_beta0=0.5)
    ctl = FamilyBoundary(family="centerline", fold_beta0=np.zeros(0), fold_beta_n=np.zeros(0), known=(0.1, 1.2),
                         subcritical=None, degenerate=(), end_reasons=(), start_beta0=None)
    return ridge, ctl


def test_region_labels_follow_the_boundaries():
    """Cheap (closed forms and a spline, one call): just inside and outside each boundary
    (1e-9 rad: far above round-off, far below the grid) the bits switch as the boundaries
    say."""
    ridge, ctl = _synthetic()
    b0 = np.array([0.2, 0.5, 1.0])
    thr_r = np.asarray(ridge_threshold(KR, b0, 2))
    thr_c = np.asarray(centerline_threshold(KR, b0, 2))
    end = centerline_end(KR, b0)
    e = 1e-9
    probes = [thr_r - e, thr_r + e, thr_r + 0.02 - e, thr_r + 0.02 + e, thr_c - e, thr_c + e, end - e, end + e]
    lab = region_labels(KR, b0, np.stack(probes), ridge, ctl)  # rows: the probes, columns: b0
    # beta0 = 0.2: supercritical ridge, its edge is the threshold
    assert lab[0, 0] == RIDGE and lab[1, 0] == CIRCLE
    # beta0 = 0.5: subcritical, bistable between threshold and fold, then the circle, the
    # centerline above its threshold up to the triply covered circle
    assert list(lab[:, 1]) == [RIDGE, CIRCLE | RIDGE, CIRCLE | RIDGE, CIRCLE, CIRCLE, CENTERLINE, CENTERLINE, 0]
    # beta0 = 1.0: the ridge undetermined (the whole column flagged), the circle still known
    assert lab[1, 2] == CIRCLE | UNKNOWN and lab[0, 2] == UNKNOWN


@pytest.fixture(scope="module")
def default_map():
    """The map over beta0 in (0.25, 0.6) (the degenerate point and the default scene inside)
    at Kr_bar = 155, a2 sampled at the two ends."""
    return phase_map(KR, (0.25, 0.6), num_beta0=36, num_beta_n=401, criticality_samples=2)


@pytest.mark.slow
def test_map_boundaries_are_the_thresholds_and_the_fold_curve(default_map):
    """The ridge edge at the default scene is the diagram's fold (the fold curve starts
    there, a knot of the spline: 1e-10, the fold solve's convergence); the fold between the
    curve's points by the spline, estimated error below 1e-6 (measured 2.4e-8 over
    0.27..1.2); the degenerate point is the fold curve's (1e-5, as in test_fold_curve:
    on this range the curve's own location fails and the map extrapolates sqrt(window) from
    its last points, 4e-4 .. 8e-4 away, whose O(distance^2) error is ~1e-7); below it the
    ridge edge is the closed-form threshold exactly, above it the fold, strictly above the
    threshold; the criticality samples agree (ridge supercritical at 0.25 < 0.27214,
    subcritical at 0.6; centerline supercritical at both); the grid's labels change exactly
    at the closed-form thresholds (on every column:
    the first row above each threshold is the first with the circle bit)."""
    pm = default_map
    assert abs(float(pm.ridge.edge(KR, np.array([BETA0]))[0]) - FOLD_DEFAULT) < 1e-10
    assert pm.ridge.interpolation_error() < 1e-6
    (d,) = pm.ridge.degenerate
    assert abs(d["beta0"] - BETA0_DEGENERATE) < 1e-5
    assert abs(d["beta_n"] - float(ridge_threshold(KR, d["beta0"], 2))) < 1e-8
    below, above = pm.beta0 < d["beta0"], pm.beta0 > d["beta0"]
    np.testing.assert_array_equal(pm.ridge_edge[below], pm.ridge_threshold[below])
    assert np.all(pm.ridge_edge[above] > pm.ridge_threshold[above])
    crit = {(c["family"], round(c["beta0"], 6)): c["criticality"] for c in pm.criticality}
    assert crit == {("ridge", 0.25): "supercritical", ("ridge", 0.6): "subcritical",
                    ("centerline", 0.25): "supercritical", ("centerline", 0.6): "supercritical"}
    assert not np.any(pm.labels & UNKNOWN)
    circle = (pm.labels & CIRCLE) > 0
    for j in range(len(pm.beta0)):
        rows = np.flatnonzero(circle[:, j])
        assert pm.beta_n[rows[0]] > pm.ridge_threshold[j] >= pm.beta_n[rows[0] - 1]
        top = rows[-1] + 1
        if top < len(pm.beta_n):
            assert pm.beta_n[top - 1] < pm.centerline_threshold[j] <= pm.beta_n[top]
    # bistable circle + ridge only above the degenerate point, on every column whose window
    # is wider than two rows, 0.0079 (narrower ones may fall between rows): the window is
    # 0.0040 at 0.4 and 0.018 at 0.535 (docs/phase_map.md), so the 16 columns 0.45 .. 0.6
    # (measured) and at least 12; no other bistable region
    bist = ((pm.labels & 7) == CIRCLE | RIDGE).any(axis=0)
    wide = pm.ridge_edge - pm.ridge_threshold > 2 * (pm.beta_n[1] - pm.beta_n[0])
    assert not np.any(bist[below]) and np.all(bist[wide]) and wide.sum() >= 12
    assert set(np.unique(pm.labels & 7)) <= {CIRCLE, RIDGE, CENTERLINE, CIRCLE | RIDGE, 0}


@pytest.mark.slow
def test_map_agrees_with_the_default_diagrams_stability(default_map):
    """The map's claims at beta0 = 0.535 against the default diagram's stability verdicts
    (ring_diagram, discrete energy N = 128): every resolved stable point of the ridge
    branch lies below the map's ridge edge (the fold) and every resolved unstable one on
    the leg between threshold and fold; every resolved centerline point is stable and lies
    between its threshold and the triply covered circle; the discrete circle's stable
    interval is the closed-form one to its grid error (1.5e-5 at N = 128,
    docs/stability.md: 3e-5)."""
    from bistrip_jax import DiagramSettings, ring_diagram

    d = ring_diagram(RingParameters(KR, BETA0, BETA0), DiagramSettings())
    check = diagram_check(default_map, d)
    for name in ("ridge_n2", "centerline_n2"):
        assert check[name]["stable_outside_map"] == [] and check[name]["unstable_outside_leg"] == [], check[name]
    assert check["ridge_n2"]["unstable_span"] is not None  # the leg was sampled
    assert check["centerline_n2"]["unstable_span"] is None
    np.testing.assert_allclose(check["circle"]["diagram"], check["circle"]["closed_form"], atol=3e-5)


@pytest.mark.slow
def test_cli_gamma_axis_json_and_files(tmp_path, capsys):
    """``--gamma``: the columns evenly spaced in gamma = 2 pi (1 - cos beta0) (round-off),
    the JSON keys, the four files; no criticality samples (the centerline then recorded as
    assumed supercritical)."""
    out = tmp_path / "pm"
    assert main(["phase-map", "--Kr", "155", "--gamma", "--beta0-range", "0.5", "0.56", "--num-beta0", "7",
                 "--num-beta-n", "50", "--criticality-samples", "0", "--out", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert {"Kr_bar", "axis", "columns", "ridge", "centerline", "degenerate", "criticality", "regions",
            "assumptions", "region_bits", "unknown_fraction"} <= set(rec)
    assert rec["axis"] == "gamma" and rec["criticality"] == []
    assert "assumed supercritical" in rec["centerline"]["end_reasons"][0]
    g = np.asarray(rec["columns"]["gamma"])
    np.testing.assert_allclose(np.diff(g), np.diff(g)[0], rtol=1e-12)
    np.testing.assert_allclose(g, np.asarray(gamma_from_beta0(np.asarray(rec["columns"]["beta0"]))), rtol=1e-12)
    assert {p.name for p in out.iterdir()} == {"phase_map.json", "phase_map.npz", "phase_map.csv", "phase_map.png"}
    z = np.load(out / "phase_map.npz")
    assert z["labels"].shape == (50, 7)


def test_extrapolated_degenerate_recovers_a_quadratic_window():
    """Cheap (no solve): a fold curve that ended at a small amplitude without locating its
    degenerate point, with a window exactly 3 (beta0 - b*)^2 (+ 5 (beta0 - b*)^3, the next
    term): the extrapolation of sqrt(window) from the last four points, 4e-4 .. 8e-4 from
    b*, gives b* to 2e-6 (the cubic term's O(distance^2) shift, 5/6 x 6e-4^2 = 3e-7, with
    margin) and beta_n the threshold there."""
    from types import SimpleNamespace

    from bistrip_jax.scenes._phase_map import _extrapolated_degenerate

    b_star = 0.27214
    b = b_star + np.array([8e-4, 6.7e-4, 5.3e-4, 4e-4])
    thr = np.asarray(ridge_threshold(KR, b, 2))
    d = b - b_star
    c = SimpleNamespace(end_reason="the fold's amplitude fell to 0 but the fixed-amplitude solves next to it did "
                        "not converge", family="ridge", beta0=b, beta_n=thr + 3 * d**2 + 5 * d**3, threshold=thr,
                        Kr_bar=np.full(4, KR))
    deg = _extrapolated_degenerate(c)
    assert abs(deg["beta0"] - b_star) < 2e-6
    assert abs(deg["beta_n"] - float(ridge_threshold(KR, deg["beta0"], 2))) < 1e-15
    assert _extrapolated_degenerate(SimpleNamespace(**dict(vars(c), end_reason="reached beta0 = 0.25"))) is None
