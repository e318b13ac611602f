"""Fold system and fold curves of the ring (scenes.ring_folds, ``bistrip fold-curve``)."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import (
    FoldArgs,
    RingParameters,
    Shooting,
    default_fold_shooting,
    degenerate_point,
    fold_beta_n,
    fold_curve,
    fold_system,
    ridge_threshold,
    start_fold,
)
from bistrip_jax.cli.main import main
from bistrip_jax.scenes import _ring_folds as fc_mod
from bistrip_jax.solvers.shooting import circle_unknowns, family_code

KR, BETA0 = 155.0, 0.535


@pytest.mark.slow
def test_jvp_rule_equals_jacfwd_of_the_plain_system():
    """The custom JVP rule of the fold system (one Jacobian and one JVP of it, by symmetry
    of F_xx) equals jax.jacfwd through the plain residual (the bordered LU solve
    differentiated, one second derivative per unknown), in y and in (Kr_bar, beta0), at a
    point off the circle on a small discretisation (both exact: round-off agreement).
    Slow: 158 s, its compilation, on 2 shared cores."""
    sh = Shooting(num_segments=4, steps_per_segment=2)
    p = RingParameters(KR, BETA0, 0.2)
    z, dz = circle_unknowns(p, sh)
    rng = np.random.default_rng(0)
    y = jnp.concatenate([z + 1e-2 * jnp.asarray(rng.standard_normal(z.shape)), jnp.array([0.2])])
    n = z.shape[0]
    args = FoldArgs(params=p, family=family_code("ridge"), shooting=sh,
                    border_b=jnp.asarray(rng.standard_normal(n)), border_c=jnp.asarray(rng.standard_normal(n)))
    theta = jnp.array([KR, BETA0])
    rule = jax.jacfwd(fold_system, argnums=(0, 1))(y, theta, args)
    dynamic, static = eqx.partition((sh, args.family, args.border_b, args.border_c), eqx.is_array)
    plain = jax.jacfwd(lambda y_, t_: fc_mod._fold_system_primal(static, y_, t_, dynamic), argnums=(0, 1))(y, theta)
    for a, b in zip(rule, plain):
        scale = float(jnp.max(jnp.abs(b)))
        assert float(jnp.max(jnp.abs(a - b))) <= 1e-9 * scale


@pytest.mark.parametrize("argv, needle", [
    (["--vary", "gamma", "--to", "0.5"], "--vary must be one of"),
    (["--vary", "beta0", "--to", "0.535"], "must differ from the start"),
    (["--vary", "beta0", "--to", "1.7"], "model's domain"),
    (["--vary", "Kr_bar", "--to", "-3"], "model's domain"),
])
def test_cli_bad_input(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    assert main(["fold-curve", "--Kr", "155", "--beta0", "0.535", *argv, "--out", str(out), "--json"]) == 2
    err = capsys.readouterr()
    assert needle in err.err and err.out == ""
    assert not out.exists()


@pytest.fixture(scope="module")
def default_start():
    params = RingParameters(KR, BETA0, 0.0)
    return params, start_fold(params, default_fold_shooting())


@pytest.mark.slow
def test_fold_solve_matches_diagram_and_implicit_derivative(default_start):
    """The fold system solved from the branch's fold gives the diagram's fold (0.1956087106832755,
    Dopri8 32 x 8, located by the bordered bisection along the branch to 1e-7 in arclength:
    1e-12 in beta_n); jacfwd through optimistix' implicit derivative equals central
    differences of the solved fold (steps 1e-2 in Kr_bar, 1e-4 in beta0: truncation ~1e-9
    relative)."""
    params, (y, args) = default_start
    assert abs(float(y[-1]) - 0.1956087106832755) < 1e-10
    y = jnp.asarray(y)
    g = jax.jacfwd(fold_beta_n, argnums=(0, 1))(KR, BETA0, y, args)
    for k, h in ((0, 1e-2), (1, 1e-4)):
        e = np.zeros(2)
        e[k] = h
        fp = float(fold_beta_n(KR + e[0], BETA0 + e[1], y, args))
        fm = float(fold_beta_n(KR - e[0], BETA0 - e[1], y, args))
        cd = (fp - fm) / (2 * h)
        assert abs(float(g[k]) - cd) <= 1e-6 * abs(cd), (k, float(g[k]), cd)


@pytest.mark.slow
def test_fold_curve_passes_through_branch_folds(default_start):
    """Two scenes along the beta0 curve: the fold located there by a branch continuation
    (start_fold: follow_branch + the same fold solve from the branch's fold) equals the
    curve's fold solved at that beta0 to 1e-7."""
    params, start = default_start
    values = [0.50, 0.45]
    curve = fold_curve(params, vary="beta0", to=0.44, at=values, start=start, max_points=60)
    assert curve.end_reason.startswith("reached beta0")
    for b0, bn in zip(values, curve.at_beta_n):
        y, _ = start_fold(RingParameters(KR, b0, 0.0), default_fold_shooting())
        assert abs(float(y[-1]) - bn) < 1e-7
    # the window is positive along the curve and shrinks towards the degenerate point
    width = curve.beta_n - curve.threshold
    assert np.all(width > 0) and width[-1] < width[0]


#: the degenerate point of the default scene's ridge n = 2 curve in beta0 (Kr_bar = 155),
#: measured with Dopri8 32 x 8 (scenes.ring_folds); the test locates it again
BETA0_DEGENERATE = 0.27214


@pytest.mark.slow
def test_degenerate_point_and_quadratic_rate(default_start):
    """The curve in beta0 down from the default scene ends at the degenerate point, whose
    beta_n is the circle's threshold there (the fold meets the branch point: 1e-8, the
    extrapolation's error from amplitudes 8e-3 .. 4e-3 being O(A^6)); next to it the window width
    grows like the square of the distance (the measured exponent of width against
    beta0 - beta0* over [2e-3, 1.6e-2] within 0.1 of 2: the next term of the width is
    O(distance^3))."""
    params, start = default_start
    dist = np.array([2e-3, 4e-3, 8e-3, 1.6e-2])
    curve = fold_curve(params, vary="beta0", to=0.2, at=list(BETA0_DEGENERATE + dist), start=start,
                       max_points=120)
    d = curve.degenerate
    assert d is not None, curve.end_reason
    assert abs(d["beta0"] - BETA0_DEGENERATE) < 1e-5
    assert abs(d["beta_n"] - float(ridge_threshold(KR, d["beta0"], 2))) < 1e-8
    width = curve.at_beta_n - np.asarray(ridge_threshold(KR, curve.at_beta0, 2))
    slope = np.polyfit(np.log(curve.at_beta0 - d["beta0"]), np.log(width), 1)[0]
    assert abs(slope - 2.0) < 0.1, slope
    # the other route: a2 = 0 along the threshold curve (Lyapunov-Schmidt, same discretisation).
    # Measured on Dopri8 32 x 8: beta0* = 0.2721398869 (a2 = 0) and 0.2721398914 (fold curve,
    # extrapolated in A^2 to zero amplitude from folds at amplitudes 8e-3 .. 4e-3, error O(A^6)),
    # 4.5e-9 apart: the tolerance 5e-8 is ten times that
    by_a2 = degenerate_point(params, "ridge", 2, vary="beta0", bracket=(0.2, 0.3), shooting=default_fold_shooting())
    assert abs(by_a2["beta0"] - d["beta0"]) < 5e-8, (by_a2, d)
    assert abs(by_a2["beta_n"] - d["beta_n"]) < 5e-8, (by_a2, d)


@pytest.mark.slow
def test_degenerate_point_in_kr_bar_agrees_with_a2(default_start):
    """The curve in Kr_bar down from the default scene (beta0 = 0.535 held) ends at the
    degenerate point too, and it is where a2 changes sign along the threshold curve in
    Kr_bar (docs/criticality.md: 44.23537387).  Measured: 44.23537391 (fold curve), 4e-8
    from the a2 route; the tolerance 1e-6 relative is 25 times that."""
    params, start = default_start
    curve = fold_curve(params, vary="Kr_bar", to=30.0, start=start, max_points=120)
    d = curve.degenerate
    assert d is not None, curve.end_reason
    assert d["beta0"] == 0.535 and curve.end_reason.startswith("degenerate point at Kr_bar")
    by_a2 = degenerate_point(params, "ridge", 2, vary="Kr_bar", bracket=(40.0, 80.0), shooting=default_fold_shooting())
    assert abs(by_a2["Kr_bar"] - d["Kr_bar"]) < 1e-6 * by_a2["Kr_bar"], (by_a2, d)
    assert abs(by_a2["beta_n"] - d["beta_n"]) < 1e-7, (by_a2, d)
    assert abs(d["beta_n"] - float(ridge_threshold(d["Kr_bar"], 0.535, 2))) < 1e-10


@pytest.mark.slow
def test_cli_json_keys_and_files(tmp_path, capsys):
    out = tmp_path / "fc"
    assert main(["fold-curve", "--vary", "beta0", "--to", "0.52", "--at", "0.53", "--out", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert set(rec) == {"family", "n", "vary", "points", "at", "degenerate", "end_reason"}
    assert set(rec["points"][0]) == {"Kr_bar", "beta0", "beta_n", "I_r"} == set(rec["at"][0])
    assert abs(rec["points"][0]["beta_n"] - 0.1956087106832755) < 1e-10
    assert {p.name for p in out.iterdir()} == {"fold_curve.json", "fold_curve.npz", "fold_curve.csv", "fold_curve.png"}


@pytest.mark.slow
def test_cli_supercritical_family_exit_2(tmp_path, capsys):
    """The centerline branch n = 2 of the default scene has no fold (its turning point is
    the 3-covered circle, not a fold): exit 2, nothing written."""
    out = tmp_path / "fc"
    assert main(["fold-curve", "--family", "centerline", "--vary", "beta0", "--to", "0.5", "--out", str(out)]) == 2
    assert "has no fold" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_a_fold_at_fixed_amplitude_is_accepted_by_its_residual(default_start):
    """`solve_fold_at_amplitude` takes a root by its residual where Newton's step
    criterion has not triggered (next to the degenerate point, `p` is ill-determined and
    its iterates jitter above the criterion; the curve in Kr_bar of the test above ran out
    of steps there at a residual of 2e-15): from a solved fold, one step (the criterion
    needs two) is a root; from the branch's fold, one step at another amplitude is not
    (its residual is the step's linearisation error)."""
    _, (y0, args) = default_start
    args = fc_mod.FoldArgs(params=args.params, family=args.family, shooting=args.shooting, border_b=args.border_b,
                           border_c=args.border_c, parameter="Kr_bar", n=args.n)
    A = float(fc_mod.fold_amplitude(jnp.asarray(y0), args.theta(KR), args))
    y1, p1, ok1 = fc_mod.solve_fold_at_amplitude(0.9 * A, jnp.asarray(y0), KR, args)
    assert bool(ok1) and abs(float(p1) - KR) > 1e-3  # the fold moved along the curve
    y2, p2, ok2 = fc_mod.solve_fold_at_amplitude(0.9 * A, y1, p1, args, max_steps=1)
    assert bool(ok2) and np.max(np.abs(np.asarray(y2) - np.asarray(y1))) < 1e-9
    _, _, ok3 = fc_mod.solve_fold_at_amplitude(0.5 * A, jnp.asarray(y0), KR, args, max_steps=1)
    assert not bool(ok3)
