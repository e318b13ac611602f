"""Stability of equilibria: the circle's Fourier modes from the exact Jacobian."""

from .circle_modes import (
    corotating_jacobian,
    mode_family,
    mode_test_function,
    numeric_threshold,
    numeric_thresholds,
)
from .equilibrium import branch_stability, circle_spectrum, circle_stable_interval, point_stability, sample_state
