"""Criticality of the circle's bifurcations (``scenes/_criticality.py``, ``docs/criticality.md``):
the sign convention, the amplitude, input checks (fast); `a2` against the curvature of
computed branches, against central differences, the degenerate point and the CLI (slow:
the reduction's program compiles in 140-170 s on 2 cores)."""

import json
import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import (
    Criticality,
    DiagramSettings,
    MemoryStore,
    RingParameters,
    Shooting,
    analysis,
    circle_bifurcations,
    circle_criticality,
    default_algorithm,
    degenerate_point,
    follow_branch,
    mode_amplitude,
    ring_diagram,
)
from bistrip_jax.cli.main import main
from bistrip_jax.model import state as st
from bistrip_jax.scenes._criticality import _end_states, _ends_rows
from bistrip_jax.solvers.shooting import circle_nodes, circle_unknowns, shooting_residual, state_scale

PARAMS = RingParameters(155.0, 0.535, 0.535)
SHOOTING = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8())


def _crit(family, a2):
    z = jnp.asarray(0.0)
    return Criticality(family=family, n=2, beta_n_crit=z, a2=jnp.asarray(a2), a1=z, quadratic=z, transversality=z,
                       singular_ratio=z, singularity_offset=z)


def test_sign_convention():
    """Subcritical = the branch leaves on the side where the circle's mode is stable: above a
    ridge threshold (a2 > 0), below a centerline one (a2 < 0)."""
    assert _crit("ridge", 1.0).criticality == "subcritical"
    assert _crit("ridge", -1.0).criticality == "supercritical"
    assert _crit("centerline", -1.0).criticality == "subcritical"
    assert _crit("centerline", 1.0).criticality == "supercritical"
    assert _crit("ridge", 0.0).criticality == "degenerate"
    with pytest.raises(ValueError, match="concrete"):
        jax.jit(lambda a: _crit("ridge", a).criticality)(1.0)


def test_mode_amplitude_of_a_known_mode():
    """A on the circle plus `A0 cos(n s + 0.3)` in beta (ridge) or in Omega_III (centerline)
    at the nodes is A0 (the DFT of the nodes is exact for a pure mode)."""
    s = np.arange(SHOOTING.num_segments) * SHOOTING.segment_length
    nodes = np.asarray(circle_nodes(PARAMS, SHOOTING))
    for family, field, n in (("ridge", st.BETA, 2), ("centerline", st.OMEGA_III, 3)):
        x = nodes.copy()
        x[:, field] += 0.0123 * np.cos(n * s + 0.3)
        u = SHOOTING.pack(jnp.asarray(x), PARAMS)
        assert abs(float(mode_amplitude(u, PARAMS, SHOOTING, family, n)) - 0.0123) < 1e-15
        assert float(mode_amplitude(u, PARAMS, SHOOTING, family, n + 1)) < 1e-15
        np.testing.assert_allclose(mode_amplitude(jnp.stack([u, u]), PARAMS, SHOOTING, family, n), 0.0123, atol=1e-15)


def test_bad_input():
    with pytest.raises(ValueError, match="family"):
        circle_criticality(PARAMS, "none", 2, SHOOTING)
    with pytest.raises(ValueError, match="n"):
        circle_criticality(PARAMS, "ridge", 1, SHOOTING)
    with pytest.raises(ValueError, match="beta0"):
        circle_criticality(RingParameters(155.0, 2.0, 0.5), "ridge", 2, SHOOTING)
    with pytest.raises(ValueError, match="vary"):
        degenerate_point(PARAMS, "ridge", 2, vary="gamma", bracket=(0.1, 0.2))
    with pytest.raises(ValueError, match="bracket"):
        degenerate_point(PARAMS, "ridge", 2, vary="beta0", bracket=(0.3, 0.2))
    with pytest.raises(ValueError, match="beta0"):
        degenerate_point(PARAMS, "ridge", 2, vary="beta0", bracket=(0.3, 1.7))


# -- slow: the reduction compiled once per test process ------------------------------------

def _branch_fit(params, family, shooting, max_A):
    """`(a2_fit, beta_c_fit, criticality)`: least squares of `beta_n = beta_c + a2 A^2 + a4 A^4
    + a6 A^6` over the points of a computed branch with `A <= max_A` (A: mode_amplitude)."""
    (bp,) = circle_bifurcations(params, shooting, (-0.5, 1.5), ns=(2,), families=(family,))
    algorithm = default_algorithm(shooting, max_points=14, detection=dict(branch_points=False),
                                  steps=dict(ds=0.004, ds_max=0.004))
    br = follow_branch(bp, params, shooting, algorithm, amplitude=0.004)
    A = np.asarray(mode_amplitude(jnp.asarray(br.u), params, shooting, family, 2))
    keep = A <= max_A
    assert keep.sum() >= 6, A
    X = np.stack([np.ones(keep.sum()), A[keep] ** 2, A[keep] ** 4, A[keep] ** 6], axis=1)
    coef = np.linalg.lstsq(X, br.beta_n[keep], rcond=None)[0]
    return coef[1], coef[0], bp, br, A


@pytest.mark.slow  # the reduction's compile (~150 s) and two short branches
@pytest.mark.parametrize("scene", [(155.0, 0.535), (155.0, 0.2)])
def test_a2_is_the_curvature_of_the_computed_branch(scene):
    """a2 equals the A^2 coefficient fitted on computed points of the branch (continuation
    from the branch point, A measured by mode_amplitude), to 1e-3 relative, and its sign is
    the branch's direction; the quadratic coefficient vanishes (pitchfork) and the closed-form
    threshold is the shooting system's singular point.  Default scene: ridge subcritical
    (fold 0.1956 above the threshold), centerline supercritical; at beta0 = 0.2 both
    supercritical (the ridge branch leaves downwards, below the degenerate point 0.2721)."""
    params = RingParameters(scene[0], scene[1], scene[1])
    for family in ("ridge", "centerline"):
        c = circle_criticality(params, family, 2, SHOOTING)
        a2_fit, bc_fit, bp, br, A = _branch_fit(params, family, SHOOTING, max_A=0.05)
        # the fit's own error: the branch points hold beta_n to ~1e-10 (Newton at 1e-8 on a
        # residual whose beta_n-derivative is O(1)), over beta_n - beta_c ~ 1e-3: 1e-7, and
        # the truncated A^8 term: a8 A^8 / (a2 A^2) ~ (0.05)^6 = 2e-8
        assert abs(a2_fit - float(c.a2)) <= 1e-3 * abs(float(c.a2)), (family, a2_fit, float(c.a2))
        assert abs(bc_fit - float(c.beta_n_crit)) < 1e-8 and abs(bp.beta_n - float(c.beta_n_crit)) < 1e-9
        # the branch leaves on the side of sign(a2)
        assert np.all(np.sign(br.beta_n[A > 1e-3] - float(c.beta_n_crit)) == np.sign(float(c.a2)))
        assert abs(float(c.a1)) < 1e-10 and abs(float(c.quadratic)) < 1e-12
        assert abs(float(c.singularity_offset)) < 1e-12 and float(c.singular_ratio) < 1e-14
    expected = "subcritical" if scene == (155.0, 0.535) else "supercritical"
    assert circle_criticality(params, "ridge", 2, SHOOTING).criticality == expected
    assert circle_criticality(params, "centerline", 2, SHOOTING).criticality == "supercritical"


@pytest.mark.slow  # one compile of the third-order reduction's JVP: 394 s at load 4 on 2 cores, 2.1 GB
def test_jvp_of_a2_equals_central_differences():
    """d a2 / d(Kr_bar, beta0) by forward mode (`jax.jvp` through the closed-form threshold,
    the circle, the bordered solves and the nested `jvp`s of the reduction; one program for
    both directions, the tangent an argument) against central differences.  On a small
    discretisation (Kr_bar = 20: Tsit5, 16 segments x 8 steps; the default scene's
    Dopri8 32 x 8 program did not finish compiling, docs/criticality.md).  The central
    difference errs by its truncation (third derivative times h^2 / 6) plus a2's round-off
    over h: measured at h = 0.02 in Kr_bar 4e-8 absolute (6.4e-7 relative); the tolerance
    is 1e-5 relative at both steps h and h / 2 (h = 1e-3 in beta0)."""
    sh = Shooting(num_segments=16, steps_per_segment=8)
    x0 = (20.0, 0.535)

    def a2(K, b):
        return circle_criticality(RingParameters(K, b, b), "ridge", 2, sh).a2

    value = jax.jit(a2)
    slope = jax.jit(lambda K, b, tK, tb: jax.jvp(a2, (K, b), (tK, tb))[1])
    for i, h in enumerate((0.02, 1e-3)):  # Kr_bar, beta0
        t = [0.0, 0.0]
        t[i] = 1.0
        d = float(slope(*x0, *t))
        fds = []
        for step in (h, h / 2):
            up, down = list(x0), list(x0)
            up[i] += step
            down[i] -= step
            fds.append((float(value(*up)) - float(value(*down))) / (2 * step))
        print("direction", i, "jvp", d, "central differences", fds)
        for fd in fds:
            assert abs(d - fd) <= 1e-5 * abs(fd), (i, d, fds)


@pytest.mark.slow
def test_degenerate_point_has_a2_zero_and_a_sign_change():
    """Varying beta0 at Kr_bar = 155: a2 = 0 at the point found, opposite signs on either
    side, and `beta_n` its ridge threshold; a bracket without a sign change raises."""
    d = degenerate_point(PARAMS, "ridge", 2, vary="beta0", bracket=DEGENERATE_BRACKET, shooting=SHOOTING)
    assert d["Kr_bar"] == 155.0 and set(d) == {"Kr_bar", "beta0", "beta_n"}
    assert abs(d["beta0"] - 0.27214) < 1e-5  # the value of docs/criticality.md
    a2 = lambda b0: float(circle_criticality(RingParameters(155.0, b0, b0), "ridge", 2, SHOOTING).a2)
    assert abs(a2(d["beta0"])) < 1e-9
    assert a2(d["beta0"] - 1e-3) * a2(d["beta0"] + 1e-3) < 0
    assert abs(d["beta_n"] - float(analysis.ridge_threshold(155.0, d["beta0"], 2))) < 1e-15
    with pytest.raises(ValueError, match="no sign change"):
        degenerate_point(PARAMS, "ridge", 2, vary="beta0", bracket=(0.5, 0.55), shooting=SHOOTING)


#: contains the ridge n = 2 degenerate point at Kr_bar = 155, beta0 = 0.27214 (docs/criticality.md)
DEGENERATE_BRACKET = (0.2, 0.3)


@pytest.mark.slow
def test_cli_thresholds_numeric_reports_the_criticality(capsys):
    """`bistrip thresholds --numeric --json`: ridge_a2, centerline_a2 and their criticality,
    equal to the library's (the CLI's default discretisation is the diagram's at Kr_bar = 155)."""
    assert main(["thresholds", "--Kr", "155", "--beta0", "0.535", "--n", "2", "--numeric", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for fam in ("ridge", "centerline"):
        c = circle_criticality(PARAMS, fam, 2)
        assert r[f"{fam}_a2"] == float(c.a2) and r[f"{fam}_criticality"] == c.criticality
        assert math.isclose(r[f"{fam}_numeric"], float(c.beta_n_crit), abs_tol=1e-9)
    assert (r["ridge_criticality"], r["centerline_criticality"]) == ("subcritical", "supercritical")


@pytest.mark.slow  # a second-order program through the shooting residual's custom_jvp
def test_second_derivative_rows_equal_the_residual_route():
    """The reduction differentiates the segments' end states and applies the residual's rows
    to them (`_ends_rows`); the same second derivative through `shooting_residual` (nested
    `jax.jvp` over its flow's custom_jvp) agrees to round-off, off the circle too."""
    params = PARAMS.replace(beta_n=0.3)
    z = circle_unknowns(params, SHOOTING)[0]
    v = jax.random.normal(jax.random.PRNGKey(0), z.shape) * 1e-2
    z = z + v  # off the circle

    def d2(f):
        return jax.jvp(lambda y: jax.jvp(f, (y,), (v,))[1], (z,), (v,))[1]

    via_residual = d2(lambda y: shooting_residual(y, params, SHOOTING, "ridge"))
    via_rows = _ends_rows(d2(lambda y: _end_states(y, params, SHOOTING)), state_scale(params))
    np.testing.assert_allclose(via_rows, via_residual, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(via_residual))))


@pytest.mark.slow  # a short diagram and the reduction's compile
def test_diagram_summary_records_the_criticality_and_leaves_the_branch():
    """`RingDiagram.summary(criticality=True)` adds `a2` and `criticality` per branch, equal
    to `circle_criticality` on the diagram's discretisation; the stored branch is unchanged."""
    settings = DiagramSettings(families=("ridge",), shooting=SHOOTING, refine=None, max_points=3, stability_grid=0)
    store = MemoryStore()
    d = ring_diagram(PARAMS, settings, store=store)
    before = {k: np.array(v) for k, v in store.pieces["ridge_n2"][0].items()}
    plain, full = d.summary(), d.summary(criticality=True)
    (b,) = full["branches"]
    c = circle_criticality(PARAMS, "ridge", 2, SHOOTING)
    assert b["a2"] == float(c.a2) and b["criticality"] == "subcritical"
    assert "a2" not in plain["branches"][0]
    assert {k: v for k, v in b.items() if k not in ("a2", "criticality")} == plain["branches"][0]
    for k, v in store.pieces["ridge_n2"][0].items():
        np.testing.assert_array_equal(v, before[k], err_msg=k)
