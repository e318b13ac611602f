"""Flap surfaces of a ring solution (``scenes/_ring_geometry.py``) and their picture
(``plotting/_surfaces.py``)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax.base_state import circular_state
from bistrip_jax.model import flap_frame, flap_strains, omega_II_from_beta
from bistrip_jax.model import state as st
from bistrip_jax.scenes._ring_geometry import (
    bisecting_frame,
    curvature_form,
    flap_rulings,
    flap_surfaces,
)
from bistrip_jax.solvers import phi_unchecked
from bistrip_jax.base_state import RingParameters

from .helpers import DEFAULT_SCENE, OTHER_SCENE

ROUNDOFF = 1e-12  # float64 round-off on O(1) coordinates, a few operations deep


def _circle(scene, K=16, beta_n=0.3):
    s = np.arange(K, dtype=float) * (2 * math.pi / K)
    return s, circular_state(s, scene["Kr_bar"], scene["beta0"], beta_n)


@pytest.mark.parametrize("scene", [DEFAULT_SCENE, OTHER_SCENE])
def test_circle_flaps_are_the_hand_computed_cones(scene):
    # On the circle (sec. 4) R = (sin s, 0, cos s - 1), D_III = (cos s, 0, -sin s),
    # D_II = e_y, D_I = D_II x D_III = (-sin s, 0, -cos s) (towards the centre (0,0,-1));
    # beta' = Omega_III = 0 so omega_3 = 0 and the rulings are d_1 = cos b0 D_I +- sin b0 e_y
    # (eq:RotationBisectingFrame): the flaps are two cones about the ring's axis.
    b0, width, num_v = scene["beta0"], 0.12, 5
    s, X = _circle(scene)
    plus, minus = flap_surfaces(X, math.cos(b0), width, num_v)
    assert plus.shape == minus.shape == (16, 5, 3)
    v = np.linspace(0.0, width, num_v)[None, :]
    S, C = np.sin(s)[:, None], np.cos(s)[:, None]
    for eps, surf in ((1.0, plus), (-1.0, minus)):
        x = S - v * math.cos(b0) * S
        y = eps * v * math.sin(b0) + 0 * S
        z = (C - 1.0) - v * math.cos(b0) * C
        np.testing.assert_allclose(surf, np.stack([x, y, z], axis=-1), atol=ROUNDOFF)
        # and, equivalently, a cone: distance to the axis 1 - v cos b0, height +- v sin b0
        rho = np.hypot(surf[..., 0], surf[..., 2] + 1.0)
        np.testing.assert_allclose(rho, 1.0 - v * math.cos(b0) + 0 * S, atol=ROUNDOFF)


def test_circle_rulings_orthogonal_to_tangent_and_flaps_meet_at_ridge():
    s, X = _circle(DEFAULT_SCENE)
    kg = math.cos(DEFAULT_SCENE["beta0"])
    gp, gm = flap_rulings(X, kg)
    D_III = np.asarray(X[:, st.D_III])
    # omega_3 = 0 on the circle: the ruling is d_1, orthogonal to D_III = d_3 exactly
    np.testing.assert_allclose(np.sum(np.asarray(gp) * D_III, axis=1), 0.0, atol=ROUNDOFF)
    np.testing.assert_allclose(np.sum(np.asarray(gm) * D_III, axis=1), 0.0, atol=ROUNDOFF)
    # unit length there (d_1 is a unit vector), and the two flaps open by 2 beta0
    np.testing.assert_allclose(np.linalg.norm(gp, axis=1), 1.0, atol=ROUNDOFF)
    cos_angle = np.sum(np.asarray(gp) * np.asarray(gm), axis=1)
    np.testing.assert_allclose(cos_angle, math.cos(2 * DEFAULT_SCENE["beta0"]), atol=ROUNDOFF)
    plus, minus = flap_surfaces(X, kg, 0.12, 4)
    # v = 0 is the ridge for both flaps (exactly: R + 0 * g)
    np.testing.assert_array_equal(plus[:, 0], np.asarray(X[:, st.R]))
    np.testing.assert_array_equal(minus[:, 0], np.asarray(X[:, st.R]))


def _random_states(seed, size):
    """Random states: orthonormal (D_II, D_III), beta in (0.2, 1.2), O(1) strains."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(size, 3, 3)))[0]
    D_III, D_II = Q[:, :, 0], Q[:, :, 1]
    X = np.zeros((size, 17))
    X[:, st.R] = rng.normal(size=(size, 3))
    X[:, st.D_III], X[:, st.D_II] = D_III, D_II
    X[:, st.N] = rng.normal(size=(size, 3))
    X[:, st.BETA] = rng.uniform(0.2, 1.2, size)
    X[:, st.BETA_P] = rng.normal(0.0, 0.5, size)
    X[:, st.OMEGA_III] = rng.normal(0.0, 0.5, size)
    X[:, st.LAMBDA_P:] = rng.normal(0.0, 1.0, (size, 2))
    kappa_g = rng.uniform(0.3, 1.0)
    return jnp.asarray(X), kappa_g


def test_generatrix_is_the_null_direction_of_k_at_random_states():
    X, kg = _random_states(0, 50)
    gp, gm = flap_rulings(X, kg)
    D = bisecting_frame(X)
    x = st.unpack(X)
    for eps, g in ((1.0, gp), (-1.0, gm)):
        d = flap_frame(D, x.beta, eps)
        # components of g in (d_3, d_1), then k . g with k from eq:kFromOmega built here
        # from the model's strains (eq:MaterialAndBisectingFrame2) and eq:GaussCondition
        gc = jnp.stack([jnp.sum(g * d[:, 2], -1), jnp.sum(g * d[:, 0], -1)], axis=-1)
        w = flap_strains(x.beta, x.beta_p, omega_II_from_beta(x.beta, kg), x.Omega_III, eps)
        w1, w3 = w[:, 0], w[:, 2]
        k = jnp.stack([jnp.stack([-w1, w3], -1), jnp.stack([w3, -(w3**2) / w1], -1)], -2)
        np.testing.assert_allclose(jnp.einsum("kij,kj->ki", k, gc), 0.0, atol=1e-10)
        np.testing.assert_allclose(curvature_form(X, kg, eps), k, atol=ROUNDOFF)
        # g lies in the flap's tangent plane (no d_2 component)
        np.testing.assert_allclose(jnp.sum(g * d[:, 1], -1), 0.0, atol=ROUNDOFF)
        # the non-trivial case: the rulings are tilted away from d_1 (omega_3 != 0)
        assert float(jnp.max(jnp.abs(gc[:, 0]))) > 0.1


def test_surface_is_developable_along_the_ode_flow():
    # Independent route: move along s with the ODE (Phi, sec. 7).  On a developable surface
    # the tangent plane is constant along a ruling, so d/ds X(s, v) = J_X(point) . Phi(X)
    # has no d_2 component at any v.  This uses the kinematics of the ODE, not eq:kFromOmega.
    X, kg = _random_states(1, 20)
    ridge = RingParameters(155.0, 0.535, 0.3).ridge
    v = 0.1

    def ruling(Xk, eps):
        gp, gm = flap_rulings(Xk, kg)
        return gp if eps > 0 else gm

    def untilted(Xk, eps):  # control: d_1 alone, the ruling only where omega_3 = 0
        return flap_frame(bisecting_frame(Xk), Xk[st.BETA], eps)[0]

    def d2_rate(Xk, eps, g):
        dX = phi_unchecked(Xk, kg, ridge)
        dpoint = jax.jvp(lambda Y: Y[st.R] + v * g(Y, eps), (Xk,), (dX,))[1]
        d2 = flap_frame(bisecting_frame(Xk), Xk[st.BETA], eps)[1]
        return dpoint @ d2, jnp.linalg.norm(dpoint)

    for eps in (1.0, -1.0):
        along_d2, size = jax.jit(jax.vmap(lambda Xk: d2_rate(Xk, eps, ruling)))(X)
        # relative to |dpoint|; the d_3 term carries (omega_3/omega_1)', whose round-off is
        # amplified by the 4x4 solve for the highest derivatives
        assert np.all(np.abs(along_d2) < 1e-10 * (1.0 + size))
        # the control is not developable along d_1: d_2 . d/ds X = v omega_3 (= v * O(0.5))
        wrong, _ = jax.jit(jax.vmap(lambda Xk: d2_rate(Xk, eps, untilted)))(X)
        w3 = X[:, st.OMEGA_III] + eps * X[:, st.BETA_P]
        np.testing.assert_allclose(wrong, v * w3, rtol=1e-10, atol=1e-12)


def test_bad_input_messages():
    _, X = _circle(DEFAULT_SCENE)
    with pytest.raises(ValueError, match=r"X must have shape \(\.\.\., 17\)"):
        flap_rulings(jnp.zeros((4, 16)), 0.8)
    with pytest.raises(ValueError, match="width must be a finite number > 0"):
        flap_surfaces(X, 0.8, -0.1)
    with pytest.raises(ValueError, match="num_v must be an integer >= 2"):
        flap_surfaces(X, 0.8, 0.1, 1)


def test_plot_solution_3d_draws_both_flaps_equal_aspect():
    from bistrip_jax.plotting._surfaces import plot_solution_3d

    _, X = _circle(DEFAULT_SCENE, K=32)
    fig = plot_solution_3d((np.asarray(X), math.cos(DEFAULT_SCENE["beta0"])), width=0.12)
    ax = fig.axes[0]
    assert len(ax.collections) == 2  # outer and inner flap surfaces
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d())]
    np.testing.assert_allclose(spans, spans[0], rtol=1e-12)  # equal aspect: same ranges
    with pytest.raises(ValueError, match="plot_solution_3d takes"):
        plot_solution_3d(np.asarray(X))


def test_ensure_backend_keeps_a_forced_backend_unless_files_only():
    """A backend forced by ``MPLBACKEND`` is kept; `files_only` selects Agg over it (the
    CLI's drawing thread), checked in a new process (the backend is process-wide)."""
    import os
    import subprocess
    import sys

    code = ("from bistrip_jax.plotting import ensure_backend\n"
            "print(ensure_backend().lower(), ensure_backend(files_only=True).lower())\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, MPLBACKEND="svg"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["svg", "agg"]
