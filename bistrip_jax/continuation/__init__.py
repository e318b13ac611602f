"""Generic continuation of `F(u, p, args) = 0` (physics-free).

`continuation/` sees a residual, not strips, and is tested on `x**3 - p*x`.
Pseudo-arclength with a weighted norm, its correctors (Newton, chord, Broyden; objects)
each one optimistix root find that ends with the Jacobian at its root
(`solvers._chord_or_newton.ChordOrNewton`), Broyden's method as an optimistix root
finder, a tangent or quadratic predictor, adaptive steps, clean stops (`RESULTS`), fold and branch-point
detection and location (singular values, null vectors, null-space dimension), branch
switching, and a fixed-shape `lax.scan` variant for `jax.vmap`. Forward-mode autodiff only.

Modules, each importing only those before it: `jacobian` (how `[F_u F_p]` is held and
solved with: dense, or the blocks of a multiple-shooting layout, `O(M)`), `problem` (the
residual and the algebra on `x = (u, p)`), `broyden`, `correctors`, `algorithm` (`PseudoArclength` and its settings), `branch`
(results), `step` (the jitted step), `special_points`, `pseudo_arclength` (the drivers),
`switching`.
"""

from ._algorithm import Detection, NewtonSettings, PseudoArclength, StepControl
from ._branch import RESULTS, Branch, SpecialPoint, count_sign_changes, fold_mask
from ._broyden import Broyden
from ._correctors import AbstractCorrector, BroydenCorrector, ChordCorrector, Correction, NewtonCorrector
from ._jacobian import BlockJacobian, DenseJacobian
from ._problem import ContinuationProblem
from ._pseudo_arclength import continue_branch, continue_branch_fixed
from ._step import jacobian_at
from ._special_points import FoldPoint, find_special_points, first_fold, locate_fold
from ._switching import switch_branch

__all__ = [
    "RESULTS",
    "AbstractCorrector",
    "BlockJacobian",
    "Branch",
    "Broyden",
    "BroydenCorrector",
    "ChordCorrector",
    "ContinuationProblem",
    "Correction",
    "DenseJacobian",
    "Detection",
    "FoldPoint",
    "NewtonCorrector",
    "NewtonSettings",
    "PseudoArclength",
    "SpecialPoint",
    "StepControl",
    "continue_branch",
    "continue_branch_fixed",
    "count_sign_changes",
    "find_special_points",
    "first_fold",
    "fold_mask",
    "jacobian_at",
    "locate_fold",
    "switch_branch",
]
