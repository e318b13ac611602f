"""Fitting model parameters to measurements (``DESIGN.md``, sec. 6.2).

- :mod:`bistrip_jax.fitting._pinch_fit`: the ridge stiffness `Kr_hat` from pinch-test
  angles with unknown loads.
- :mod:`bistrip_jax.fitting._ring_fit`: `Kr_bar` from observed ridge buckling onsets of the
  ring (thresholds from the exact Jacobian of the full ODE).
- :mod:`bistrip_jax.fitting._ring_branch_fit`: `Kr_bar` (and `beta0`) from `I_r` on the
  ridge branch, through the shooting solver.
- :mod:`bistrip_jax.fitting._fold_fit`: `Kr_bar` (and a common offset of `beta0`) from
  observed snap-back points of rings: the folds of the ridge branch (the shooting BVP
  `eq:auto-BVP` with the fold condition, sec. 7; the folds of fig. `PhaseDiagram`),
  derivatives by the implicit function theorem.
"""

from ._fold_fit import FoldFit, fit_folds, fold_fit_curve, fold_points
from ._pinch_fit import PinchFit, fit_pinch, kr_bar_from_kr_hat, pinch_fit_objective
from ._ring_branch_fit import BranchFit, fit_branch, ridge_branch_points
from ._ring_fit import (
    OnsetFit,
    fit_onset,
    onset_fit_objective,
    onset_test_function,
    onset_threshold,
    ridge_onset,
)

__all__ = [
    "PinchFit", "fit_pinch", "kr_bar_from_kr_hat", "pinch_fit_objective",
    "OnsetFit", "fit_onset", "onset_fit_objective", "onset_test_function", "onset_threshold",
    "ridge_onset", "BranchFit", "fit_branch", "ridge_branch_points",
    "FoldFit", "fit_folds", "fold_fit_curve", "fold_points",
]
