"""Statuses of the batched maps: the map layer of the result family
(`solvers.RESULTS` <- `continuation.RESULTS` <- :class:`RESULTS`, as diffrax's
`RESULTS(optx.RESULTS)`), one status per grid point (and per `n`, family), one message
per status.

A point whose solve failed carries its status and `NaN` in the value arrays: never a
plausible number.  The kernels compute :class:`RESULTS` items; the arrays they return,
the NPZ files and the map tiles hold each status as its stored integer
(:func:`to_code`, :data:`NAMES`), which does not depend on the members of the parent
layers, so that stored tiles keep their meaning.
"""

import jax
import jax.numpy as jnp
import numpy as np

from ..continuation import _branch as continuation_results


class RESULTS(continuation_results.RESULTS):
    """Why a map point has its value (or `NaN`).  Inherited from the continuation layer
    (`continuation.RESULTS`) and used by the window map where the branch stopped
    before its fold: `p_bound`, `step_too_small`, `stop_condition` (for the ring: `beta`
    at the model's edge or `|mu|` past `MU_STOP`, discretisation too coarse), and
    `nonfinite` (also a non-finite test function or root of the numeric map)."""

    solved = "solved: the value is a converged root / located fold"
    no_bracket = ("no sign change of the mode test function within beta_n_bounds (no threshold "
                  "of this family there, or an even number of roots in one scan cell)")
    padding = "padding point (not part of the grid; never in a returned map)"
    threshold_failed = ("the ridge threshold n = 2 was not found (see its numeric status), so no "
                        "branch was switched")
    switch_failed = "Newton did not converge at the first point of the ridge branch"
    fell_back = ("the switched point lies on the circle: Newton fell back onto the circular "
                 "branch")
    no_fold = "no fold of the ridge branch within the step budget (num_points)"
    fold_not_located = ("a fold was bracketed but the bordered solve along the branch did not "
                        "converge")
    supercritical = ("supercritical: the fold curve reached the degenerate point before this grid "
                     "point (the fold met the branch point), so the ridge bifurcation n = 2 has no "
                     "fold and no bistability window here (a normal outcome)")
    fold_not_converged = ("Newton on the fold system did not converge from the fold curve's "
                          "predictor (the fold curve continued past this grid point)")


#: the stored integer of each status is its index here (NPZ, JSON, map tiles)
NAMES = ("solved", "no_bracket", "not_converged", "nonfinite", "padding", "threshold_failed",
         "switch_failed", "fell_back", "no_fold", "step_too_small", "stop_condition", "p_bound",
         "fold_not_located", "supercritical", "fold_not_converged")

# stored integer of each member of RESULTS (-1: a member that no map stores)
_CODE_OF_VALUE = np.full(len(RESULTS), -1, np.int32)
for _code, _name in enumerate(NAMES):
    _CODE_OF_VALUE[getattr(RESULTS, _name)._value] = _code
del _code, _name


def to_code(result):
    """The stored integer of a :class:`RESULTS` item (`int32` array under a trace, else
    a Python `int`)."""
    value = result._value
    if isinstance(value, jax.core.Tracer):
        return jnp.asarray(_CODE_OF_VALUE)[value]
    return int(_CODE_OF_VALUE[int(value)])


def from_code(code) -> RESULTS:
    """The :class:`RESULTS` item of a stored integer.

    **Raises:** `ValueError` for an integer that is not a stored status.
    """
    code = int(code)
    if not 0 <= code < len(NAMES):
        raise ValueError(f"status code must be an integer in [0, {len(NAMES) - 1}], got {code}.")
    return getattr(RESULTS, NAMES[code])


def status_name(code) -> str:
    """The name of a stored integer (e.g. `"solved"`)."""
    return NAMES[int(code)]


def status_message(code) -> str:
    """The message of a stored integer."""
    return RESULTS[from_code(code)]


def count_statuses(codes) -> dict:
    """`{name: count}` of the codes present in `codes` (any shape)."""
    codes = np.asarray(codes).ravel()
    return {NAMES[c]: int(np.sum(codes == c)) for c in np.unique(codes)}
