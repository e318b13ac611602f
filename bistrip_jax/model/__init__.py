"""Model layer: single strip (sec. 2), bistrip (sec. 3), nearly circular law (sec. 3.7)."""

from ._bistrip import (
    AveragedModuli,
    BistripStress,
    averaged_moduli,
    constitutive_law,
    flap_frame,
    flap_strains,
    omega_II_from_beta,
    sigma,
)
from ._nearly_circular import (
    M_II_nearly_circular,
    M_III_nearly_circular,
    lambda_plus_nearly_circular,
)
from ._ridge import AbstractRidgeLaw, LinearRidge, linear_ridge_moment
from ._strip import (
    developability_multiplier,
    gauss_constraint,
    geodesic_constraint,
    plate_energy_density,
    sadowsky_energy_density,
    strip_moments,
)
