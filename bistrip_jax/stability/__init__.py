"""Stability of equilibria: the circle's Fourier modes from the exact Jacobian, and the
second variation of the discrete energy at equilibria of the ring."""

from ._circle_modes import (
    corotating_jacobian,
    corotating_jacobians,
    mode_family,
    mode_test_function,
    numeric_threshold,
    numeric_thresholds,
)
from ._energy import EnergyGrid, circle_unknowns, closure, discrete_energy
from ._equilibrium import (
    BranchStability,
    PointStability,
    branch_points_stability,
    branch_stability,
    circle_spectrum,
    circle_stable_interval,
    discrete_ridge_branch,
    point_stability,
    sample_state,
)
from ._kkt import SecondVariation, kkt_residual, second_variation
