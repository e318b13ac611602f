r"""Constitutive laws of the ridge hinge, `eq:ridgeConstitutiveLaw` (sec. 3.3).

The hinge moment is a function $Q_r(2\beta)$ of the turning angle $2\beta$ at the ridge;
the work it does when $\beta$ grows by $\delta\beta$ is $2\,\delta\beta\,Q_r(2\beta)$, so
the ridge energy per unit length $U_r(\beta)$ obeys $dU_r/d\beta = 2\,Q_r(2\beta)$.

Any law is an :class:`AbstractRidgeLaw`; :class:`LinearRidge` is the paper's
`eq:linearRidgeConstitutiveLaw`.  A non-linear hinge is a new final subclass with its own
``moment`` and ``energy``.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


class AbstractRidgeLaw(eqx.Module):
    """A hinge law: moment $Q_r(2\\beta)$ and energy density $U_r(\\beta)$."""

    @abc.abstractmethod
    def moment(self, turning_angle: ArrayLike) -> Float[Array, "..."]:
        """$Q_r$ at the turning angle $2\\beta$ (radians); moment per unit length."""

    @abc.abstractmethod
    def energy(self, beta: ArrayLike) -> Float[Array, "..."]:
        """Energy per unit length $U_r(\\beta)$ with $dU_r/d\\beta = 2\\,Q_r(2\\beta)$."""


class LinearRidge(AbstractRidgeLaw):
    r"""$Q_r(2\beta) = K_r\,(2\beta - 2\beta_n)$, `eq:linearRidgeConstitutiveLaw`.

    **Arguments:**

    - `Kr`: ridge stiffness (moment per unit length per radian). In the units of sec. 7
      (`r0 = 1`, `B = 1`) it equals `Kr_bar`.
    - `beta_n`: natural half ridge angle, radians.
    """

    Kr: Float[ArrayLike, "..."]
    beta_n: Float[ArrayLike, "..."]

    def moment(self, turning_angle):
        return self.Kr * (turning_angle - 2.0 * self.beta_n)

    def energy(self, beta):
        return 0.5 * self.Kr * (2.0 * beta - 2.0 * self.beta_n) ** 2


def linear_ridge_moment(beta, beta_n, Kr):
    r"""Ridge moment $Q_r(2\beta) = K_r (2\beta - 2\beta_n)$,
    `eq:linearRidgeConstitutiveLaw` (sec. 3.3).

    **Arguments:** `beta`: half ridge angle, radians; `beta_n`: natural half angle, radians;
    `Kr`: ridge stiffness.

    **Returns:** the moment per unit length, broadcast over the arguments.
    """
    return LinearRidge(Kr=Kr, beta_n=beta_n).moment(2.0 * jnp.asarray(beta))
