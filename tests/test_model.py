"""Model layer (sec. 2-3): independent routes to the same constitutive law."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import model
from bistrip_jax.model import _bistrip as bistrip, _strip as strip

from .helpers import random_bistrip_states


def _flap_law_in_bisecting_frame(beta, beta_p, Omega_II, Omega_III, Lp, Lm):
    """M = m+ + m-, Delta = (m+ - m-)/2 (eq:totalInternalMoment, eq:differentialMoment)
    built from the single-strip law of each flap: lambda_d from eq:devInTermsOfEpsilon,
    lambda_g = Lambda_+ +- Lambda_- (eq:LambdaGPlusMinus), local frames from
    eq:RotationBisectingFrame.  Nothing here uses the b-moduli or the 5x5 matrix."""
    D = np.broadcast_to(np.eye(3), beta.shape + (3, 3))  # bisecting frame as the basis
    m = {}
    for eps in (1.0, -1.0):
        omega = strip_omega = bistrip.flap_strains(beta, beta_p, Omega_II, Omega_III, eps)
        # eq:devInTermsOfEpsilon: sigma^2 lambda_d + (Omega_III + eps beta')^2 = 0
        sg = Omega_II * np.sin(beta)
        lam_d = -((Omega_III + eps * beta_p) ** 2) / sg**2
        np.testing.assert_allclose(strip.developability_multiplier(strip_omega), lam_d, rtol=1e-13)
        local = strip.strip_moments(omega, Lp + eps * Lm)
        frame = bistrip.flap_frame(D, beta, eps)  # rows d1, d2, d3 in the D basis
        m[eps] = jnp.einsum("...i,...ij->...j", local, frame)
    return m[1.0] + m[-1.0], 0.5 * (m[1.0] - m[-1.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_5x5_law_equals_sum_and_half_difference_of_flap_laws(seed):
    q = random_bistrip_states(seed, 500)
    M_ref, D_ref = _flap_law_in_bisecting_frame(*q)
    law = model.constitutive_law(*q)
    # Both are a handful of float64 operations on O(1..100) numbers: agreement to ~1e-12
    # relative to the size of the moments is the round-off level.
    scale = 1.0 + np.abs(M_ref).max()
    np.testing.assert_allclose(law.M, M_ref, atol=1e-12 * scale, rtol=0)
    np.testing.assert_allclose(law.Delta, D_ref, atol=1e-12 * scale, rtol=0)


def test_strip_law_is_energy_gradient_plus_constraint_forces():
    """Appendix A / eq:constrainedRodsRestate: with k11 = lambda_d omega_1 (eq:knSol),
    m_i = dW/domega_i - B lambda_d dC_d/domega_i - B lambda_g dC_g/domega_i, and the
    internal equilibrium -dW/dk11 + B lambda_d dC_d/dk11 = 0 holds.  Gradients by autodiff
    of the plate energy and of the constraints."""
    rng = np.random.default_rng(3)
    B, kappa_g = 1.7, 0.8
    for _ in range(50):
        omega = jnp.asarray(rng.normal(size=3) + np.array([2.0, 0.0, 0.0]))
        lam_g = float(rng.normal())
        lam_d = strip.developability_multiplier(omega)
        k11 = lam_d * omega[0]
        W = lambda w, k: strip.plate_energy_density(w, k, B)
        dW_dw, dW_dk = jax.grad(W, argnums=(0, 1))(omega, k11)
        dCd_dw, dCd_dk = jax.grad(strip.gauss_constraint, argnums=(0, 1))(omega, k11)
        dCg_dw = jax.grad(strip.geodesic_constraint)(omega, kappa_g)
        m_energy = dW_dw - B * lam_d * dCd_dw - B * lam_g * dCg_dw
        np.testing.assert_allclose(strip.strip_moments(omega, lam_g, B), m_energy, rtol=1e-13, atol=1e-13)
        # equilibrium of the internal variable, and the constraint itself
        assert abs(-dW_dk + B * lam_d * dCd_dk) < 1e-13
        assert abs(strip.gauss_constraint(omega, k11)) < 1e-13


def test_sadowsky_energy_is_plate_energy_on_the_constraint():
    """eq:bendingEnergy3 = eq:bendingEnergy2 once k11 is eliminated by C_d = 0."""
    rng = np.random.default_rng(4)
    omega = rng.normal(size=(100, 3)) + np.array([1.5, 0.0, 0.0])
    k11 = -(omega[:, 2] ** 2) / omega[:, 0]
    np.testing.assert_allclose(
        strip.sadowsky_energy_density(omega), strip.plate_energy_density(omega, k11), rtol=1e-13
    )


def test_nearly_circular_law_agrees_to_first_order():
    """M_II^nc (eq:linearizedFinalConstitutive-M2nc) vs the full law with Lambda_+ from the
    exact ridge balance (eq:ridgeEquilibriumInCoordinates), along
    beta = beta0 + eps b1(s), Omega_III = eps w1(s).  Agreement to first order means the
    difference is O(eps^2) or smaller: the measured log-log slope must be >= 1.9.  (It
    comes out 3.0: the corrections to b3+ and b3- are quadratic in (Omega_III, beta')
    and multiply first-order terms, those to b1+- are quartic.)"""
    beta0, Kr, beta_n = 0.535, 155.0, 0.3
    kappa_g = np.cos(beta0)
    ridge = model.LinearRidge(Kr=Kr, beta_n=beta_n)
    s = 0.7

    def errors(eps):
        beta_f = lambda s: beta0 + eps * (jnp.cos(2 * s) + 0.3 * jnp.sin(3 * s))
        Om3_f = lambda s: eps * (0.5 * jnp.sin(2 * s) - 0.2)
        bp_f = jax.grad(beta_f)
        b, bp, bpp = beta_f(s), bp_f(s), jax.grad(bp_f)(s)
        Om3 = Om3_f(s)
        Om2 = model.omega_II_from_beta(b, kappa_g)

        def Delta_III(s):
            bb = beta_f(s)
            return model.constitutive_law(bb, bp_f(s), model.omega_II_from_beta(bb, kappa_g),
                                          Om3_f(s), 0.0, 0.0).Delta[2]

        dD3 = jax.grad(Delta_III)(s)
        # exact Lambda_+ : Delta_I is affine in Lambda_+ (eq:effectiveConstitutiveLaw)
        mod = model.averaged_moduli(b, bp, Om2, Om3)
        Q = ridge.moment(2 * b)
        # Delta_III' - Delta_I Omega_II - Q = 0 with Delta_I = cb sb b1p Om2 - sb Lp
        Lp = (Q - dD3 + jnp.cos(b) * jnp.sin(b) * mod.b1p * Om2**2) / (jnp.sin(b) * Om2)
        full = model.constitutive_law(b, bp, Om2, Om3, Lp, 0.0)
        nc = model.M_II_nearly_circular(Om2, b, bpp, ridge)
        return abs(float(full.M[1] - nc)), abs(float(full.M[2] - model.M_III_nearly_circular(Om3)))

    eps = np.array([1e-2, 5e-3, 2.5e-3, 1.25e-3])
    e = np.array([errors(x) for x in eps])
    for k in range(2):
        slope = np.polyfit(np.log(eps), np.log(e[:, k]), 1)[0]
        assert slope >= 1.9, (k, slope, e[:, k])
        assert e[0, k] / e[-1, k] > 50  # eps shrinks 8x: a quadratic error drops 64x


def test_appendix_B_symmetry_of_the_law():
    """eq:TransformationOfStrainBySymmetry: Omega_III -> -Omega_III, beta, beta', Omega_II
    unchanged, Lambda_+- -> +-Lambda_+-; then M_j -> eta_j M_j and Delta_j -> -eta_j Delta_j
    with eta = (-1, +1, -1) (eq:eta)."""
    beta, bp, Om2, Om3, Lp, Lm = random_bistrip_states(5, 300)
    a = model.constitutive_law(beta, bp, Om2, Om3, Lp, Lm)
    b = model.constitutive_law(beta, bp, Om2, -Om3, Lp, -Lm)
    eta = np.array([-1.0, 1.0, -1.0])
    np.testing.assert_allclose(b.M, eta * np.asarray(a.M), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(b.Delta, -eta * np.asarray(a.Delta), rtol=1e-13, atol=1e-12)


def test_law_is_jittable_vmappable_and_differentiable():
    q = [jnp.asarray(x) for x in random_bistrip_states(6, 8)]
    f = lambda *x: model.constitutive_law(*x).M
    np.testing.assert_allclose(jax.jit(f)(*q), f(*q), rtol=1e-14)
    np.testing.assert_allclose(jax.vmap(f)(*q), f(*q), rtol=1e-14)
    # forward vs reverse mode of one component: two AD routes
    g = lambda b: model.constitutive_law(b, q[1][0], q[2][0], q[3][0], q[4][0], q[5][0]).M[0]
    np.testing.assert_allclose(jax.grad(g)(q[0][0]), jax.jacfwd(g)(q[0][0]), rtol=1e-12)
    h = 1e-6
    fd = (g(q[0][0] + h) - g(q[0][0] - h)) / (2 * h)
    np.testing.assert_allclose(jax.grad(g)(q[0][0]), fd, rtol=1e-6)


def test_ridge_energy_derivative_is_twice_the_moment():
    """U_r' = 2 Q_r(2 beta) (work of the hinge, sec. 3.3)."""
    ridge = model.LinearRidge(Kr=155.0, beta_n=0.3)
    for beta in [0.1, 0.5, 1.2]:
        np.testing.assert_allclose(jax.grad(ridge.energy)(beta), 2 * ridge.moment(2 * beta), rtol=1e-14)
    np.testing.assert_allclose(model.linear_ridge_moment(0.5, 0.3, 155.0), 155.0 * 0.4, rtol=1e-14)
