r"""Branch switching at a located branch point.

From a branch point `x_bp = (u_bp, p_bp)` and a right null vector `v` of `F_u`
(`SpecialPoint.right_null_vectors[:, k]`), the direction `d = (v, 0)` lies in the null
space of `J = [F_u F_p]` (as does the old tangent). `d` is made `W`-orthogonal to the old
branch's tangent (when given) and unit. The first point of the new branch solves, by
the step's corrector in start mode (Newton's steps),

    F(x) = 0,    d^T W (x - (x_bp + amplitude d)) = 0,

i.e. the pseudo-arclength corrector on the hyperplane at distance `amplitude` from the
branch point, normal to `d`. We do not fix `p = p_bp` instead: at a pitchfork the only
solution at `p = p_bp` is the branch point itself (`x**3 = 0`), so Newton at fixed `p`
falls back onto the old branch. Continuation then starts from that point with the
tangent oriented along `sign(amplitude) d`.
"""

import jax.numpy as jnp
import numpy as np

from ._branch import Branch
from ._problem import ContinuationProblem, host_wdot, host_wnorm
from ._algorithm import PseudoArclength
from ._pseudo_arclength import continue_branch


def switch_branch(
    problem: ContinuationProblem,
    u_bp,
    p_bp,
    null_vector,
    algorithm: PseudoArclength,
    amplitude: float,
    tangent_old=None,
    p_bounds=None,
    callback=None,
    max_points: int | None = None,
    ds0=None,
) -> Branch:
    """Start a new branch at a branch point along a null vector, and continue it.

    **Arguments:**

    - `problem`, `algorithm`: as for `continue_branch`.
    - `u_bp`, `p_bp`: the located branch point (`SpecialPoint.u`, `.p`).
    - `null_vector`: shape `(N,)` (a right null vector of `F_u`, `d = (v, 0)`) or
      `(N + 1,)` (a direction in `(u, p)`).
    - `amplitude`: signed distance (weighted norm) from the branch point to the first
      point; its sign picks the side. A few times the expected Newton basin is right;
      too small and Newton may converge back to the old branch (then the result is
      reported by the returned branch, and the first point lies near `(u_bp, p_bp)`).
    - `tangent_old`: optional tangent of the old branch at the branch point
      (`SpecialPoint.tangent`); `d` is made orthogonal to it.
    - `p_bounds`, `callback`, `max_points`, `ds0`: as for `continue_branch` (`ds0`: the
      first step after the switched point; `None`: `algorithm.steps.ds`).

    **Returns:** the new `Branch` (its first point is the switched point). If the first
    Newton fails, an empty branch with `result = RESULTS.initial_point_failed`. Check that
    the first point is off the old branch (e.g. its distance to `(u_bp, p_bp)` is about
    `|amplitude|`).

    **Raises:** `ValueError` for wrong shapes or a zero direction.
    """
    # host arithmetic in NumPy (op by op in JAX, each operation is a small program that a
    # new process loads)
    u_bp = np.asarray(u_bp, dtype=np.float64)
    p_bp = np.asarray(p_bp, dtype=np.float64)
    n = u_bp.shape[0]
    v = np.asarray(null_vector, dtype=np.float64)
    if v.shape == (n,):
        d = np.concatenate([v, np.zeros(1)])
    elif v.shape == (n + 1,):
        d = v
    else:
        raise ValueError(
            f"null_vector must have shape (N,) = ({n},) or (N + 1,) = ({n + 1},), got {v.shape}."
        )
    w = np.asarray(algorithm.weights_for(n + 1, jnp.float64))
    if tangent_old is not None:
        to = np.asarray(tangent_old, dtype=np.float64)
        if to.shape != (n + 1,):
            raise ValueError(f"tangent_old must have shape ({n + 1},), got {to.shape}.")
        d = d - host_wdot(w, d, to) / host_wdot(w, to, to) * to
    nd = host_wnorm(w, d)
    if not np.isfinite(nd) or nd == 0:
        raise ValueError(
            "the switching direction is zero (null_vector parallel to tangent_old, or zero)."
        )
    d = d / nd
    xg = np.concatenate([u_bp, p_bp[None]]) + amplitude * d
    # The start corrector of `continue_branch` with `tangent0` solves on the hyperplane
    # through `xg` normal to `W tangent0`: exactly the switching system above.
    t0 = d if amplitude >= 0 else -d
    return continue_branch(
        problem,
        xg[:-1],
        xg[-1],
        algorithm,
        direction=1,
        p_bounds=p_bounds,
        tangent0=t0,
        callback=callback,
        max_points=max_points,
        ds0=ds0,
    )
