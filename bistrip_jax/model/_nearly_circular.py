r"""Simplified constitutive law for nearly circular configurations, sec. 3.7."""

import jax.numpy as jnp

from ._ridge import AbstractRidgeLaw


def lambda_plus_nearly_circular(Omega_II, beta, beta_pp, kappa_g, ridge: AbstractRidgeLaw, B=1.0):
    r"""$\Lambda_+ = \kappa_g + (Q_r(2\beta)/B - 2\beta'')/(\Omega_{II}\sin\beta)$,
    `eq:linearizedCaseEliminateLambdaPlus` (ridge balance solved to linear order)."""
    return kappa_g + (ridge.moment(2.0 * beta) / B - 2.0 * beta_pp) / (Omega_II * jnp.sin(beta))


def M_II_nearly_circular(Omega_II, beta, beta_pp, ridge: AbstractRidgeLaw, B=1.0):
    r"""$M_{II}^{nc} = 2B\Omega_{II} + \frac{2B}{\Omega_{II}\tan\beta}
    \left(\frac{Q_r(2\beta)}{B} - 2\beta''\right)$, `eq:linearizedFinalConstitutive-M2nc`.

    A second-gradient law: through `eq:kappaG-OmegaII`, $\beta$ is a function of
    $\Omega_{II}$, so $M_{II}$ depends on $\Omega_{II}$ and its first two derivatives.
    Valid to first order in $\beta - \beta_0$ and $\Omega_{III}$; the other components
    are $M_I = \Lambda_I$ (a multiplier) and $M_{III} = 4B\Omega_{III}$
    (`eq:linearizedFinalConstitutive`).

    **Arguments:** `Omega_II` (1/length), `beta` (rad), `beta_pp` $=\beta''$, `ridge`
    (hinge law), `B`.
    """
    Q = ridge.moment(2.0 * beta)
    return 2.0 * B * Omega_II + 2.0 * B / (Omega_II * jnp.tan(beta)) * (Q / B - 2.0 * beta_pp)


def M_III_nearly_circular(Omega_III, B=1.0):
    r"""$M_{III} = 4B\,\Omega_{III}$, `eq:linearizedFinalConstitutive-III`."""
    return 4.0 * B * Omega_III
