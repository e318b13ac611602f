"""Fit of Kr_bar to observed snap-back points (folds of the ridge branch):
fitting.fit_folds and ``bistrip fit fold``.

Independent routes used below: synthetic data from the fold system at a known Kr_bar;
implicit derivatives (jax.jacfwd through optimistix' root find) vs central differences of
re-solved folds.  The slow tests share one branch continuation (start_fold) and one set
of synthetic folds through a module fixture, on Tsit5 32 x 8 (five times cheaper per
fold solve than the diagram's Dopri8 32 x 8; the fold of the default scene agrees to 4e-7).
"""

import json
import math

import diffrax
import numpy as np
import pytest

from bistrip_jax import RingParameters, Shooting, fold_beta_n, start_fold
from bistrip_jax.cli.main import main
from bistrip_jax.fitting import fit_folds, fold_points

KR = 155.0
#: the rings' circular angles: around the default scene's 0.535, where the window is
#: ~0.02 wide and the fold well resolved by 32 segments
BETA0 = np.array([0.50, 0.515, 0.53, 0.545, 0.56])
SHOOTING = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Tsit5())


# ------------------------------------------------------------------ bad input (fast)

def _csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


@pytest.mark.parametrize("header, rows, extra, needle", [
    (None, None, [], "data file not found"),
    ("beta0,phi", [(0.5, 0.16), (0.52, 0.18)], [], "lacks column(s) beta_n"),
    ("beta0,beta_n", [(0.5, 0.16), (1.7, 0.18)], [], "beta0"),
    ("beta0,beta_n", [(0.5, 0.16)], [], "need at least 2 snap-back points"),
    ("beta0,beta_n", [(0.5, 0.16), (0.52, 0.18)], ["--fit-beta0"], "need at least 3 snap-back points"),
    ("beta0,beta_n", [(0.5, 0.16), (0.5, 0.161), (0.5, 0.159)], ["--fit-beta0"], "two different beta0"),
    ("beta0,beta_n", [(0.5, 0.16), (0.52, "x")], [], "is not a number"),
    ("beta0,beta_n", [(0.5, 0.16), (0.52, 2.0)], [], "beta_n must lie in"),
    ("beta0,beta_n", [(0.5, 0.16), (0.52, 0.18)], ["--Kr-init", "-1"], "Kr_bar_init must be > 0"),
])
def test_cli_bad_input_exits_2_before_any_solve(tmp_path, capsys, header, rows, extra, needle):
    """Bad data or options: exit 2 with the message, nothing written, no solve (fast: the
    checks come before the branch continuation)."""
    data = tmp_path / "missing.csv" if header is None else _csv(tmp_path / "d.csv", header, rows)
    out = tmp_path / "out"
    argv = ["fit", "fold", str(data), "--out", str(out)]
    argv += extra if "--Kr-init" in extra else ["--Kr-init", "150", *extra]
    assert main(argv) == 2
    err = capsys.readouterr()
    assert needle in err.err and err.out == "", err.err
    assert not out.exists()


def test_cli_requires_kr_init(tmp_path, capsys):
    data = _csv(tmp_path / "d.csv", "beta0,beta_n", [(0.5, 0.16), (0.52, 0.18)])
    assert main(["fit", "fold", str(data), "--out", str(tmp_path / "out")]) == 2
    assert "--Kr-init" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_library_bad_input():
    with pytest.raises(ValueError, match="same length"):
        fit_folds([0.5, 0.52], [0.16], Kr_bar_init=150.0)
    with pytest.raises(ValueError, match="non-finite"):
        fit_folds([0.5, 0.52], [0.16, math.nan], Kr_bar_init=150.0)
    with pytest.raises(ValueError, match="family"):
        fit_folds([0.5, 0.52], [0.16, 0.18], Kr_bar_init=150.0, family="hinge")


# ------------------------------------------------------------------ solves (slow)

@pytest.fixture(scope="module")
def truth():
    """Folds at Kr_bar = 155 at BETA0 (the synthetic snap-back points) and their start."""
    start = start_fold(RingParameters(KR, float(BETA0[0]), 0.0), SHOOTING)
    bn, dbn, ok, y, args = fold_points(KR, BETA0, shooting=SHOOTING, start=start)
    assert np.all(ok)
    return dict(beta_n=bn, dbeta_n=dbn, y=y, args=args, start=(y[0], args))


#: the noise pattern (one draw, scaled in the noise-scaling test)
NOISE = np.random.default_rng(0).standard_normal(BETA0.size)


@pytest.mark.slow
def test_fold_derivatives_equal_central_differences(truth):
    """d beta_fold / d(Kr_bar, beta0) from the implicit function theorem (fold_points'
    jax.jacfwd through the Newton solve) equals central differences of re-solved folds
    (steps 1e-2 in Kr_bar, 1e-4 in beta0: truncation ~h^2 f''' / 6, below 1e-8 relative;
    the folds are solved to 1e-11: rounding 1e-11 / h, 1e-7 relative in beta0).  The fold
    itself moves with Kr_bar (d/dKr_bar ~ 1e-4) and beta0 (d/dbeta0 ~ 1)."""
    args = truth["args"]
    for i in (0, 2, 4):
        y0 = truth["y"][i]
        for k, h in ((0, 1e-2), (1, 1e-4)):
            e = np.zeros(2)
            e[k] = h
            fp = float(fold_beta_n(KR + e[0], BETA0[i] + e[1], y0, args))
            fm = float(fold_beta_n(KR - e[0], BETA0[i] - e[1], y0, args))
            cd = (fp - fm) / (2 * h)
            assert abs(truth["dbeta_n"][i, k] - cd) <= 1e-6 * abs(cd), (i, k, truth["dbeta_n"][i, k], cd)


@pytest.mark.slow
def test_noise_free_recovery_and_fit_jacobian(truth):
    """Noise-free snap-back points at Kr_bar = 155, fit from 130 (16 % off): Kr_bar back to
    1e-6 relative (Levenberg--Marquardt to 1e-8 in log Kr_bar, converging quadratically on
    noise-free data; the folds are solved to 1e-11; measured 1e-12); the fit's Jacobian
    d residual / d log Kr_bar at the optimum equals central differences in log Kr_bar
    (step 1e-3: truncation ~1e-7 relative) to 1e-6 relative."""
    fit = fit_folds(BETA0, truth["beta_n"], Kr_bar_init=130.0, shooting=SHOOTING, start=truth["start"])
    assert bool(fit.converged), fit.reason
    assert abs(float(fit.Kr_bar) / KR - 1) < 1e-6, float(fit.Kr_bar)
    # the Kr_bar bound times d beta_fold / d log Kr_bar ~ 0.03
    assert float(np.max(np.abs(fit.residuals))) < 1e-7
    K, h = float(fit.Kr_bar), 1e-3
    for i in (0, 4):
        y0 = np.asarray(fit.folds[i])
        fp = float(fold_beta_n(K * math.exp(h), BETA0[i], y0, truth["args"]))
        fm = float(fold_beta_n(K * math.exp(-h), BETA0[i], y0, truth["args"]))
        cd = (fp - fm) / (2 * h)
        assert abs(float(fit.jacobian[i, 0]) - cd) <= 1e-6 * abs(cd), (i, float(fit.jacobian[i, 0]), cd)
    rec = fit.to_dict()
    json.dumps(rec)  # JSON-able
    assert rec["converged"] and rec["reason"] == "converged" and len(rec["residuals"]) == BETA0.size


@pytest.mark.slow
def test_noisy_recovery_and_standard_error_scaling(truth):
    """The same noise pattern at 1e-4 and 1e-3 rad, fits from 180 (16 % above): Kr_bar within
    3 standard errors of 155 both times, and the standard error scales with the noise (the
    estimate is linear in the data to O(noise^2): the ratio 10 within 10 %)."""
    fits = {}
    for sigma in (1e-4, 1e-3):
        fit = fit_folds(BETA0, truth["beta_n"] + sigma * NOISE, Kr_bar_init=180.0, shooting=SHOOTING,
                        start=truth["start"])
        assert bool(fit.converged), fit.reason
        assert abs(float(fit.Kr_bar) - KR) < 3 * float(fit.Kr_bar_se), (sigma, float(fit.Kr_bar), float(fit.Kr_bar_se))
        fits[sigma] = fit
    ratio = float(fits[1e-3].Kr_bar_se) / float(fits[1e-4].Kr_bar_se)
    assert 9.0 < ratio < 11.0, ratio


@pytest.mark.slow
def test_beta0_offset_recovered(truth):
    """The rings' beta0 recorded 2e-3 rad too small (a systematic error of the sectors),
    noise-free folds: fit_beta0 recovers Kr_bar = 155 and the offset 2e-3 from (135, 0)
    (to 1e-5 relative and 1e-6 rad: the offset is weakly identified, condition of the
    Jacobian ~1e3, so that the tolerance of Levenberg--Marquardt, 1e-8, maps to up to ~1e-5
    along the weak direction; quadratic convergence on noise-free data gives far less)."""
    fit = fit_folds(BETA0 - 2e-3, truth["beta_n"], Kr_bar_init=135.0, fit_beta0=True, shooting=SHOOTING,
                    start=truth["start"])
    assert bool(fit.converged), fit.reason
    assert abs(float(fit.Kr_bar) / KR - 1) < 1e-5, float(fit.Kr_bar)
    assert abs(float(fit.beta0_offset) - 2e-3) < 1e-6, float(fit.beta0_offset)
    np.testing.assert_allclose(np.asarray(fit.beta0), BETA0, atol=1e-6)


@pytest.mark.slow
def test_cli_fold_fit_writes_json_csv_and_plot(truth, tmp_path, capsys):
    """``bistrip fit fold`` on the default discretisation (Dopri8 32 x 8) with the Tsit5
    folds as data (the two discretisations differ by ~4e-7 in the fold: the data's
    'noise'): Kr_bar within 0.1 % of 155, the JSON's keys, the three files."""
    data = _csv(tmp_path / "folds.csv", "beta0,beta_n", list(zip(BETA0[[0, 2, 4]], truth["beta_n"][[0, 2, 4]])))
    out = tmp_path / "out"
    assert main(["fit", "fold", str(data), "--Kr-init", "155", "--out", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["converged"] and abs(rec["Kr_bar"] / KR - 1) < 1e-3, rec
    assert {"Kr_bar", "Kr_bar_se", "beta0", "beta_n_model", "beta_n_data", "residuals", "sigma"} <= set(rec)
    assert {p.name for p in out.iterdir()} == {"fold_fit.json", "fold_fit.csv", "fold_fit.png"}
    rows = np.loadtxt(out / "fold_fit.csv", delimiter=",", skiprows=1)
    assert rows.shape == (3, 4)
