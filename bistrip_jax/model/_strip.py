r"""A single narrow developable strip as a constrained rod, sec. 2.

Strains are the components $(\omega_1, \omega_2, \omega_3)$ of the Darboux vector in the
material frame $(d_1, d_2, d_3)$ (`eq:darbouxVectorDefinition`); $k_{11}$ is the internal
(transverse) curvature.  Arrays carry the three components on their last axis and
broadcast over leading axes.
"""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def gauss_constraint(omega: Float[ArrayLike, "... 3"], k11) -> Float[Array, "..."]:
    r"""$\mathcal{C}_d = -\det k = \omega_1 k_{11} + \omega_3^2$, `eq:GaussCondition`."""
    omega = jnp.asarray(omega)
    return omega[..., 0] * k11 + omega[..., 2] ** 2


def geodesic_constraint(omega: Float[ArrayLike, "... 3"], kappa_g) -> Float[Array, "..."]:
    r"""$\mathcal{C}_g = \kappa_g - \omega_2$, `eq:geodesicConstraint`."""
    return kappa_g - jnp.asarray(omega)[..., 1]


def plate_energy_density(omega: Float[ArrayLike, "... 3"], k11, B=1.0) -> Float[Array, "..."]:
    r"""$\frac{B}{2} k:k = \frac{B}{2}(\omega_1^2 + 2\omega_3^2 + k_{11}^2)$, `eq:bendingEnergy2`
    with $k$ from `eq:kFromOmega` (before eliminating $k_{11}$)."""
    omega = jnp.asarray(omega)
    return 0.5 * B * (omega[..., 0] ** 2 + 2.0 * omega[..., 2] ** 2 + k11**2)


def sadowsky_energy_density(omega: Float[ArrayLike, "... 3"], B=1.0) -> Float[Array, "..."]:
    r"""Sadowsky's density $\frac{B}{2}(\omega_1^2 + 2\omega_3^2 + \omega_3^4/\omega_1^2)$,
    `eq:bendingEnergy3`.  Singular at $\omega_1 = 0$ (a flat strip cannot twist)."""
    omega = jnp.asarray(omega)
    w1, w3 = omega[..., 0], omega[..., 2]
    return 0.5 * B * (w1**2 + 2.0 * w3**2 + w3**4 / w1**2)


def developability_multiplier(omega: Float[ArrayLike, "... 3"]) -> Float[Array, "..."]:
    r"""$\lambda_d = -\omega_3^2/\omega_1^2$, solving
    `eq:developabilityConstraint-KEliminiated` ($\omega_1^2\lambda_d + \omega_3^2 = 0$);
    then $k_{11} = \lambda_d\,\omega_1$ (`eq:knSol`)."""
    omega = jnp.asarray(omega)
    return -(omega[..., 2] ** 2) / omega[..., 0] ** 2


def strip_moments(omega: Float[ArrayLike, "... 3"], lambda_g, B=1.0) -> Float[Array, "... 3"]:
    r"""Constitutive law of a developable strip, `eq:constitutiveReduced`:
    $m_1 = B(1-\lambda_d^2)\omega_1$, $m_2 = B\lambda_g$, $m_3 = 2B(1-\lambda_d)\omega_3$,
    with $\lambda_d$ from :func:`developability_multiplier`.

    **Arguments:** `omega`: strains `(..., 3)`; `lambda_g`: multiplier of the geodesic
    constraint (rescaled by `B`); `B`: bending modulus `w D`.

    **Returns:** the moment components `(m_1, m_2, m_3)` in the material frame, `(..., 3)`.
    """
    omega = jnp.asarray(omega)
    lam_d = developability_multiplier(omega)
    m1 = B * (1.0 - lam_d**2) * omega[..., 0]
    m2 = B * jnp.broadcast_to(lambda_g, m1.shape)
    m3 = 2.0 * B * (1.0 - lam_d) * omega[..., 2]
    return jnp.stack([m1, m2, m3], axis=-1)
