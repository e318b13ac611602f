"""Circular ring: beta0, r0, prestress, the 17-component circular state (sec. 4)."""

from ._ring import (
    beta0_from_gamma,
    circular_state,
    curvature_class,
    gamma_from_beta0,
    is_overcurved,
    kappa_g_of,
    lambda_plus_circular,
    prestress_moment,
    r0_from_gamma,
    ridge_moment_circular,
    transition_beta_n,
)
from ._params import RING_LENGTH, RingParameters
