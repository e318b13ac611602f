r"""The circular bistrip and its prestress, sec. 4.

Dimensional forms take `B` (flap bending modulus) and `r0` (ring radius) as keywords
defaulting to the units of sec. 7 (`r0 = 1`, `B = 1`), where the ridge stiffness is
$K_r = \overline{K}_r B / r_0^2$ (`eq:dimensionlessRidgeStiffness`).
"""

import math

import jax.numpy as jnp

from .._validation import check_beta0, check_beta_n, check_gamma, check_Kr_bar
from ..model import state as st


def beta0_from_gamma(gamma):
    r"""$\beta_0 = \cos^{-1}(1 - \gamma/2\pi)$, `eq:planar-beta0`.

    **Arguments:** `gamma`: angle of the removed sector, in `(0, 2 pi)`.

    **Raises:** `ValueError` for `gamma` outside `(0, 2 pi)` (concrete input only).
    """
    check_gamma(gamma)
    return jnp.arccos(1.0 - jnp.asarray(gamma) / (2.0 * math.pi))


def gamma_from_beta0(beta0):
    r"""Inverse of :func:`beta0_from_gamma`: $\gamma = 2\pi(1 - \cos\beta_0)$."""
    check_beta0(beta0)
    return 2.0 * math.pi * (1.0 - jnp.cos(beta0))


def r0_from_gamma(gamma, rho=1.0):
    r"""$r_0 = (1 - \gamma/2\pi)\,\rho$, `eq:planar-r0` ($\rho = 1/\kappa_g$ is the mean
    radius of the cut annulus, `eq:kappag-from-rho`)."""
    check_gamma(gamma)
    return (1.0 - jnp.asarray(gamma) / (2.0 * math.pi)) * rho


def kappa_g_of(beta0, r0=1.0):
    r"""$\kappa_g = \cos\beta_0 / r_0$ (`eq:kappaG-OmegaII` with $\Omega_{II} = 1/r_0$)."""
    return jnp.cos(beta0) / r0


def ridge_moment_circular(Kr_bar, beta0, beta_n, B=1.0, r0=1.0):
    r"""$Q_0 = Q_r(2\beta_0) = K_r(2\beta_0 - 2\beta_n)$, `eq:Q0notation`."""
    return Kr_bar * B / r0**2 * (2.0 * beta0 - 2.0 * beta_n)


def prestress_moment(Kr_bar, beta0, beta_n, B=1.0, r0=1.0):
    r"""Bending prestress $M_{II}^0 = \frac{2B}{r_0}\left(1 + \frac{Q_0 r_0^2}{B\tan\beta_0}
    \right)$, `eq:momentPreStress-Explicit`; $M^0 = M_{II}^0 e_z$, $N^0 = 0$
    (`eq:prestress`).  Positive: overcurved; negative: undercurved
    (`eq:under-vs-over-curved`)."""
    Q0 = ridge_moment_circular(Kr_bar, beta0, beta_n, B, r0)
    return 2.0 * B / r0 * (1.0 + Q0 * r0**2 / (B * jnp.tan(beta0)))


def is_overcurved(Kr_bar, beta0, beta_n):
    """`True` where $M_{II}^0 > 0$ (overcurved), `eq:under-vs-over-curved`."""
    return prestress_moment(Kr_bar, beta0, beta_n) > 0


def curvature_class(Kr_bar, beta0, beta_n) -> str:
    """'overcurved', 'undercurved' or 'neutral' for one concrete point."""
    m = float(prestress_moment(Kr_bar, beta0, beta_n))
    return "overcurved" if m > 0 else ("undercurved" if m < 0 else "neutral")


def transition_beta_n(Kr_bar, beta0):
    r"""$\beta_n$ at which $M_{II}^0 = 0$ (over/undercurved transition, sec. 7):
    $Q_0 = -B\tan\beta_0/r_0^2$, i.e. $\beta_n = \beta_0 + \tan\beta_0 / (2\overline{K}_r)$.
    """
    check_Kr_bar(Kr_bar)
    check_beta0(beta0)
    return beta0 + jnp.tan(beta0) / (2.0 * Kr_bar)


def lambda_plus_circular(Kr_bar, beta0, beta_n):
    r"""$\Lambda_+^0 = \kappa_g + Q_0 / \sin\beta_0$ in units `r0 = B = 1`: the ridge balance
    `eq:ridgeEquilibriumInCoordinates` with $\Delta_{III} = 0$,
    $\Delta_I = \sin\beta_0(\cos\beta_0 - \Lambda_+)$ (exact on the circle, where
    $b_1^+ = 1$, $b_1^- = 0$)."""
    return jnp.cos(beta0) + ridge_moment_circular(Kr_bar, beta0, beta_n) / jnp.sin(beta0)


def circular_state(s, Kr_bar, beta0, beta_n):
    r"""The circular solution $\mathcal{X}_0(s)$, all 17 components, sec. 4 in the
    normalisation of sec. 7: `r0 = 1`, `B = 1`, $R(0) = 0$, $D_{III}(0) = e_x$,
    $D_{II}(0) = e_y$.

    The ring lies in the $(x, z)$ plane with normal $D_{II} = e_y$ and centre $(0, 0, -1)$:
    $R = (\sin s, 0, \cos s - 1)$, $D_{III} = (\cos s, 0, -\sin s)$, $D_I = D_{II}\times
    D_{III}$ points to the centre (`eq:planar-material-frame`), $\Omega = e_y$,
    $N = 0$, $\beta = \beta_0$, $\beta' = \Omega_{III} = \Lambda_- = 0$ and
    $\Lambda_+ = $ :func:`lambda_plus_circular`.

    **Arguments:** `s`: arc length(s), any shape; `Kr_bar`, `beta0`, `beta_n`: scalars.

    **Returns:** `(*s.shape, 17)`.
    """
    check_Kr_bar(Kr_bar)
    check_beta0(beta0)
    check_beta_n(beta_n)
    s = jnp.asarray(s, dtype=float)
    zero, one = jnp.zeros_like(s), jnp.ones_like(s)
    R = jnp.stack([jnp.sin(s), zero, jnp.cos(s) - 1.0], axis=-1)
    D_III = jnp.stack([jnp.cos(s), zero, -jnp.sin(s)], axis=-1)
    D_II = jnp.stack([zero, one, zero], axis=-1)
    N = jnp.zeros_like(R)
    Lp = lambda_plus_circular(Kr_bar, beta0, beta_n)
    return st.pack(R, D_III, D_II, N, beta0 * one, zero, zero, Lp * one, zero)
