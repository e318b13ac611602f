"""Circular ring (sec. 4): the closed-form circle solves the full equations."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import base_state, model
from bistrip_jax.model import state as st

from .helpers import DEFAULT_SCENE


def test_gamma_beta0_r0_relations():
    gamma = 0.8
    b0 = base_state.beta0_from_gamma(gamma)
    np.testing.assert_allclose(np.cos(b0), 1 - gamma / (2 * math.pi), rtol=1e-15)
    np.testing.assert_allclose(base_state.gamma_from_beta0(b0), gamma, rtol=1e-14)
    # kappa_g = 1/rho = Omega_II^0 cos(beta0) with Omega_II^0 = 1/r0 (eq:planar-beta0)
    np.testing.assert_allclose(np.cos(b0) / base_state.r0_from_gamma(gamma, rho=2.0), 1 / 2.0, rtol=1e-14)


def test_default_scene_transition():
    # paper, sec. 7: the over/undercurved transition at beta_n = 0.537; the equation gives
    # 0.535 + tan(0.535)/310 = 0.53691; 1e-4 is the rounding of 0.5369.
    bt = base_state.transition_beta_n(**DEFAULT_SCENE)
    assert abs(bt - 0.5369) < 1e-4
    assert abs(base_state.prestress_moment(DEFAULT_SCENE["Kr_bar"], DEFAULT_SCENE["beta0"], bt)) < 1e-12
    assert base_state.curvature_class(155.0, 0.535, 0.3) == "overcurved"
    assert base_state.curvature_class(155.0, 0.535, 0.6) == "undercurved"


@pytest.mark.parametrize("beta_n", [0.17, 0.4, 0.6])
def test_circular_state_satisfies_law_and_balance(beta_n):
    """The closed form X0(s) satisfies: the kinematics R' = D_III, D' = Omega x D with
    Omega = Omega_II D_II; the geodesic constraint; N' = 0; the three moment balances
    M' + R' x N = 0 (eq:2Strips-BalanceOfMoments) and the ridge balance
    (eq:ridgeEquilibriumInCoordinates), all with the full constitutive law and
    derivatives in s by autodiff."""
    Kr, b0 = DEFAULT_SCENE["Kr_bar"], DEFAULT_SCENE["beta0"]
    kappa_g = np.cos(b0)
    ridge = model.LinearRidge(Kr=Kr, beta_n=beta_n)
    X = lambda s: base_state.circular_state(s, Kr, b0, beta_n)

    def fields(s):
        x = st.unpack(X(s))
        D_I = jnp.cross(x.D_II, x.D_III)
        Om2 = model.omega_II_from_beta(x.beta, kappa_g)
        law = model.constitutive_law(x.beta, x.beta_p, Om2, x.Omega_III, x.Lambda_p, x.Lambda_m)
        frame = jnp.stack([D_I, x.D_II, x.D_III])
        M_lab = law.M @ frame
        Omega_lab = Om2 * x.D_II + x.Omega_III * x.D_III
        return x, M_lab, law, Omega_lab, D_I

    for s in [0.0, 0.9, 2.5, 5.0]:
        x, M_lab, law, Om, D_I = fields(s)
        dX = jax.jacfwd(X)(s)
        d = st.unpack(dX)
        np.testing.assert_allclose(d.R, x.D_III, atol=1e-14)
        np.testing.assert_allclose(d.D_III, jnp.cross(Om, x.D_III), atol=1e-14)
        np.testing.assert_allclose(d.D_II, jnp.cross(Om, x.D_II), atol=1e-14)
        dM = jax.jacfwd(lambda s: fields(s)[1])(s)
        np.testing.assert_allclose(dM + jnp.cross(x.D_III, x.N), 0.0, atol=1e-12)
        dD3 = jax.jacfwd(lambda s: fields(s)[2].Delta[2])(s)
        ridge_res = dD3 - law.Delta[0] * model.omega_II_from_beta(x.beta, kappa_g) - ridge.moment(2 * x.beta)
        assert abs(ridge_res) < 1e-11
        # orthonormal frame, normalisation of sec. 7 at s = 0
        np.testing.assert_allclose(jnp.stack([D_I, x.D_II, x.D_III]) @ jnp.stack([D_I, x.D_II, x.D_III]).T,
                                   np.eye(3), atol=1e-14)
    x0 = st.unpack(X(0.0))
    np.testing.assert_allclose(x0.R, 0.0, atol=1e-15)
    np.testing.assert_allclose(x0.D_III, [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(x0.D_II, [0, 1, 0], atol=1e-15)
    # M = M_II^0 e_normal with M_II^0 from eq:momentPreStress-Explicit
    np.testing.assert_allclose(fields(1.0)[2].M[1], base_state.prestress_moment(Kr, b0, beta_n), rtol=1e-12)
    # closes after L = 2 pi
    np.testing.assert_allclose(X(2 * np.pi), X(0.0), atol=1e-14)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: base_state.beta0_from_gamma(7.0), "gamma must lie in"),
        (lambda: base_state.beta0_from_gamma(0.0), "gamma must lie in"),
        (lambda: base_state.transition_beta_n(0.0, 0.5), "Kr_bar must be finite and > 0"),
        (lambda: base_state.transition_beta_n(float("nan"), 0.5), "Kr_bar must be finite"),
        (lambda: base_state.transition_beta_n(155.0, 1.6), "beta0 must lie in"),
        (lambda: base_state.circular_state(0.0, 155.0, 0.5, float("inf")), "beta_n must be finite"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
