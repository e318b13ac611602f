"""Fitting model parameters to measurements (``DESIGN.md``, sec. 6.2).

- :mod:`bistrip_jax.fitting.pinch_fit`: the ridge stiffness `Kr_hat` from pinch-test
  angles with unknown loads.
"""

from .pinch_fit import PinchFit, fit_pinch, kr_bar_from_kr_hat, pinch_fit_objective

__all__ = ["PinchFit", "fit_pinch", "kr_bar_from_kr_hat", "pinch_fit_objective"]
