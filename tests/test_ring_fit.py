"""Fits of the ridge stiffness on the ring: buckling onsets (sec. 5) and the ridge branch
(sec. 7), through the exact Jacobian of the full ODE and the shooting solver.

Independent routes used below: the closed form `eq:RidgeModeCriterion`
(`analysis.ridge_threshold`) shares no formula with the numeric threshold (root of the
determinant test of the co-rotating Jacobian of the full ODE); implicit derivatives vs
central differences vs `jax.grad` of the closed form; synthetic data from known parameters.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bistrip_jax  # noqa: F401  (float64)
from bistrip_jax.analysis import centerline_threshold, ridge_threshold
from bistrip_jax.base_state import gamma_from_beta0
from bistrip_jax.fitting import (
    fit_branch,
    fit_onset,
    onset_fit_objective,
    onset_test_function,
    onset_threshold,
    ridge_branch_points,
    ridge_onset,
)

from .helpers import DEFAULT_SCENE

#: onset data: m rings with circular angles spread over (0, pi/2); one shape for all
#: onset fits, so the fit compiles once
ONSET_BETA0 = np.linspace(0.3, 1.1, 8)
ONSET_SIGMA = 1e-4  # noise on beta_n, radians


def onset_data(Kr_bar, seed, sigma=ONSET_SIGMA, n=2):
    """Natural angles at the ridge onset (closed form) plus Gaussian noise."""
    rng = np.random.default_rng(seed)
    exact = np.asarray(ridge_threshold(Kr_bar, ONSET_BETA0, n))
    return exact + sigma * rng.standard_normal(ONSET_BETA0.size), exact


# --------------------------------------------------------- the numeric threshold
# All non-slow checks call the threshold on arrays shaped like ONSET_BETA0, so that they
# share one compiled evaluation with the fit (tens of seconds on 2 CPU cores).


@pytest.mark.parametrize("Kr_bar, n", [(155.0, 2), (20.0, 2), (1000.0, 3), (1e4, 2), (3.0, 4)])
def test_numeric_onset_matches_closed_form(Kr_bar, n):
    # Root of T (full ODE, exact Jacobian) vs eq:RidgeModeCriterion (nearly circular law):
    # the two share no formula.  Newton runs to 1e-12 and converges quadratically, so
    # 1e-9 (the tolerance of tests/test_stability.py) leaves room for round-off in the
    # 17 x 17 determinant.  Newton is also started 0.02 rad away from the closed form:
    # the root, not the guess, decides.
    closed = np.asarray(ridge_threshold(Kr_bar, ONSET_BETA0, n))
    for offset in (0.0, 0.02, -0.02):
        b, ok = ridge_onset(Kr_bar, ONSET_BETA0, n, guess_offset=offset)
        assert bool(np.all(ok))
        np.testing.assert_allclose(np.asarray(b), closed, rtol=0, atol=1e-9)
    # the test function really vanishes there and changes sign across it
    b0, c = float(ONSET_BETA0[3]), float(closed[3])
    f = [float(onset_test_function(c + d, Kr_bar, b0, float(n))) for d in (-1e-3, 0.0, 1e-3)]
    assert f[0] * f[2] < 0
    assert abs(f[1]) < 1e-6 * max(abs(f[0]), abs(f[2]))


def test_numeric_onset_flags_a_centerline_root():
    # Started at the centerline threshold of the same n, Newton stays on that root of T:
    # the null vector is a centerline mode and the solve must come back flagged.
    K = DEFAULT_SCENE["Kr_bar"]
    offset = np.asarray(centerline_threshold(K, ONSET_BETA0, 2) - ridge_threshold(K, ONSET_BETA0, 2))
    b, ok = ridge_onset(K, ONSET_BETA0, 2, guess_offset=offset)
    np.testing.assert_allclose(np.asarray(b), np.asarray(centerline_threshold(K, ONSET_BETA0, 2)),
                               atol=1e-9)
    assert not bool(np.any(ok))


@pytest.mark.parametrize("Kr_bar", [20.0, 155.0, 1000.0])
def test_onset_derivatives_match_closed_form_and_differences(Kr_bar):
    # d beta_n^* / d Kr_bar and d / d beta0 by the implicit function theorem (jax.jacfwd
    # through optimistix.root_find) vs jax.grad of the closed form (an independent formula:
    # 1e-9 relative, the two thresholds agreeing to ~1e-15) and vs central differences of
    # the numeric threshold (relative steps 1e-5: truncation ~1e-10, rounding ~1e-16 / 1e-5
    # over derivatives of order 1e-6..1: 1e-6 relative, 1e-13 absolute).
    b, ok, dK, db0 = ridge_onset(Kr_bar, ONSET_BETA0, 2, derivatives=True)
    assert bool(np.all(ok))
    cK = jax.vmap(jax.grad(lambda k, b: ridge_threshold(k, b, 2), argnums=0),
                  in_axes=(None, 0))(Kr_bar, jnp.asarray(ONSET_BETA0))
    cb = jax.vmap(jax.grad(lambda k, b: ridge_threshold(k, b, 2), argnums=1),
                  in_axes=(None, 0))(Kr_bar, jnp.asarray(ONSET_BETA0))
    np.testing.assert_allclose(np.asarray(dK), np.asarray(cK), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(db0), np.asarray(cb), rtol=1e-9)
    hK, hb = 1e-5 * Kr_bar, 1e-5
    fdK = (np.asarray(ridge_onset(Kr_bar + hK, ONSET_BETA0)[0])
           - np.asarray(ridge_onset(Kr_bar - hK, ONSET_BETA0)[0])) / (2 * hK)
    fdb = (np.asarray(ridge_onset(Kr_bar, ONSET_BETA0 + hb)[0])
           - np.asarray(ridge_onset(Kr_bar, ONSET_BETA0 - hb)[0])) / (2 * hb)
    np.testing.assert_allclose(fdK, np.asarray(dK), rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(fdb, np.asarray(db0), rtol=1e-6, atol=1e-13)


@pytest.mark.slow
def test_traceable_onset_reverse_and_forward_mode():
    # jax.grad (reverse mode through the implicit adjoint) and jax.jacfwd of the traceable
    # threshold equal jax.grad of the closed form (1e-10 relative); both compile their own
    # program (about a minute on 2 busy CPU cores), hence slow.
    for K, b0 in [(20.0, 0.3), (155.0, 0.535), (1000.0, 1.0)]:
        num = lambda k, b: onset_threshold(k, b, 2)[0]  # noqa: E731
        g = jax.grad(num, argnums=(0, 1))(K, b0)
        gf = jax.jacfwd(num, argnums=(0, 1))(K, b0)
        gc = jax.grad(lambda k, b: ridge_threshold(k, b, 2), argnums=(0, 1))(K, b0)
        for k in range(2):
            assert float(g[k]) == pytest.approx(float(gc[k]), rel=1e-10)
            assert float(gf[k]) == pytest.approx(float(gc[k]), rel=1e-10)


@pytest.mark.slow
def test_shooting_jacobian_is_singular_at_the_numeric_onset():
    # The BVP machinery agrees: the plain multiple-shooting Jacobian (family "none", no
    # phase condition) of the circle has two vanishing singular values (the O(2)-double
    # point, tests/test_solvers.py) at the numeric onset, and is regular 0.01 away.
    from bistrip_jax.base_state import RingParameters
    from bistrip_jax.solvers import Shooting, circle_guess, shooting_jacobian
    from bistrip_jax.solvers.shooting import family_code

    K, b0 = DEFAULT_SCENE["Kr_bar"], DEFAULT_SCENE["beta0"]
    b, ok = ridge_onset(K, b0, 2)
    assert bool(ok)
    sh = Shooting(num_segments=32)

    def sv(beta_n):
        p = RingParameters(K, b0, beta_n)
        z = sh.pack(circle_guess(p, sh), p)
        J = np.asarray(shooting_jacobian(z, p, sh, family_code("none")))
        return np.linalg.svd(J, compute_uv=False)

    at, off = sv(float(b)), sv(float(b) + 0.01)
    assert at[-2] < 1e-6 * at[-3], at[-4:]
    assert off[-1] > 1e-3 * off[-3], off[-4:]


# --------------------------------------------------------------------- the onset fit


@pytest.mark.parametrize("Kr_true", [20.0, 155.0, 1000.0])
def test_onset_fit_recovers_Kr_bar_within_three_standard_errors(Kr_true):
    # Synthetic onsets from known Kr_bar with noise; with correct standard errors a 3-sigma
    # miss has probability 0.3 % per fit (fixed seeds: deterministic).
    zs = []
    for seed in range(4):
        beta_n, _ = onset_data(Kr_true, seed)
        fit = fit_onset(beta_n, beta0=ONSET_BETA0)
        assert bool(fit.converged), fit.reason
        assert fit.reason == "converged"
        z = (float(fit.log_Kr_bar) - math.log(Kr_true)) / float(fit.log_Kr_bar_se)
        zs.append(z)
        assert abs(z) < 3.0, (Kr_true, seed, float(fit.Kr_bar), float(fit.Kr_bar_se))
        assert float(fit.Kr_bar_se) == pytest.approx(
            float(fit.Kr_bar) * float(fit.log_Kr_bar_se), rel=1e-12)  # delta method
        # noise level recovered: dof = 7, the chi^2 spread of sigma_hat is ~27 %
        assert 0.4 * ONSET_SIGMA < float(fit.sigma) < 1.6 * ONSET_SIGMA
        # the residuals are what they say: model minus data
        np.testing.assert_allclose(np.asarray(fit.residuals),
                                   np.asarray(fit.beta_n_model) - beta_n, atol=1e-15)
    # the standard error is not inflated either: over the seeds, not all |z| below 0.05
    assert max(abs(z) for z in zs) > 0.05


def test_onset_fit_noise_free_and_gamma_input():
    # Noise-free onsets: the fitted Kr_bar equals the truth to the agreement of the numeric
    # and closed-form thresholds (~1e-15 in beta_n, amplified by 1 / (d beta_n^*/d log Kr)
    # ~ 1e3 at Kr_bar = 1000): 1e-8 relative.  The same data given as gamma
    # (eq:planar-beta0) gives the same fit.
    for Kr_true in (20.0, 1000.0):
        _, exact = onset_data(Kr_true, 0)
        fit = fit_onset(exact, beta0=ONSET_BETA0)
        assert bool(fit.converged), fit.reason
        assert float(fit.Kr_bar) == pytest.approx(Kr_true, rel=1e-8)
        fit_g = fit_onset(exact, gamma=np.asarray(gamma_from_beta0(ONSET_BETA0)))
        assert float(fit_g.Kr_bar) == pytest.approx(Kr_true, rel=1e-8)
    # n = 3 onsets (another compiled shape is not needed: same m)
    exact3 = np.asarray(ridge_threshold(155.0, ONSET_BETA0, 3))
    fit3 = fit_onset(exact3, beta0=ONSET_BETA0, n=3)
    assert bool(fit3.converged) and float(fit3.Kr_bar) == pytest.approx(155.0, rel=1e-8)


def test_onset_fit_jacobian_matches_central_differences():
    # The residual Jacobian at the optimum (d r_i / d log Kr_bar, implicit function
    # theorem), which gives the standard error, vs central differences of the numeric
    # thresholds (relative step 1e-5 in Kr_bar: 1e-6 relative, 1e-13 absolute).
    beta_n, _ = onset_data(155.0, 1)
    fit = fit_onset(beta_n, beta0=ONSET_BETA0)
    K, h = float(fit.Kr_bar), 1e-5
    fd = (np.asarray(ridge_onset(K * math.exp(h), ONSET_BETA0)[0])
          - np.asarray(ridge_onset(K * math.exp(-h), ONSET_BETA0)[0])) / (2 * h)
    np.testing.assert_allclose(np.asarray(fit.jacobian)[:, 0], fd, rtol=1e-6, atol=1e-13)
    # and the standard error is sigma / |J| (one unknown): sqrt(rss / dof) / norm(J)
    se = math.sqrt(float(fit.rss) / fit.dof) / float(np.linalg.norm(fd))
    assert float(fit.log_Kr_bar_se) == pytest.approx(se, rel=1e-5)


@pytest.mark.slow
def test_onset_objective_gradient_matches_central_differences():
    # d/d log Kr of the traceable objective 0.5 sum r^2: jax.grad and jax.jacfwd (implicit
    # function theorem) vs central differences, step 1e-5: 1e-6 relative.
    beta_n, _ = onset_data(155.0, 1, sigma=1e-3)
    obj = lambda u: onset_fit_objective(u, beta_n, ONSET_BETA0)  # noqa: E731
    u = math.log(120.0)
    g = float(jax.grad(obj)(u))
    gf = float(jax.jacfwd(obj)(u))
    fd = (float(obj(u + 1e-5)) - float(obj(u - 1e-5))) / 2e-5
    assert g == pytest.approx(fd, rel=1e-6)
    assert gf == pytest.approx(g, rel=1e-12)
    assert abs(g) > 1e-8  # away from the optimum: a genuine slope


def test_onset_fit_that_runs_out_of_steps_is_flagged():
    beta_n, _ = onset_data(155.0, 0)
    fit = fit_onset(beta_n, beta0=ONSET_BETA0, Kr_bar_init=1.0, max_steps=1)
    assert not bool(fit.converged)
    assert "maximum number of steps" in fit.reason
    # the shared statistics and reason of every fit result (fitting._least_squares)
    import equinox as eqx
    import optimistix as optx
    from bistrip_jax.fitting import BranchFit, OnsetFit, PinchFit
    from bistrip_jax.fitting._least_squares import AbstractFit

    shared = ("residuals", "rss", "residual_norm", "sigma", "covariance", "jac_condition",
              "converged", "result", "num_steps", "dof")
    for cls in (OnsetFit, PinchFit, BranchFit):
        assert issubclass(cls, AbstractFit)
        assert set(shared) <= {f.name for f in dataclasses.fields(cls)}
    assert fit.dof == len(beta_n) - 1 and float(fit.rss) == pytest.approx(float(np.sum(np.asarray(fit.residuals) ** 2)))
    ok = eqx.tree_at(lambda f: (f.result, f.thresholds_ok), fit,
                     (optx.RESULTS.successful, jnp.ones_like(fit.thresholds_ok)))
    bad = eqx.tree_at(lambda f: f.thresholds_ok, ok, ok.thresholds_ok.at[1].set(False))
    assert "threshold solve failed" in bad.reason and "[1]" in bad.reason
    assert ok.reason == "the Jacobian at the optimum is singular: Kr_bar is not identified"


def test_onset_fit_bad_input():
    beta_n, _ = onset_data(155.0, 0)
    with pytest.raises(ValueError, match="beta_n is empty"):
        fit_onset([], beta0=[])
    with pytest.raises(ValueError, match="need at least 2 points"):
        fit_onset(beta_n[:1], beta0=ONSET_BETA0[:1])
    bad = beta_n.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match=r"beta_n has non-finite values .* rows \[2\]"):
        fit_onset(bad, beta0=ONSET_BETA0)
    with pytest.raises(ValueError, match="same length"):
        fit_onset(beta_n, beta0=ONSET_BETA0[:3])
    with pytest.raises(ValueError, match="beta0 must lie in"):
        fit_onset(beta_n, beta0=ONSET_BETA0 + 1.0)
    with pytest.raises(ValueError, match="gamma must lie in"):
        fit_onset(beta_n, gamma=np.full(ONSET_BETA0.shape, 7.0))
    with pytest.raises(ValueError, match="exactly one of beta0"):
        fit_onset(beta_n)
    with pytest.raises(ValueError, match="exactly one of beta0"):
        fit_onset(beta_n, beta0=ONSET_BETA0, gamma=ONSET_BETA0)
    with pytest.raises(ValueError, match="not at a ridge onset"):
        fit_onset(ONSET_BETA0 + 0.01, beta0=ONSET_BETA0)
    with pytest.raises(ValueError, match="n must be an integer >= 2"):
        fit_onset(beta_n, beta0=ONSET_BETA0, n=1)
    with pytest.raises(ValueError, match="Kr_bar_init must be > 0"):
        fit_onset(beta_n, beta0=ONSET_BETA0, Kr_bar_init=-3.0)
    with pytest.raises(ValueError, match="Kr_bar must be finite and > 0"):
        ridge_onset(0.0, ONSET_BETA0)
    with pytest.raises(ValueError, match="beta0 must lie in"):
        ridge_onset(155.0, ONSET_BETA0 + 1.0)
    with pytest.raises(ValueError, match="guess_offset must be a scalar or shaped like"):
        ridge_onset(155.0, ONSET_BETA0, guess_offset=np.zeros(3))


# ------------------------------------------------------------------- the branch fit
# Ridge branch of the ring Kr_bar = 20, beta0 = 0.535, n = 2: it leaves the circle at
# beta_n = 0.1142 towards smaller beta_n (I_r = 0.045 at 0.001 below, measured), and 16
# shooting segments x 8 steps resolve it (default_num_segments(20) = 16).  Each fit
# compiles one batched solve + Jacobian (~30-60 s on 2 busy cores) and takes ~10 evaluations
# of 4 solves: these checks are slow.

BRANCH_KR, BRANCH_BETA0 = 20.0, 0.535
BRANCH_SIGMA = 1e-3  # noise on I_r


def branch_data(seed, Kr_bar=BRANCH_KR, beta0=BRANCH_BETA0, sigma=BRANCH_SIGMA):
    """I_r from the solver at 4 natural angles 0.002..0.008 below the threshold, + noise."""
    thr = float(ridge_threshold(Kr_bar, beta0, 2))
    beta_n = thr - np.array([0.002, 0.004, 0.006, 0.008])
    # seed amplitude from the pitchfork law I_r ~ 1.42 sqrt(thr - beta_n), a = sqrt(2) I_r / n
    amplitude = math.sqrt(2) / 2 * 1.42 * np.sqrt(thr - beta_n)
    I, _, ok, _ = ridge_branch_points(Kr_bar, beta0, beta_n, amplitude=amplitude)
    assert bool(np.all(ok))
    rng = np.random.default_rng(seed)
    return beta_n, I + sigma * rng.standard_normal(I.size), I, amplitude


@pytest.mark.slow
def test_branch_fit_recovers_Kr_bar_within_three_standard_errors():
    # Synthetic I_r from the solver at the known Kr_bar (same discretisation), with noise:
    # 3-sigma criterion over several seeds, as for the onset fit.
    for seed in range(3):
        beta_n, data, _, _ = branch_data(seed)
        fit = fit_branch(beta_n, data, beta0=BRANCH_BETA0)
        assert bool(fit.converged), fit.reason
        z = (float(fit.log_Kr_bar) - math.log(BRANCH_KR)) / float(fit.log_Kr_bar_se)
        assert abs(z) < 3.0, (seed, float(fit.Kr_bar), float(fit.Kr_bar_se))
        assert float(fit.Kr_bar_se) == pytest.approx(
            float(fit.Kr_bar) * float(fit.log_Kr_bar_se), rel=1e-12)
        assert bool(np.all(fit.solves_ok)) and fit.num_evaluations >= 2
        np.testing.assert_allclose(np.asarray(fit.residuals),
                                   np.asarray(fit.I_r_model) - data, atol=1e-15)


@pytest.mark.slow
def test_branch_fit_noise_free_and_jacobian_vs_differences():
    # Noise-free data: Kr_bar recovered to the Newton (1e-10) and LM (1e-8) tolerances:
    # 1e-6 relative.  The residual Jacobian at the optimum (implicit derivatives through
    # the shooting solves, forward mode) equals central differences of re-solved I_r.
    # Step 1e-5 (in log Kr_bar and in beta0): near the threshold I_r ~ sqrt(delta), delta =
    # thr - beta_n >= 0.002, and the central-difference error is (h d delta)^2 / (8 delta^2)
    # <= 2e-6 relative (measured 2e-4 with h = 1e-4, as this predicts); solver noise
    # ~1e-12 / h: 1e-5 relative.
    beta_n, _, exact, amplitude = branch_data(0, sigma=0.0)
    fit = fit_branch(beta_n, exact, beta0=BRANCH_BETA0)
    assert bool(fit.converged), fit.reason
    assert float(fit.Kr_bar) == pytest.approx(BRANCH_KR, rel=1e-6)
    _, J, ok, _ = ridge_branch_points(BRANCH_KR, BRANCH_BETA0, beta_n, amplitude=amplitude)
    h = 1e-5
    cols = []
    for dK, db in ((h, 0.0), (0.0, h)):
        up = ridge_branch_points(BRANCH_KR * math.exp(dK), BRANCH_BETA0 + db, beta_n,
                                 amplitude=amplitude)
        dn = ridge_branch_points(BRANCH_KR * math.exp(-dK), BRANCH_BETA0 - db, beta_n,
                                 amplitude=amplitude)
        assert bool(np.all(up[2])) and bool(np.all(dn[2]))
        cols.append((up[0] - dn[0]) / (2 * h))
    fd = np.stack(cols, axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(fit.jacobian)[:, 0], J[:, 0], rtol=1e-5)


@pytest.mark.slow
def test_branch_fit_with_beta0():
    # Kr_bar and beta0 together (p = 2, dof = 2): both within 3 standard errors.
    for seed in (0, 1):
        beta_n, data, _, _ = branch_data(seed)
        fit = fit_branch(beta_n, data, beta0=0.53, fit_beta0=True)
        assert bool(fit.converged), fit.reason
        assert abs(float(fit.log_Kr_bar) - math.log(BRANCH_KR)) < 3 * float(fit.log_Kr_bar_se)
        assert abs(float(fit.beta0) - BRANCH_BETA0) < 3 * float(fit.beta0_se)


@pytest.mark.slow
def test_branch_fit_failures_are_flagged():
    beta_n, data, _, _ = branch_data(0)
    fit = fit_branch(beta_n, data, beta0=BRANCH_BETA0, max_steps=1)
    assert not bool(fit.converged)
    assert "maximum number of steps" in fit.reason
    # above the threshold only the circle exists: the initial solves fall onto it
    with pytest.raises(ValueError, match="initial solves failed"):
        fit_branch(beta_n + 0.02, data, beta0=BRANCH_BETA0, Kr_bar_init=BRANCH_KR)


def test_branch_fit_bad_input():
    beta_n = np.array([0.112, 0.110, 0.108, 0.106])
    I_r = np.array([0.06, 0.09, 0.11, 0.13])
    with pytest.raises(ValueError, match="beta_n is empty"):
        fit_branch([], [], beta0=BRANCH_BETA0)
    with pytest.raises(ValueError, match="need at least 2 points"):
        fit_branch(beta_n[:1], I_r[:1], beta0=BRANCH_BETA0)
    with pytest.raises(ValueError, match="need at least 3 points to fit Kr_bar and beta0"):
        fit_branch(beta_n[:2], I_r[:2], beta0=BRANCH_BETA0, fit_beta0=True)
    bad = I_r.copy()
    bad[1] = np.nan
    with pytest.raises(ValueError, match=r"I_r has non-finite values .* rows \[1\]"):
        fit_branch(beta_n, bad, beta0=BRANCH_BETA0)
    with pytest.raises(ValueError, match="same length"):
        fit_branch(beta_n, I_r[:3], beta0=BRANCH_BETA0)
    with pytest.raises(ValueError, match="I_r must be > 0"):
        fit_branch(beta_n, -I_r, beta0=BRANCH_BETA0)
    with pytest.raises(ValueError, match="beta0 must lie in"):
        fit_branch(beta_n, I_r, beta0=1.7)
    with pytest.raises(ValueError, match="n must be an integer >= 2"):
        fit_branch(beta_n, I_r, beta0=BRANCH_BETA0, n=1)
    # I_r**2 extrapolates to 0 at beta_n = 0.6 > beta0: no ridge threshold there
    far = np.array([0.45, 0.47, 0.49, 0.51])
    with pytest.raises(ValueError, match="could not guess Kr_bar"):
        fit_branch(far, np.sqrt(2 * (0.6 - far)), beta0=BRANCH_BETA0)
    with pytest.raises(ValueError, match="Kr_bar_init must be > 0"):
        fit_branch(beta_n, I_r, beta0=BRANCH_BETA0, Kr_bar_init=0.0)


# ---------------------------------------------------------------------------- the CLI


def _cli(argv):
    import argparse

    from bistrip_jax.cli import fit as cli_fit

    parser = argparse.ArgumentParser(prog="bistrip")
    sub = parser.add_subparsers(dest="command", required=True)
    cli_fit.add_parser(sub)
    return cli_fit.run(parser.parse_args(argv))


def test_cli_fit_onset(tmp_path, capsys):
    # Same data and code as the library fit (same 8-ring shape: no new compilation), hence
    # the same numbers; gamma input gives the same fit (eq:planar-beta0).
    import json

    beta_n, _ = onset_data(155.0, 0)
    lib = fit_onset(beta_n, beta0=ONSET_BETA0)
    data = tmp_path / "onset.csv"
    data.write_text("beta_n,beta0,comment\n" + "".join(
        f"{b!r},{a!r},x\n" for a, b in zip(ONSET_BETA0.tolist(), beta_n.tolist())))
    out = tmp_path / "out"
    assert _cli(["fit", "onset", str(data), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((out / "onset_fit.json").read_text())
    assert printed == saved and saved["converged"] is True
    assert saved["Kr_bar"] == pytest.approx(float(lib.Kr_bar), rel=1e-12)
    assert saved["Kr_bar_se"] == pytest.approx(float(lib.Kr_bar_se), rel=1e-9)
    gam = tmp_path / "gamma.csv"
    gam.write_text("gamma,beta_n\n" + "".join(
        f"{float(g)!r},{b!r}\n" for g, b in zip(np.asarray(gamma_from_beta0(ONSET_BETA0)),
                                               beta_n.tolist())))
    assert _cli(["fit", "onset", str(gam), "--out", str(out)]) == 0
    assert "Kr_bar = " in capsys.readouterr().out
    assert json.loads((out / "onset_fit.json").read_text())["Kr_bar"] == pytest.approx(
        float(lib.Kr_bar), rel=1e-8)


@pytest.mark.parametrize("text, match", [
    (None, "data file not found"),
    ("", "is empty"),
    ("beta,beta0\n0.1,0.5\n", "lacks column"),
    ("beta_n,beta0,gamma\n0.1,0.5,0.7\n0.2,0.6,0.9\n", "exactly one of the columns beta0 and gamma"),
    ("beta_n,beta0\n0.1,0.5\nnan,0.6\n", "line 3: column 'beta_n' is nan"),
    ("beta_n,beta0\n0.1,0.5\n", "need at least 2 points"),
])
def test_cli_fit_onset_errors(tmp_path, text, match):
    data = tmp_path / "data.csv"
    if text is not None:
        data.write_text(text)
    with pytest.raises(ValueError, match=match):
        _cli(["fit", "onset", str(data), "--out", str(tmp_path / "o")])
