r"""Parameters of the closed ring in the units of sec. 7 (`r0 = 1`, `B = 1`, `L = 2 pi`)."""

import math

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._arrays import to_device
from .._validation import check_beta0, check_beta_n, check_Kr_bar
from ..model._ridge import LinearRidge

RING_LENGTH = 2.0 * math.pi


class RingParameters(eqx.Module):
    r"""`Kr_bar` (dimensionless ridge stiffness, `eq:dimensionlessRidgeStiffness`), `beta0`
    (ridge angle of the circular state, in `(0, pi/2)`) and `beta_n` (natural ridge angle).
    The geodesic curvature is $\kappa_g = \cos\beta_0$ (sec. 7).

    Values are array leaves: a new `Kr_bar` does not retrace a jitted solve.  Concrete
    values are range-checked on construction (`ValueError`).
    """

    Kr_bar: Float[Array, ""]
    beta0: Float[Array, ""]
    beta_n: Float[Array, ""]

    def __init__(self, Kr_bar, beta0, beta_n):
        check_Kr_bar(Kr_bar)
        check_beta0(beta0)
        check_beta_n(beta_n)
        self.Kr_bar = to_device(Kr_bar, float)
        self.beta0 = to_device(beta0, float)
        self.beta_n = to_device(beta_n, float)

    @property
    def kappa_g(self):
        return jnp.cos(self.beta0)

    @property
    def ridge(self) -> LinearRidge:
        return LinearRidge(Kr=self.Kr_bar, beta_n=self.beta_n)

    def replace(self, **changes) -> "RingParameters":
        values = dict(Kr_bar=self.Kr_bar, beta0=self.beta0, beta_n=self.beta_n)
        values.update(changes)
        return RingParameters(**values)
