r"""Broyden's ("good") method as an `optimistix` root finder, from a fixed first matrix.

The chord method iterates `x_{k+1} = x_k - B_0^{-1} F(x_k)` with one matrix `B_0` (the
Jacobian of the previous continuation point): linear convergence, whose rate grows with
the distance from where `B_0` was computed. Broyden's method updates the matrix by a
rank-one secant correction after every step, `B_{k+1} = B_k + F(x_{k+1}) s_k^T / |s_k|^2`
(with full steps `s_k = -B_k^{-1} F(x_k)`, so that `B_{k+1} s_k = F(x_{k+1}) - F(x_k)`),
and converges superlinearly near a regular root (Dennis & Moré 1974), for the same cost a
step: one residual and one solve with the factorisation of `B_0`.

The updates are never formed. With Sherman-Morrison,
`B_{j+1}^{-1} = (I + s_{j+1} s_j^T / |s_j|^2) B_j^{-1}`, so the next step needs only the
past steps (Kelley, *Iterative Methods for Linear and Nonlinear Equations*, SIAM 1995,
sec. 7.3):

    z = -B_0^{-1} F(x_k);  z += s_{j+1} (s_j . z) / |s_j|^2 for j = 0 .. k - 2;
    s_k = z / (1 - s_{k-1} . z / |s_{k-1}|^2)

`O(k N)` work a step on top of the solve, the steps held in a fixed `(history, N)` array
(static shapes). Termination is optimistix's Cauchy criterion of `Chord`: the step below
`atol + rtol |y|` and the previous residual below `atol` (max norms).
"""

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, Float, Int

from ..solvers._chord_or_newton import secant_step


class _BroydenState(eqx.Module):
    f: Float[Array, " N"]
    diff: Float[Array, " N"]
    linear_state: tuple
    steps: Float[Array, "history N"]
    step: Int[Array, ""]
    result: optx.RESULTS


class Broyden(optx.AbstractRootFinder):
    """Broyden's good method (module docstring) for `y` a 1-D array: the first matrix is
    the Jacobian at `y0` (`lineax.JacobianLinearOperator`, linearised and factorised once
    by `linear_solver`, as in `optimistix.Chord`), then rank-one secant updates.

    **Arguments:** `rtol`, `atol` (as `optimistix.Chord`'s Cauchy termination),
    `linear_solver` (a `lineax` solver for the first matrix), `history` (static: the most
    steps kept, at least the `max_steps` of the root find).
    """

    rtol: float
    atol: float
    linear_solver: lx.AbstractLinearSolver = lx.LU()
    history: int = eqx.field(default=40, static=True)
    norm: Any = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        del options, aux_struct
        jac = lx.linearise(lx.JacobianLinearOperator(lambda y, a: fn(y, a)[0], y, args, tags=tags))
        linear_state = jax.lax.stop_gradient(self.linear_solver.init(jac, options={}))
        return _BroydenState(
            f=jnp.full(f_struct.shape, jnp.inf, f_struct.dtype),
            diff=jnp.full_like(y, jnp.inf),
            linear_state=(jac, linear_state),
            steps=jnp.zeros((self.history,) + y.shape, y.dtype),
            step=jnp.array(0),
            result=optx.RESULTS.successful,
        )

    def step(self, fn, y, args, options, state: _BroydenState, tags):
        del options, tags
        fx, aux = fn(y, args)
        jac, linear_state = state.linear_state
        sol = lx.linear_solve(jac, fx, self.linear_solver, state=jax.lax.stop_gradient(linear_state), throw=False)
        k = state.step
        s = secant_step(state.steps, k, -sol.value)
        new_state = _BroydenState(
            f=fx,
            diff=-s,
            linear_state=state.linear_state,
            steps=state.steps.at[jnp.minimum(k, state.steps.shape[0] - 1)].set(s),
            step=k + 1,
            result=optx.RESULTS.promote(sol.result),
        )
        return y + s, new_state, aux

    def terminate(self, fn, y, args, options, state: _BroydenState, tags):
        del fn, args, options, tags
        y_scale = self.atol + self.rtol * jnp.abs(y)
        converged = (self.norm(state.diff / y_scale) < 1) & (self.norm(state.f) < self.atol)
        diverged = ~jnp.all(jnp.isfinite(y))
        failed = state.result != optx.RESULTS.successful
        result = optx.RESULTS.where(failed, state.result,
                                    optx.RESULTS.where(diverged, optx.RESULTS.nonlinear_divergence,
                                                       optx.RESULTS.successful))
        return converged | diverged | failed, result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}
