"""Generic continuation of `F(u, p, args) = 0` (physics-free).

`continuation/` sees a residual, not strips, and is tested on `x**3 - p*x`.
Pseudo-arclength with a weighted norm on top of `optimistix.Newton`, adaptive steps,
clean stops (`STOP`), fold and branch-point detection and location (singular values,
null vectors, null-space dimension), branch switching, and a fixed-shape `lax.scan`
variant for `jax.vmap`. Forward-mode autodiff only.
"""

from .branch import STOP, Branch, SpecialPoint, count_sign_changes
from .problem import ContinuationProblem
from .pseudo_arclength import PseudoArclength, continue_branch, continue_branch_fixed
from .special_points import FoldPoint, find_special_points, first_fold
from .switching import switch_branch

__all__ = [
    "STOP",
    "Branch",
    "ContinuationProblem",
    "FoldPoint",
    "PseudoArclength",
    "SpecialPoint",
    "continue_branch",
    "continue_branch_fixed",
    "count_sign_changes",
    "find_special_points",
    "first_fold",
    "switch_branch",
]
