"""Numerical stability at the extremes of the parameters (docs/extremes.md): for each case
the library either returns an answer checked against an independent route (the closed
forms of sec. 5, a tighter solve) or stops with a clear reason; never a silent NaN,
never a wrong answer flagged as a success."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from bistrip_jax import analysis, model
from bistrip_jax.continuation import BlockJacobian
from bistrip_jax.base_state import RingParameters, circular_state
from bistrip_jax.model import state as st
from bistrip_jax.scenes import _ring as ring
from bistrip_jax.solvers import RESULTS, NewtonOptions, Shooting, phi, solve_ring
from bistrip_jax.solvers import shooting_jacobian
from bistrip_jax.solvers.shooting import (
    circle_nodes,
    default_num_segments,
    family_code,
)
from bistrip_jax.stability import numeric_thresholds

#: the corners of the parameter space the docs' table covers
BETA0_EXTREMES = [1e-4, math.pi / 2 - 1e-4]
KR_EXTREMES = [1e-3, 1e6]


@pytest.mark.parametrize(
    "Kr_bar, beta0",
    [(155.0, b) for b in BETA0_EXTREMES] + [(k, 0.535) for k in KR_EXTREMES],
)
@pytest.mark.parametrize("n", [2, 20])
def test_exact_jacobian_thresholds_match_closed_forms_at_the_extremes(Kr_bar, beta0, n):
    """The roots of det(A - i n I) from the full ODE's Jacobian (no closed form) over the
    admissible range |beta_n| <= pi/2 equal the admissible closed-form thresholds, and
    nothing else is reported.  At beta0 = 1e-4 both roots lie within 1e-4 of beta0 and at
    Kr_bar = 1e6 the centerline root lies 2e-6 above it: the scan must resolve them.
    Tolerance: Brent runs to 1e-13 absolute; 1e-9 relative leaves room for the round-off
    of a 17 x 17 determinant whose entries reach Kr_bar."""
    roots = numeric_thresholds(Kr_bar, beta0, n)
    if beta0 < 1e-3:  # an asymmetric window, as `bistrip diagram` scans: no grid point at 0
        assert [f for _, f in numeric_thresholds(Kr_bar, beta0, n, (-0.2, 1.5))] == ["ridge", "centerline"]
    expect = {"ridge": float(analysis.ridge_threshold(Kr_bar, beta0, n)),
              "centerline": float(analysis.centerline_threshold(Kr_bar, beta0, n))}
    admissible = {f: b for f, b in expect.items() if abs(b) <= math.pi / 2}
    assert sorted(f for _, f in roots) == sorted(admissible), (roots, expect)
    for b, fam in roots:
        assert abs(b - admissible[fam]) <= 1e-9 * max(abs(admissible[fam]), 1e-3), (fam, b, expect)
    assert all(math.isfinite(b) for b, _ in roots)


# ---- the BVP solver: a checked answer or a clear reason -----------------------------

SH = Shooting(num_segments=32, steps_per_segment=8)
FAILURES = ("max_steps_reached", "not_converged", "singular_jacobian", "beta_reached_zero",
            "nonfinite", "unfolding_nonzero")


def _failed_with(sol, names=FAILURES):
    """The solve failed with one of the named reasons, and says which."""
    return any(sol.result == getattr(RESULTS, name) for name in names) and bool(sol.reason)


def _solve(Kr_bar, beta0, beta_n, seed, amplitude):
    p = RingParameters(Kr_bar, beta0, beta_n)
    return solve_ring(p, seed=seed, amplitude=amplitude, shooting=SH, throw=False)


@pytest.mark.parametrize(
    "Kr_bar, beta0, beta_n, seed, amplitude",
    [
        # soft ridge: every closed-form threshold is far outside |beta_n| <= pi/2, so the
        # circle is the only nearby solution and Newton must return to it
        (1e-3, 0.535, 0.4, "ridge", 0.3),
        (1e-3, 0.535, 0.4, "centerline", 0.02),
        # nearly flat fold (dihedral angle pi - 2 beta0 -> pi), circle stable
        (155.0, 0.01, 0.01, "ridge", 5e-4),
        # nearly closed fold (beta0 -> pi/2), from the circle's own state
        (155.0, math.pi / 2 - 1e-4, 1.0, "none", 0.0),
    ],
)
def test_solver_returns_the_circle_or_a_reason(Kr_bar, beta0, beta_n, seed, amplitude):
    """Where the circle is the solution (sec. 4: it solves the BVP for every beta_n, with
    I_r = I_c = 0 exactly), a solve at the extremes either returns it (checked: I_r, I_c
    and beta - beta0 at round-off of the residual tolerance 1e-8) or fails with one of the
    documented reasons; a success that is not the circle fails the test."""
    sol = _solve(Kr_bar, beta0, beta_n, seed, amplitude)
    print(Kr_bar, beta0, beta_n, seed, sol.converged, sol.reason, float(sol.residual_norm))
    if sol.converged:
        assert float(sol.I_r) < 1e-8 and float(sol.I_c) < 1e-8
        assert float(np.max(np.abs(np.asarray(sol.beta) - beta0))) < 1e-6
        assert np.all(np.isfinite(np.asarray(sol.X)))
    else:
        assert _failed_with(sol)


def test_beta0_at_the_edge_of_the_domain_is_flagged():
    """beta0 = 1e-4 < BETA_EDGE: the circle itself sits at the model's edge (sigma ~ 1e-4,
    moduli ~ sigma^-4, sec. 4.2); a solve says so instead of claiming a solution."""
    sol = _solve(155.0, 1e-4, 1.3e-4, "ridge", 5e-6)
    assert sol.result == RESULTS.beta_reached_zero and "edge of the model's domain" in sol.reason


def test_seed_through_beta_zero_is_flagged():
    """A seed of amplitude 0.6 > beta0 crosses beta = 0 (sigma = 0, sec. 4.2): flagged,
    whatever Newton does with it, never a success and never a NaN passed on as a value."""
    sol = _solve(155.0, 0.535, 0.0, "ridge", 0.6)
    assert _failed_with(sol, ("beta_reached_zero", "nonfinite")), sol.reason
    with pytest.raises(RuntimeError, match="solve_ring failed"):
        solve_ring(RingParameters(155.0, 0.535, 0.0), seed="ridge", amplitude=0.6, shooting=SH)


def test_stiff_ridge_beyond_the_dense_jacobian_is_refused_before_compiling():
    """Kr_bar = 1e6 needs 4096 segments (segments of 2.5/sqrt(Kr_bar)): 69,624 unknowns, a
    39 GB dense Jacobian.  The dense route refuses it with the routes that do hold there
    (the structured solve, the thresholds above), before any compilation; so does the
    continuation's dense route, while its `"auto"` route is the structured one. (The
    structured route solves it: tests/test_block_linear.py, tests/test_block_continuation.py.)"""
    p = RingParameters(1e6, 0.535, 0.3)
    assert default_num_segments(1e6) == 4096
    with pytest.raises(ValueError, match=r"4096 shooting segments give 69624 unknowns.*block.*numeric_thresholds"):
        solve_ring(p, seed="ridge", newton=NewtonOptions(linear_solver="dense"))
    with pytest.raises(ValueError, match="dense Newton Jacobian"):
        ring.ring_problem(p, Shooting(num_segments=4096), "ridge", linear_solver="dense")
    problem = ring.ring_problem(p, Shooting(num_segments=4096), "ridge")
    assert isinstance(problem.linear_algebra, BlockJacobian) and problem.linear_algebra.num_segments == 4096


def test_sigma_to_zero_is_an_error_in_phi_not_a_nan():
    """The checked right-hand side raises at sigma -> 0 (beta = 0) and at cos(beta) -> 0
    rather than returning inf/NaN (eqx.error_if, solvers/_rhs.py)."""
    import equinox as eqx

    X = np.asarray(circular_state(0.0, 155.0, 0.535, 0.3))
    ridge = model.LinearRidge(Kr=155.0, beta_n=0.3)
    for beta in (0.0, math.pi / 2):
        Xb = X.copy()
        Xb[st.BETA] = beta
        with pytest.raises(eqx.EquinoxRuntimeError, match="sigma|cos\\(beta\\)"):
            jax.block_until_ready(phi(jnp.asarray(Xb), math.cos(0.535), ridge))


_JAC = jax.jit(shooting_jacobian, static_argnums=(2,))


def _located_circle_threshold(shooting, guess, half_width):
    """The beta_n minimising the smallest singular value of the plain BVP's Jacobian on
    the circle (no closed form used inside the bracket), and the singular values there."""
    def sv(b):
        p = RingParameters(155.0, 0.535, b)
        z = shooting.pack(circle_nodes(p, shooting), p)
        return np.linalg.svd(np.asarray(_JAC(z, p, shooting, family_code("none"))), compute_uv=False)

    found = minimize_scalar(lambda b: sv(b)[-1], bounds=(guess - half_width, guess + half_width),
                            method="bounded", options=dict(xatol=1e-11))
    return found.x, sv(found.x)


@pytest.mark.slow  # ~16 s on 2 cores
def test_wavenumber_20_threshold_converges_to_the_closed_form():
    """n = 20 (wavelength 0.31, 1.6 segments of 32): the shooting Jacobian's double point
    converges to the closed-form ridge threshold as the Tsit5 steps per segment double
    (measured 5.6e-6 at 8 steps, 9.4e-8 at 16, 1.0e-9 at 32: order ~6); at 8 steps the
    n = 20 threshold is off by 5.6e-6, which docs/extremes.md states."""
    bc = float(analysis.ridge_threshold(155.0, 0.535, 20))
    errors = []
    for steps in (8, 16):
        b, sv = _located_circle_threshold(Shooting(num_segments=32, steps_per_segment=steps), bc, 3e-3)
        errors.append(abs(b - bc))
        assert sv[-2] < 1e-3 * sv[-3]  # two singular values vanish together: the double point
    print("n=20 threshold errors", errors)
    assert errors[1] < errors[0] / 16  # at least 4th order (Tsit5 is 5th order)
    assert errors[1] < 1e-6
