"""Status codes of the batched maps: one integer per grid point (and per `n`, family),
one message per code.

A point whose solve failed carries its code and `NaN` in the value arrays: never a
plausible number.  The codes are plain integers so that they live in NPZ files and in
JAX arrays alike.
"""

import numpy as np

SOLVED = 0
NO_BRACKET = 1
NOT_CONVERGED = 2
NONFINITE = 3
PADDING = 4
THRESHOLD_FAILED = 5
SWITCH_FAILED = 6
FELL_BACK = 7
NO_FOLD = 8
STEP_TOO_SMALL = 9
STOP_CONDITION = 10
P_BOUND = 11
FOLD_NOT_LOCATED = 12

#: name and message of each code (index = code)
STATUS = (
    ("solved", "solved: the value is a converged root / located fold"),
    ("no_bracket", "no sign change of the mode test function within beta_n_bounds (no "
                   "threshold of this family there, or an even number of roots in one scan cell)"),
    ("not_converged", "the root finder did not converge within max_steps"),
    ("nonfinite", "a non-finite value appeared (test function or root)"),
    ("padding", "padding point (not part of the grid; never in a returned map)"),
    ("threshold_failed", "the ridge threshold n = 2 was not found (see its numeric status), "
                         "so no branch was switched"),
    ("switch_failed", "Newton did not converge at the first point of the ridge branch"),
    ("fell_back", "the switched point lies on the circle: Newton fell back onto the "
                  "circular branch"),
    ("no_fold", "no fold of the ridge branch within the step budget (num_points)"),
    ("step_too_small", "the branch stopped before its fold: the corrector failed down to ds_min"),
    ("stop_condition", "the branch stopped before its fold: beta reached the model's edge or "
                       "|mu| grew past MU_STOP (discretisation too coarse)"),
    ("p_bound", "the branch reached a bound of beta_n before its fold"),
    ("fold_not_located", "a fold was bracketed but the bordered solve along the branch did not "
                         "converge"),
)

NAMES = tuple(name for name, _ in STATUS)
MESSAGES = {name: msg for name, msg in STATUS}


def status_name(code) -> str:
    return NAMES[int(code)]


def count_statuses(codes) -> dict:
    """`{name: count}` of the codes present in `codes` (any shape)."""
    codes = np.asarray(codes).ravel()
    return {NAMES[c]: int(np.sum(codes == c)) for c in np.unique(codes)}
