"""The continuation problem: a residual `F(u, p, args)` and the algebra on `x = (u, p)`.

Only forward-mode autodiff is used (`jax.jacfwd`, `jax.jvp`, `jax.linearize`): the
application's residual goes through `diffrax` with `ForwardMode`, which has no reverse
mode; the block route (module `jacobian`) transposes the linearisation
(`jax.linear_transpose`), which needs only that the linearised map be linear.
"""

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ._jacobian import JACOBIAN_ROUTES, BlockJacobian, DenseJacobian


class ContinuationProblem(eqx.Module):
    """A residual to follow: zeros of `F(u, p, args)` in `(u, p)`.

    **Arguments:**

    - `residual`: `F(u, p, args) -> R^N`, with `u` of shape `(N,)` and `p` a scalar.
      Must be differentiable with `jax.jacfwd` (forward mode only is used).
    - `args`: any PyTree passed through to `residual` (array leaves do not retrace).
    - `stop_condition`: optional `stop(u, p, args) -> bool` evaluated at each accepted
      point; the branch stops (reason `RESULTS.stop_condition`) at the first point where
      it is true, and keeps that point. Use it for the edge of a model's domain.
    - `stop_at_turn`: optional `stop(u, p, args) -> bool` evaluated at each accepted point
      where `dp/ds` changed sign since the previous point (a turning point was passed);
      the branch stops there (reason `RESULTS.stop_condition`) when it is true, keeping the
      point, so the turning point is still bracketed and located. Use it where a branch
      retraces itself beyond a turning point.
    - `linear_algebra`: how `J = [F_u F_p]` is held and solved with: `DenseJacobian()`
      (default, any residual) or `BlockJacobian(num_segments)` (a multiple-shooting
      residual, `O(M)`; module `jacobian`).
    - `residual_size`: optional `N`, the length of `F`, declared by whoever builds a
      residual of known size (the ring's `ring_problem`): the drivers then check the
      square system against it instead of tracing `residual` for its shape (`jax.eval_shape`;
      through a shooting integration, ~0.3 s in every new process for each discretisation).

    **Raises:** `ValueError` for another `linear_algebra`, or a `residual_size` that is
    not a positive integer.
    """

    residual: Callable
    args: PyTree = None
    stop_condition: Callable | None = None
    stop_at_turn: Callable | None = None
    linear_algebra: DenseJacobian | BlockJacobian = eqx.field(default_factory=DenseJacobian)
    residual_size: int | None = eqx.field(default=None, static=True)

    def __check_init__(self):
        if not isinstance(self.linear_algebra, JACOBIAN_ROUTES):
            raise ValueError("linear_algebra must be a DenseJacobian or a BlockJacobian, "
                             f"got {self.linear_algebra!r}.")
        if self.residual_size is not None and not (
                isinstance(self.residual_size, int) and not isinstance(self.residual_size, bool)
                and self.residual_size > 0):
            raise ValueError(f"residual_size must be a positive integer or None, got {self.residual_size!r}.")

    def F(self, x: Float[Array, " N1"]) -> Float[Array, " N"]:
        """`F` at `x = concatenate([u, [p]])`."""
        return self.residual(x[:-1], x[-1], self.args)

    def jacobian(self, x: Float[Array, " N1"]) -> Float[Array, "N N1"]:
        """The dense `[F_u F_p]` at `x`, shape `(N, N + 1)`, by `jax.jacfwd` (whatever the
        route: the branch points' SVDs and checks)."""
        return jax.jacfwd(self.F)(x)

    def residual_and_jacobian(self, x: Float[Array, " N1"]):
        """`(J, F)` at `x`: `J` in the form of `linear_algebra` (dense: one `jax.jacfwd`,
        the residual its primal; blocks: one `jax.linearize`)."""
        return self.linear_algebra.linearise(self.F, x)

    def F_u_times(self, x, v):
        """`F_u(x) v` by one forward-mode JVP (no Jacobian formed)."""
        p = x[-1]
        return jax.jvp(lambda u: self.residual(u, p, self.args), (x[:-1],), (v,))[1]

    def _ask(self, condition, x) -> Any:
        if condition is None:
            return jnp.array(False)
        return jnp.asarray(condition(x[:-1], x[-1], self.args), dtype=bool)

    def stop(self, x) -> Any:
        return self._ask(self.stop_condition, x)

    def stop_turn(self, x) -> Any:
        return self._ask(self.stop_at_turn, x)


def wdot(w, a, b):
    """Weighted inner product `a^T W b` with `W = diag(w)`."""
    return jnp.sum(w * a * b)


def wnorm(w, a):
    return jnp.sqrt(wdot(w, a, a))


def host_wdot(w, a, b) -> float:
    """:func:`wdot` of NumPy arrays, in NumPy (host code: eager `jnp` stages small programs)."""
    return float(np.sum(w * a * b))


def host_wnorm(w, a) -> float:
    """:func:`wnorm` of NumPy arrays, in NumPy."""
    return float(np.sqrt(host_wdot(w, a, a)))


def all_finite(*xs):
    out = jnp.array(True)
    for x in xs:
        out = out & jnp.all(jnp.isfinite(x))
    return out


def accepted(newton, x, Fx, normal, anchor, converged):
    """`(max|F(x)|, ok)`: `ok` when the corrector converged, everything is finite and both
    `F(x)` and the hyperplane condition are below `newton.tolerance` (a
    `NewtonSettings`: `residual_tol`, default `atol`)."""
    res = jnp.max(jnp.abs(Fx))
    tol = newton.tolerance
    plane = jnp.abs(jnp.dot(normal, x - anchor))
    return res, converged & jnp.isfinite(res) & (res <= tol) & (plane <= tol)


def tangent(problem, x, t_ref, w):
    """Unit tangent at `x`: the null vector of `J = [F_u F_p]`, oriented along `t_ref`.

    Solved from the bordered system `[[J], [(W t_ref)^T]] t = e_{N+1}` (the route's
    solve), which fixes `t_ref^T W t > 0`; if that is singular or non-finite (e.g.
    exactly at a branch point) the route's `null_direction` is used (dense: the last
    right singular vector of `J`), signed along `t_ref`. Normalised to `t^T W t = 1`.

    **Returns:** `(t, J, F(x))` (`F` from the same forward-mode pass as `J`; `J` in the
    route's form).
    """
    J, Fx = problem.linear_algebra.linearise(problem.F, x)
    return tangent_from_jacobian(problem, J, t_ref, w), J, Fx


def tangent_from_jacobian(problem, J, t_ref, w, t_lu=None):
    """:func:`tangent` from the Jacobian `J` at the point (the route's form), and the
    bordered solve `t_lu` where the caller has it (a factorisation of that matrix)."""
    la = problem.linear_algebra
    if t_lu is None:
        rhs = jnp.zeros(t_ref.shape[0], dtype=t_ref.dtype).at[-1].set(1.0)
        t_lu = la.bordered_solve(J, w * t_ref, rhs)
    t = jax.lax.cond(all_finite(t_lu), lambda: t_lu, lambda: la.null_direction(J, t_ref, w))
    return t / wnorm(w, t)


def branch_test_functions(problem, J, t, w, enabled: bool):
    """Branch-point test functions at a point with Jacobian `J` (in the form of
    `problem.linear_algebra`) and tangent `t`.

    **Returns:** `(sigma_min, det_sign)`: the smallest singular value of
    `J W^{-1/2}` (zero exactly where `J` loses rank, i.e. at branch points, but not at
    folds, where `F_u` alone is singular) and the sign of `det [[J], [(W t)^T]]` from
    `slogdet` (sign only: the magnitude can under/overflow); NaN when not `enabled`.
    """
    if not enabled:
        nan = jnp.array(jnp.nan, dtype=t.dtype)
        return nan, nan
    return problem.linear_algebra.test_functions(J, w, t)
