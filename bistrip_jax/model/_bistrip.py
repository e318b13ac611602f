r"""The bistrip as an equivalent rod, sec. 3.

Unknowns of the equivalent rod at one point: the half ridge angle $\beta$, its derivative
$\beta'$, the strains $\Omega_{II}, \Omega_{III}$ of the bisecting frame ($\Omega_I = 0$,
`eq:OmegaICancels`) and the multipliers $\Lambda_\pm$ (`eq:LambdaGPlusMinus`).  All
functions are pure, elementwise in these scalars, and broadcast.

Where the paper's formulas divide by $\sigma = \Omega_{II}\sin\beta$ (`eq:sigma`), these
functions divide too: at $\sigma = 0$ ($\beta = 0$, the edge of the model's domain,
sec. 4.2) they return inf/NaN.  The ODE right-hand side (`solvers/`) checks $\sigma$
before it gets there; callers of these model functions must keep $\beta \neq 0$.
"""

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


class AveragedModuli(NamedTuple):
    """The four averaged moduli $b_1^\\pm, b_3^\\pm$ of `eq:AveragedModuli`."""

    b1p: Array
    b1m: Array
    b3p: Array
    b3m: Array


class BistripStress(NamedTuple):
    """Total moment $M$ and half-difference $\\Delta$ in the bisecting frame, each with the
    components $(I, II, III)$ on the last axis (`eq:effectiveConstitutiveLaw`)."""

    M: Array
    Delta: Array


def omega_II_from_beta(beta, kappa_g) -> Float[Array, "..."]:
    r"""$\Omega_{II} = \kappa_g / \cos\beta$, from the geodesic constraint
    `eq:kappaG-OmegaII`."""
    return kappa_g / jnp.cos(beta)


def sigma(Omega_II, beta) -> Float[Array, "..."]:
    r"""$\sigma = \Omega_{II}\sin\beta$, `eq:sigma` ($= \epsilon\,\omega_1^{(\epsilon)}$)."""
    return Omega_II * jnp.sin(beta)


def flap_strains(beta, beta_p, Omega_II, Omega_III, epsilon) -> Float[Array, "... 3"]:
    r"""Strains $(\omega_1, \omega_2, \omega_3)$ of flap $\epsilon = \pm 1$ in its own
    material frame, `eq:MaterialAndBisectingFrame` with $\Omega_I = 0$
    (`eq:MaterialAndBisectingFrame2`): $\omega_1 = \epsilon\sigma$,
    $\omega_2 = \Omega_{II}\cos\beta$, $\omega_3 = \Omega_{III} + \epsilon\beta'$."""
    w1 = epsilon * sigma(Omega_II, beta)
    w2 = Omega_II * jnp.cos(beta)
    w3 = Omega_III + epsilon * beta_p
    w1, w2, w3 = jnp.broadcast_arrays(w1, w2, w3)
    return jnp.stack([w1, w2, w3], axis=-1)


def flap_frame(D, beta, epsilon) -> Float[Array, "... 3 3"]:
    r"""Material frame $(d_1, d_2, d_3)^{(\epsilon)}$ of flap $\epsilon$ from the bisecting
    frame, `eq:RotationBisectingFrame`.

    **Arguments:** `D`: `(..., 3, 3)`, rows $D_I, D_{II}, D_{III}$ (any common basis);
    `beta`: `(...)`; `epsilon`: `+1` (outer flap) or `-1` (inner flap).

    **Returns:** `(..., 3, 3)`, rows $d_1, d_2, d_3$ in the same basis.
    """
    D = jnp.asarray(D)
    c, s = jnp.cos(beta)[..., None], jnp.sin(beta)[..., None]
    d1 = D[..., 0, :] * c + epsilon * D[..., 1, :] * s
    d2 = -epsilon * D[..., 0, :] * s + D[..., 1, :] * c
    return jnp.stack([d1, d2, D[..., 2, :]], axis=-2)


def averaged_moduli(beta, beta_p, Omega_II, Omega_III) -> AveragedModuli:
    r"""$b_1^\pm, b_3^\pm$ in closed form, `eq:explicitAverageModuli`."""
    sg2 = sigma(Omega_II, beta) ** 2
    w, b = Omega_III, beta_p
    b1p = 1.0 - (w**4 + 6.0 * w**2 * b**2 + b**4) / sg2**2
    b1m = -4.0 * (w**3 * b + w * b**3) / sg2**2
    b3p = 1.0 + (w**2 + b**2) / sg2
    b3m = 2.0 * w * b / sg2
    return AveragedModuli(*jnp.broadcast_arrays(b1p, b1m, b3p, b3m))


def constitutive_law(beta, beta_p, Omega_II, Omega_III, Lambda_p, Lambda_m, B=1.0) -> BistripStress:
    r"""Full non-linear constitutive law of the bistrip, `eq:effectiveConstitutiveLaw`,
    completed with $\Delta_{II} = B(\sin^2\beta\,b_1^-\,\Omega_{II} + \cos\beta\,\Lambda_-)$
    (given in the text below that equation).

    **Arguments:** `beta` (rad), `beta_p` $=\beta'$, `Omega_II`, `Omega_III` (1/length),
    `Lambda_p`, `Lambda_m` (multipliers, 1/length), `B` (bending modulus of a flap).
    Any shapes that broadcast together.

    **Returns:** :class:`BistripStress` with `M = (M_I, M_II, M_III)` and
    `Delta = (Delta_I, Delta_II, Delta_III)`, each `(..., 3)`.
    """
    b = averaged_moduli(beta, beta_p, Omega_II, Omega_III)
    sb, cb = jnp.sin(beta), jnp.cos(beta)
    M_I = jnp.sin(2.0 * beta) * b.b1m * Omega_II - 2.0 * sb * Lambda_m
    M_II = 2.0 * sb**2 * b.b1p * Omega_II + 2.0 * cb * Lambda_p
    M_III = 4.0 * b.b3p * Omega_III + 4.0 * b.b3m * beta_p
    D_I = cb * sb * b.b1p * Omega_II - sb * Lambda_p
    D_II = sb**2 * b.b1m * Omega_II + cb * Lambda_m
    D_III = 2.0 * b.b3m * Omega_III + 2.0 * b.b3p * beta_p
    M = jnp.stack(jnp.broadcast_arrays(M_I, M_II, M_III), axis=-1)
    Delta = jnp.stack(jnp.broadcast_arrays(D_I, D_II, D_III), axis=-1)
    return BistripStress(B * M, B * Delta)
