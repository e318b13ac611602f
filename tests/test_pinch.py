"""Pinch test (sec. 6.2): scene, fit, plot, CLI.

Closed forms used below are derived in ``docs/pinch.md`` and in the module docstring of
``bistrip_jax.scenes._pinch``; ``theta_n = pi/2 - beta_n`` is the rest angle.
"""

import argparse
import json
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from scipy import integrate, optimize

import bistrip_jax  # noqa: F401  (float64)
from bistrip_jax.cli import fit as cli_fit
from bistrip_jax.fitting import fit_pinch, kr_bar_from_kr_hat, pinch_fit_objective
from bistrip_jax.model._ridge import LinearRidge
from bistrip_jax.scenes import (
    PinchShooting,
    pinch_curve,
    pinch_linear_response,
    pinch_outputs,
    solve_pinch,
)

M = 10  # points per synthetic data set: one shape, so the fit compiles once per variant
SIGMA = 1e-3  # noise on each angle, radians (~0.06 deg, a careful photo measurement)


def synthetic(Kr_hat, beta_n, seed, m=M, sigma=SIGMA):
    """Points on the model curve plus Gaussian noise; loads up to a ~0.8 rad drop of phi
    (linear estimate `d phi/d f = -sin(beta_n) (1/Kr_hat + 2/3)`)."""
    f_max = 0.8 / (math.sin(beta_n) * (1.0 / Kr_hat + 2.0 / 3.0))
    forces = np.linspace(0.1 * f_max, f_max, m)
    th, ph, res = pinch_curve(Kr_hat, beta_n, forces)
    assert bool(jnp.all(res == optx.RESULTS.successful))
    rng = np.random.default_rng(seed)
    return (
        np.asarray(th) + sigma * rng.standard_normal(m),
        np.asarray(ph) + sigma * rng.standard_normal(m),
        forces,
    )


# ---------------------------------------------------------------- scene: closed forms


def test_hinge_moment_equals_force_times_lever_arm():
    # Exact identity Q_hat_r = f X(1) (moment balance of a flap about the ridge); only
    # the Newton tolerance (1e-12) and rounding separate the two sides.
    for Kr, beta_n, f in [(3.0, 0.5, 1.2), (100.0, 0.3, 2.5), (0.2, 0.9, 0.1)]:
        sol = solve_pinch(LinearRidge(Kr, beta_n), f)
        assert abs(float(-sol.kappa0) - f * float(sol.tip[0])) < 1e-10
        assert abs(float(sol.tip_residual)) < 1e-9


def test_rigid_hinge_small_load_is_a_linear_cantilever():
    # Kr_hat -> oo: theta0 = theta_n, and a cantilever with tip load f cos(theta_n)
    # normal to it rotates its tip by -f cos(theta_n) / 2 (f L^2 / (2 B), L = B = 1).
    # Kr_hat = 1e7 shifts theta0 by ~f/(2 Kr) ~ 5e-11; the linear formula errs by O(f^2)
    # ~ 1e-6 at f = 1e-3: tolerance 1e-5 of the rotation (5 orders above the shift).
    beta_n, f = 0.4, 1e-3
    theta_n = math.pi / 2 - beta_n
    sol = solve_pinch(LinearRidge(1e7, beta_n), f)
    assert abs(float(sol.theta0) - theta_n) < 1e-9
    rotation = float(sol.tip_angle - sol.theta0)
    expected = -f * math.cos(theta_n) / 2
    assert abs(rotation / expected - 1) < 1e-2
    # deflection normal to the flap: f cos(theta_n) / 3 (f L^3 / (3 B))
    normal = -math.sin(theta_n) * float(sol.tip[0]) + math.cos(theta_n) * float(sol.tip[1])
    assert abs(normal / (-f * math.cos(theta_n) / 3) - 1) < 1e-2


def _elastica_quadrature(theta0, f):
    """Independent route for the clamped elastica theta'' = f cos(theta), theta'(1) = 0:
    the first integral theta'^2 / 2 = f (sin theta - sin theta1) turns the length and
    the tip into quadratures over theta; theta1 = theta(1) solves length = 1."""

    def integrals(theta1):
        s1 = math.sin(theta1)
        # substitute sin(theta) - s1 = u^2 to remove the 1/sqrt singularity at theta1
        def g(u, which):
            st = s1 + u * u
            ct = math.sqrt(max(1.0 - st * st, 0.0))
            # dS = d theta / |theta'| with d theta = 2 u du / cos(theta), |theta'| = sqrt(2 f) u
            w = 2.0 / (ct * math.sqrt(2 * f))
            return {"L": w, "X": w * ct, "Y": w * st}[which]

        umax = math.sqrt(math.sin(theta0) - s1)
        return [integrate.quad(g, 0, umax, args=(k,), epsabs=1e-13, epsrel=1e-13)[0]
                for k in ("L", "X", "Y")]

    theta1 = optimize.brentq(lambda t: integrals(t)[0] - 1.0, theta0 - 1.2, theta0 - 1e-3,
                             xtol=1e-14)
    _, X, Y = integrals(theta1)
    return theta1, X, Y


def test_rigid_hinge_large_load_matches_elastica_quadrature():
    # Non-linear cantilever (tip rotation ~0.5 rad): shooting vs a quadrature of the
    # first integral (scipy quad, rtol 1e-13).  Kr_hat = 1e8 moves theta0 by f X / (2 Kr)
    # < 1e-8; Tsit5 with 64 steps errs ~1e-10: tolerance 1e-7.
    beta_n, f = 0.5, 1.5
    sol = solve_pinch(LinearRidge(1e8, beta_n), f)
    theta1, X, Y = _elastica_quadrature(float(sol.theta0), f)
    assert abs(float(sol.tip_angle) - theta1) < 1e-7
    assert abs(float(sol.tip[0]) - X) < 1e-7
    assert abs(float(sol.tip[1]) - Y) < 1e-7
    assert float(sol.tip_angle - sol.theta0) < -0.3  # genuinely non-linear


def test_soft_hinge_flaps_rotate_rigidly():
    # Kr_hat -> 0 with g = f / Kr_hat fixed: f -> 0, the flaps stay straight and rotate
    # until the hinge moment Kr (2 beta - 2 beta_n) = 2 Kr (theta_n - theta0) balances
    # f X(1) = f cos(theta0): 2 (theta_n - theta0) = g cos(theta0) (brentq).  The flap
    # bending is O(f) = 5e-7 rad: tolerance 1e-5.
    beta_n, g, Kr = 0.5, 0.8, 1e-6
    theta_n = math.pi / 2 - beta_n
    expected = optimize.brentq(lambda t: 2 * (theta_n - t) - g * math.cos(t), 0.0, theta_n,
                               xtol=1e-14)
    theta0, phi = (float(v) for v in pinch_outputs(Kr, beta_n, g * Kr))
    assert abs(theta0 - expected) < 1e-5
    assert abs(phi - 2 * theta0) < 1e-5
    assert theta_n - theta0 > 0.1  # the hinge did move by a finite amount


@pytest.mark.parametrize("Kr, beta_n", [(0.1, 0.5), (3.0, 0.2), (1e3, 1.1)])
def test_small_load_slopes_match_closed_form(Kr, beta_n):
    # d theta0/df = -sin(beta_n)/(2 Kr), d phi/df = -sin(beta_n)(1/Kr + 2/3) (linear beam +
    # hinge compliance).  jax.jacfwd at f = 0 is exact up to the ODE error (~1e-12) and the
    # Newton tolerance: relative tolerance 1e-8.
    d_theta0, d_phi = jax.jacfwd(lambda f: jnp.stack(pinch_outputs(Kr, beta_n, f)))(0.0)
    e_theta0, e_phi = pinch_linear_response(Kr, beta_n)
    assert abs(float(d_theta0) / float(e_theta0) - 1) < 1e-8
    assert abs(float(d_phi) / float(e_phi) - 1) < 1e-8


def test_rest_state():
    # f = 0: straight flaps at theta_n, phi = 2 theta_n (definitions), to rounding.
    theta0, phi = pinch_outputs(5.0, 0.3, 0.0)
    assert abs(float(theta0) - (math.pi / 2 - 0.3)) < 1e-13
    assert abs(float(phi) - (math.pi - 0.6)) < 1e-12


@pytest.mark.slow
def test_grid_convergence():
    # Tsit5 is 5th order: doubling num_steps divides the error by ~32 (accept 16..64).
    ref = float(pinch_outputs(4.0, 0.5, 3.0, PinchShooting(num_steps=256))[1])
    errs = [abs(float(pinch_outputs(4.0, 0.5, 3.0, PinchShooting(num_steps=n))[1]) - ref)
            for n in (8, 16)]
    assert 16 < errs[0] / errs[1] < 64
    err64 = abs(float(pinch_outputs(4.0, 0.5, 3.0)[1]) - ref)
    assert err64 < 1e-9  # the default grid, at a large load (phi drops by ~2 rad)


def test_vmap_equals_loop():
    forces = np.array([-0.5, 0.0, 0.7, 1.4])
    th, ph, res = pinch_curve(7.0, 0.6, forces)
    assert bool(jnp.all(res == optx.RESULTS.successful))
    for k, f in enumerate(forces):
        t, p = pinch_outputs(7.0, 0.6, f)
        assert abs(float(t) - float(th[k])) < 1e-12  # same computation, batched
        assert abs(float(p) - float(ph[k])) < 1e-12


# ------------------------------------------------------------------ scene: derivatives


def _central_fd(fn, x, h):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(fn(x + e)) - np.asarray(fn(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


# compiles the fit / derivative programs: ~20-40 s each on 2 CPU cores
@pytest.mark.slow
def test_scene_derivatives_match_central_differences():
    # Central differences with h = 1e-5 err by O(h^2 f''') ~ 1e-10 plus rounding
    # ~ 1e-12/h ~ 1e-7 (Newton tolerance 1e-12): tolerance 2e-6 absolute on O(1) entries.
    p = np.array([4.0, 0.5, 1.2])  # Kr_hat, beta_n, f_hat

    def outputs(q):
        return jnp.stack(pinch_outputs(q[0], q[1], q[2]))

    fd = _central_fd(outputs, p, 1e-5)
    jf = np.asarray(jax.jacfwd(outputs)(jnp.asarray(p)))
    jr = np.asarray(jax.jacrev(outputs)(jnp.asarray(p)))  # reverse mode: DirectAdjoint
    np.testing.assert_allclose(jf, fd, atol=2e-6)
    np.testing.assert_allclose(jr, jf, atol=1e-10)  # two AD routes agree to rounding
    # The forward-only adjoint gives the same forward-mode Jacobian.
    fwd = PinchShooting(adjoint=diffrax.ForwardMode())
    jfm = np.asarray(jax.jacfwd(lambda q: jnp.stack(pinch_outputs(q[0], q[1], q[2], fwd)))(
        jnp.asarray(p)))
    np.testing.assert_allclose(jfm, jf, atol=1e-10)


# compiles the fit / derivative programs: ~20-40 s each on 2 CPU cores
@pytest.mark.slow
def test_objective_gradient_matches_central_differences():
    # The fit objective 0.5 sum r^2 over 3 points; same FD error budget as above.
    th, ph, forces = synthetic(10.0, 0.5, seed=3, m=3)
    z = np.concatenate([[math.log(8.0)], forces * 1.1])
    obj = lambda u: pinch_fit_objective(u, th, ph, beta_n=0.5)  # noqa: E731
    fd = _central_fd(obj, z, 1e-5)
    g = np.asarray(jax.grad(obj)(jnp.asarray(z)))
    gf = np.asarray(jax.jacfwd(obj)(jnp.asarray(z)))
    np.testing.assert_allclose(g, fd, atol=2e-6)
    np.testing.assert_allclose(gf, g, atol=1e-10)


# -------------------------------------------------------------------------- the fit


# compiles the fit / derivative programs: ~20-40 s each on 2 CPU cores
@pytest.mark.slow
@pytest.mark.parametrize("Kr_true", [1.0, 10.0, 100.0, 1000.0])
def test_fit_recovers_Kr_hat_within_three_standard_errors(Kr_true):
    # Synthetic data from known parameters (beta_n known); with correct standard errors a
    # 3-sigma miss has probability 0.3 % per fit (fixed seeds: deterministic).
    for seed in (0, 1):
        th, ph, forces = synthetic(Kr_true, 0.5, seed)
        fit = fit_pinch(th, ph, beta_n=0.5)
        assert bool(fit.converged), fit.reason
        assert fit.reason == "converged"
        z = (float(fit.log_Kr_hat) - math.log(Kr_true)) / float(fit.log_Kr_hat_se)
        assert abs(z) < 3.0, (Kr_true, seed, float(fit.Kr_hat), float(fit.Kr_hat_se))
        # the delta method: se(Kr) = Kr se(log Kr)
        assert float(fit.Kr_hat_se) == pytest.approx(
            float(fit.Kr_hat) * float(fit.log_Kr_hat_se), rel=1e-12)
        # the noise level is recovered: sigma within 40 % of SIGMA (dof = 9: chi^2 spread)
        assert 0.6 * SIGMA < float(fit.sigma) < 1.4 * SIGMA
        # the loads are nuisance unknowns, recovered within 5 standard errors each
        assert np.all(np.abs(np.asarray(fit.forces) - forces)
                      < 5 * np.asarray(fit.forces_se) + 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("Kr_true", [1.0, 30.0, 1000.0])
def test_fit_recovers_Kr_hat_and_beta_n(Kr_true):
    for seed in (0, 1, 2):
        th, ph, _ = synthetic(Kr_true, 0.5, seed)
        fit = fit_pinch(th, ph, fit_beta_n=True)
        assert bool(fit.converged), fit.reason
        z = (float(fit.log_Kr_hat) - math.log(Kr_true)) / float(fit.log_Kr_hat_se)
        assert abs(z) < 3.0
        assert abs(float(fit.beta_n) - 0.5) < 3 * float(fit.beta_n_se)


@pytest.mark.slow
def test_fit_that_runs_out_of_steps_is_flagged():
    th, ph, _ = synthetic(10.0, 0.5, 0)
    fit = fit_pinch(th, ph, beta_n=0.5, max_steps=2)
    assert not bool(fit.converged)
    assert "maximum number of steps" in fit.reason


def test_kr_bar_from_kr_hat():
    # Kr_bar = (r0/w)^2 Kr_hat (sec. 6.2): r0 = 2 w multiplies by 4.
    assert float(kr_bar_from_kr_hat(38.75, 4.0, 2.0)) == pytest.approx(155.0, rel=1e-15)
    with pytest.raises(ValueError, match="w must be > 0"):
        kr_bar_from_kr_hat(1.0, 1.0, 0.0)


def test_fit_bad_input():
    th, ph, _ = synthetic(10.0, 0.5, 0, m=3)
    with pytest.raises(ValueError, match="need at least 2 points"):
        fit_pinch(th[:1], ph[:1], beta_n=0.5)
    with pytest.raises(ValueError, match="need at least 3 points"):
        fit_pinch(th[:2], ph[:2], fit_beta_n=True)
    bad = th.copy()
    bad[1] = np.nan
    with pytest.raises(ValueError, match="theta0 has non-finite values"):
        fit_pinch(bad, ph, beta_n=0.5)
    with pytest.raises(ValueError, match="same length"):
        fit_pinch(th, ph[:2], beta_n=0.5)
    with pytest.raises(ValueError, match="degrees"):
        fit_pinch(np.degrees(th), ph, beta_n=0.5)
    with pytest.raises(ValueError, match="beta_n is unknown"):
        fit_pinch(th, ph)
    with pytest.raises(ValueError, match="Kr_hat must be > 0"):
        pinch_outputs(-1.0, 0.5, 0.1)
    with pytest.raises(ValueError, match="f_hat must be finite"):
        pinch_outputs(1.0, 0.5, np.nan)


# ---------------------------------------------------------------------------- the CLI


def _cli(argv):
    parser = argparse.ArgumentParser(prog="bistrip")
    sub = parser.add_subparsers(dest="command", required=True)
    cli_fit.add_parser(sub)
    return cli_fit.run(parser.parse_args(argv))


def _write_csv(path, th, ph, extra=""):
    path.write_text("theta0,phi" + extra + "\n"
                    + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(th, ph)))
    return path


# compiles the fit / derivative programs: ~20-40 s each on 2 CPU cores
@pytest.mark.slow
def test_cli_fit_pinch(tmp_path, capsys):
    th, ph, _ = synthetic(10.0, 0.5, 0)
    data = _write_csv(tmp_path / "pinch.csv", th, ph)
    out = tmp_path / "out"
    rc = _cli(["fit", "pinch", str(data), "--beta-n", "0.5", "--out", str(out),
               "--r0", "4", "--w", "2", "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((out / "pinch_fit.json").read_text())
    assert printed == saved
    assert saved["converged"] is True
    # the same data and code as test_fit_recovers..., hence the same 3-sigma criterion
    assert abs(math.log(saved["Kr_hat"] / 10.0)) < 3 * saved["log_Kr_hat_se"]
    assert saved["Kr_bar"] == pytest.approx(4.0 * saved["Kr_hat"], rel=1e-14)
    assert (out / "pinch_fit.png").stat().st_size > 1000
    rc = _cli(["fit", "pinch", str(data), "--beta-n", "0.5", "--out", str(out)])
    assert rc == 0
    assert "Kr_hat = " in capsys.readouterr().out


def test_cli_errors(tmp_path):
    th, ph, _ = synthetic(10.0, 0.5, 0)
    base = ["fit", "pinch"]
    opts = ["--beta-n", "0.5", "--out", str(tmp_path / "o")]
    with pytest.raises(ValueError, match="data file not found"):
        _cli(base + [str(tmp_path / "nope.csv")] + opts)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(ValueError, match="is empty"):
        _cli(base + [str(tmp_path / "empty.csv")] + opts)
    (tmp_path / "cols.csv").write_text("theta,phi\n1.0,2.0\n")
    with pytest.raises(ValueError, match="lacks column"):
        _cli(base + [str(tmp_path / "cols.csv")] + opts)
    (tmp_path / "nan.csv").write_text("theta0,phi\n1.0,2.0\nnan,1.9\n")
    with pytest.raises(ValueError, match="line 3: column 'theta0' is nan"):
        _cli(base + [str(tmp_path / "nan.csv")] + opts)
    one = _write_csv(tmp_path / "one.csv", th[:1], ph[:1])
    with pytest.raises(ValueError, match="need at least 2 points"):
        _cli(base + [str(one)] + opts)
    full = _write_csv(tmp_path / "full.csv", th, ph)
    with pytest.raises(ValueError, match="--r0 and --w go together"):
        _cli(base + [str(full)] + opts + ["--r0", "1"])
    with pytest.raises(ValueError, match="--beta-n X"):
        _cli(base + [str(full), "--out", str(tmp_path / "o")])


@pytest.mark.slow
def test_cli_non_converged_fit_is_an_error(tmp_path, monkeypatch):
    # A fit that does not converge is an error, not a result: flag a real fit as failed.
    th, ph, _ = synthetic(10.0, 0.5, 0)
    base = ["fit", "pinch"]
    opts = ["--beta-n", "0.5", "--out", str(tmp_path / "o")]
    full = _write_csv(tmp_path / "full.csv", th, ph)
    real_fit = fit_pinch(th, ph, beta_n=0.5)
    failed = eqx.tree_at(lambda f: (f.converged, f.result), real_fit,
                         (jnp.asarray(False), optx.RESULTS.nonlinear_max_steps_reached))
    import bistrip_jax.cli.fit as fit_cli  # the name the CLI calls (imported from the package)

    monkeypatch.setattr(fit_cli, "fit_pinch", lambda *a, **k: failed)
    with pytest.raises(ValueError, match="did not converge .*maximum number of steps"):
        _cli(base + [str(full)] + opts)
    saved = json.loads((tmp_path / "o" / "pinch_fit.json").read_text())
    assert saved["converged"] is False
