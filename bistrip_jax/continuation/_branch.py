"""Results of a continuation: the `RESULTS` layer of the result family, `SpecialPoint`
and `Branch`.

Nothing here knows about strips: a branch is a curve of zeros of a residual
`F(u, p, args)` with `u` in `R^N` and a scalar parameter `p`.
"""

from typing import Any

import equinox as eqx
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PyTree

from ..solvers import _results as solver_results


class RESULTS(solver_results.RESULTS):
    """Why a branch ended: the continuation layer of the result family
    (`solvers.RESULTS` <- this <- `maps.RESULTS`), one message per reason.

    `successful` is the status of a regular accepted point of a branch that has not
    stopped; every other member is a reason to stop (`nonfinite`: a non-finite residual
    or tangent at the start point).
    """

    max_points = "the maximum number of points was reached"
    p_bound = "the parameter reached a bound of p_bounds (the last point lies on it)"
    step_too_small = (
        "the corrector failed at every step size down to ds_min (Newton did not "
        "converge, the residual was not small or not finite, or the step turned the "
        "tangent too far)"
    )
    stop_condition = "the user-supplied stop_condition returned True at the last point"
    initial_point_failed = "Newton did not converge from (u0, p0): no branch was started"


class SpecialPoint(eqx.Module):
    """A fold or branch point located on a branch (host-side NumPy values).

    **Fields:**

    - `kind`: `'fold'` or `'branch_point'`.
    - `index`: the located point lies on the branch between points `index` and
      `index + 1` (for a branch point found by a `sigma_min` dip, between
      `index` and `index + 2`).
    - `u`, `p`: the located point, shape `(N,)` and scalar.
    - `located`: whether the augmented solve (fold) or the minimisation (branch point)
      converged with a small residual. When false, `u, p` is the best guess.
    - `detected_by`: `'tangent_p'` (sign change of dp/ds), `'det_sign'` (sign change of
      the bordered determinant) or `'sigma_min'` (local minimum of the smallest
      singular value of `[F_u F_p]`).
    - `test_values`: the test function at the two bracketing points and at the located
      point: `(t_p[index], t_p[index+1], 0)` for folds, `(sigma, sigma, sigma_located)`
      for branch points.
    - `singular_values`: singular values of `F_u` at the located point, descending,
      shape `(N,)`. On the block route (`BlockJacobian`, which forms no dense matrix) a
      fold's are empty (its `null_dim` is 1 and its null vectors come from the tangent and
      one transposed structured solve) and a branch point's are the two smallest singular
      values of `[[J], [(W t)^T]] W^{-1/2}` over its largest (inverse iteration).
    - `null_dim`: number of singular values of `F_u` below
      `algorithm.null_rtol * scale`, where `scale` is the largest singular value of
      `F_u` at the two bracketing points and the located point: 1 at a fold or a simple
      branch point, 2 at a double (e.g. O(2)-symmetric) branch point.
    - `right_null_vectors`, `left_null_vectors`: shape `(N, max(null_dim, 1))`, the
      right (`F_u v = 0`) and left (`F_u^T w = 0`) singular vectors of the smallest
      singular values of `F_u`. Their signs are arbitrary.
    - `tangent`: the tangent `(du/ds, dp/ds)` of the continued branch at the located
      point, shape `(N + 1,)`, unit in the weighted norm. Pass it to `switch_branch` as
      `tangent_old` to orthogonalise the switching direction.
    """

    kind: str
    index: int
    u: Any
    p: Any
    located: bool
    detected_by: str
    test_values: Any
    singular_values: Any
    null_dim: int
    right_null_vectors: Any
    left_null_vectors: Any
    tangent: Any


class Branch(eqx.Module):
    """A branch of solutions of `F(u, p, args) = 0`.

    From `continue_branch` the arrays are NumPy and hold only accepted points (`valid`
    is all true). From `continue_branch_fixed` they are JAX arrays of fixed length
    `num_points`; after a stop, the remaining rows repeat the last valid point
    (`valid` false) and `status` holds the stop reason.

    **Fields:**

    - `u`: shape `(points, N)`; `p`: shape `(points,)`.
    - `tangents`: shape `(points, N + 1)`, unit tangents in the weighted norm,
      oriented consistently along the branch.
    - `ds`: the arclength step that produced each point (0 for the start point).
    - `newton_steps`, `residual_norm`: corrector steps and the max-norm of `F` at
      each point (checked by us, not inferred from Newton's termination test).
    - `sigma_min`: smallest singular value of `[F_u F_p] W^{-1/2}` at each point
      (0 at a branch point, positive at folds and regular points). NaN when branch
      point detection is off.
    - `det_sign`: sign of the determinant of the bordered Jacobian
      `[[F_u, F_p], [t^T W]]` (LU, sign only), in `{-1, 0, 1}`.
    - `valid`: whether the row is an accepted point.
    - `status`: `RESULTS` per point (`successful`, or the stop reason from the point where
      the branch stopped on).
    - `result`: `RESULTS` for the whole branch (`message`: its text).
    - `special_points`: tuple of `SpecialPoint` (empty from `continue_branch_fixed`:
      use `first_fold` there).
    - `last_jacobian`: `[F_u F_p]` at the last point, in the form of the problem's
      linear-algebra route (device arrays), from `continue_branch`; `None` from
      `continue_branch_fixed` and where no point was accepted.  A branch continued in
      pieces hands it to the next piece's start solve (`continue_branch(jacobian0=...)`).
    """

    u: Float[Array, "points N"]
    p: Float[Array, " points"]
    tangents: Float[Array, "points N1"]
    ds: Float[Array, " points"]
    newton_steps: Int[Array, " points"]
    residual_norm: Float[Array, " points"]
    sigma_min: Float[Array, " points"]
    det_sign: Float[Array, " points"]
    valid: Bool[Array, " points"]
    status: RESULTS
    result: RESULTS
    special_points: tuple = ()
    last_jacobian: PyTree = None

    @property
    def message(self) -> str:
        """The text of `result` (host-side; vectorised over a vmapped batch)."""
        return RESULTS[self.result]

    @property
    def num_points(self) -> int:
        """Number of accepted points (host-side)."""
        return int(np.sum(np.asarray(self.valid)))

    def folds(self) -> tuple:
        """The special points of kind `'fold'`."""
        return tuple(s for s in self.special_points if s.kind == "fold")

    def branch_points(self) -> tuple:
        """The special points of kind `'branch_point'`."""
        return tuple(s for s in self.special_points if s.kind == "branch_point")


def branch_from_rows(x, tangents, ds, newton_steps, residual_norm, sigma_min, det_sign, valid,
                     status, result) -> Branch:
    """The `Branch` of stacked step rows (`x = (u, p)` per row, shape `(points, N + 1)`):
    the one construction of both drivers (NumPy or JAX arrays alike)."""
    return Branch(
        u=x[:, :-1],
        p=x[:, -1],
        tangents=tangents,
        ds=ds,
        newton_steps=newton_steps,
        residual_norm=residual_norm,
        sigma_min=sigma_min,
        det_sign=det_sign,
        valid=valid,
        status=status,
        result=result,
    )


def fold_mask(tangent_p, valid):
    """Where a fold lies between rows `i` and `i + 1`: both valid and `dp/ds` changes
    sign (NumPy or JAX arrays; shape `(points - 1,)`)."""
    return valid[:-1] & valid[1:] & (tangent_p[:-1] * tangent_p[1:] < 0)


def count_sign_changes(values, valid=None) -> int:
    """Count strict sign changes along a sequence (zeros are skipped, not counted).

    Stability-independent helper: apply it to `branch.tangents[:, -1]` (folds),
    `branch.det_sign`, or an eigenvalue of the caller's choosing.

    **Arguments:** `values`: shape `(points,)`; `valid`: optional mask of the same
    shape (rows with `False` are ignored).

    **Returns:** the number of indices where the sign of consecutive nonzero,
    finite values differs.
    """
    v = np.asarray(values, dtype=float).ravel()
    if valid is not None:
        v = v[np.asarray(valid, dtype=bool).ravel()]
    s = np.sign(v[np.isfinite(v)])
    s = s[s != 0]
    return int(np.sum(s[1:] != s[:-1]))
