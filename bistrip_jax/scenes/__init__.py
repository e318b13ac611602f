"""Scenes: a physical set-up plus the cheapest accurate model for it (``DESIGN.md``).

- :mod:`bistrip_jax.scenes.pinch`: the pinch test of sec. 6.2 (two planar elastica flaps
  joined by the elastic ridge hinge).
"""

from .pinch import (
    PinchShooting,
    PinchSolution,
    pinch_curve,
    pinch_linear_response,
    pinch_outputs,
    pinch_shape,
    solve_pinch,
)

__all__ = [
    "PinchShooting",
    "PinchSolution",
    "pinch_curve",
    "pinch_linear_response",
    "pinch_outputs",
    "pinch_shape",
    "solve_pinch",
]
