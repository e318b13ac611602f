r"""`optimistix.Chord` or `optimistix.Newton`, chosen by a traced flag: one program for both.

A solve that tries the chord method first and falls back on Newton's where it fails (the
stability polish, `stability.equilibrium`) is, with optimistix's two solvers, two root
finds in its program: the residual and its Jacobian are traced and compiled once for each
(and once more where the caller evaluates them at the root). `ChordOrNewton` is both
methods in one solver, `options["newton"]` (a traced bool) telling them apart, so the
program holds the residual once and the residual with its Jacobian once:

- chord: the dense Jacobian at the first iterate, factorised once (LU), then
  `y_{k+1} = y_k - J_0^{-1} F(y_k)`;
- Newton: a new Jacobian and factorisation at every iterate.

The Jacobian is `jax.jacfwd` of the residual with the residual as its primal (one forward
pass gives both); the linear solves are `lineax.LU` on the materialised matrix, as
optimistix's `Chord` and `Newton` do with their default `lineax.AutoLinearSolver` on a
square operator. Termination is their Cauchy criterion: the step below
`atol + rtol |y|` and the previous residual below `atol` (max norms).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, Float, Int


def residual_and_jacobian(fn, y, args):
    """`(F(y), dF/dy (y), aux)` of an optimistix residual `fn(y, args) -> (F, aux)`, `y`
    1-D: one `jax.jacfwd` pass, the residual its primal."""
    J, (f, aux) = jax.jacfwd(lambda y: (lambda out: (out[0], out))(fn(y, args)), has_aux=True)(y)
    return f, J, aux


class _State(eqx.Module):
    f: Float[Array, " N"]
    diff: Float[Array, " N"]
    linear_state: tuple
    step: Int[Array, ""]
    result: optx.RESULTS


class ChordOrNewton(optx.AbstractRootFinder):
    """The chord method, or Newton's where `options["newton"]` (a traced bool, default
    false) is true (module docstring), for `y` a 1-D array.

    **Arguments:** `rtol`, `atol` (as `optimistix.Chord`'s and `Newton`'s Cauchy
    termination), `norm` (default `optimistix.max_norm`).
    """

    rtol: float
    atol: float
    norm: object = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        del args, options, aux_struct, tags
        n = y.shape[0]
        placeholder = lx.MatrixLinearOperator(jnp.eye(f_struct.shape[0], n, dtype=y.dtype))
        return _State(
            f=jnp.full(f_struct.shape, jnp.inf, f_struct.dtype),
            diff=jnp.full_like(y, jnp.inf),
            linear_state=(placeholder, jax.lax.stop_gradient(lx.LU().init(placeholder, options={}))),
            step=jnp.array(0),
            result=optx.RESULTS.successful,
        )

    def step(self, fn, y, args, options, state: _State, tags):
        newton = jnp.asarray(options.get("newton", False), dtype=bool)

        def fresh(y):  # Newton's iterate, and the chord's first: a Jacobian at y
            f, J, aux = residual_and_jacobian(fn, y, args)
            op = lx.MatrixLinearOperator(J)
            return f, aux, (op, lx.LU().init(op, options={}))

        def kept(y):  # the chord's later iterates: the first Jacobian's factorisation
            f, aux = fn(y, args)
            return f, aux, state.linear_state

        fx, aux, (op, lu) = jax.lax.cond(newton | (state.step == 0), fresh, kept, y)
        lu = jax.lax.stop_gradient(lu)
        sol = lx.linear_solve(op, fx, lx.LU(), state=lu, throw=False)
        new_state = _State(f=fx, diff=sol.value, linear_state=(op, lu), step=state.step + 1,
                           result=optx.RESULTS.promote(sol.result))
        return y - sol.value, new_state, aux

    def terminate(self, fn, y, args, options, state: _State, tags):
        del fn, args, options, tags
        y_scale = self.atol + self.rtol * jnp.abs(y)
        converged = (self.norm(jnp.abs(state.diff) / y_scale) < 1) & (self.norm(jnp.abs(state.f) / self.atol) < 1)
        failed = state.result != optx.RESULTS.successful
        return converged | failed, optx.RESULTS.where(failed, state.result, optx.RESULTS.successful)

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def chord_then_newton(fn, y0, args, rtol: float, atol: float, max_steps: int, accept):
    """The chord method on `fn(y, args) = 0` (`fn` returns the residual, `y` 1-D) from `y0`,
    and where its root is not accepted, Newton's from `y0`: both as one `ChordOrNewton`
    root find in a loop of at most two attempts (one copy of `fn` and one of `fn` with its
    Jacobian in the program). `accept(y, F) -> bool` judges an attempt's root `y` by its
    residual `F`.

    **Returns:** `(y, F, J, num_steps, newton)`: the last attempt's root, the residual and
    Jacobian there (one `jax.jacfwd` pass), its root find's steps, and whether it was
    Newton's.
    """
    solver = ChordOrNewton(rtol=rtol, atol=atol)
    fn_aux = lambda y, args: (fn(y, args), None)
    int_dtype = jnp.asarray(0).dtype

    def attempt(newton):
        sol = optx.root_find(fn, solver, y0, args, options=dict(newton=newton), max_steps=max_steps, throw=False)
        f, J, _ = residual_and_jacobian(fn_aux, sol.value, args)
        return sol.value, f, J, jnp.asarray(sol.stats["num_steps"], int_dtype)

    def body(c):
        k, _, _ = c
        out = attempt(k == 1)
        return k + 1, accept(out[0], out[1]), out

    f_struct = jax.eval_shape(fn, y0, args)  # the residual alone: not the root find a second time
    zeros = (jnp.zeros_like(y0), jnp.zeros(f_struct.shape, f_struct.dtype),
             jnp.zeros(f_struct.shape + y0.shape, y0.dtype), jnp.zeros((), int_dtype))
    k, _, (y, f, J, steps) = jax.lax.while_loop(lambda c: (c[0] < 2) & ~c[1], body,
                                                (jnp.array(0), jnp.array(False), zeros))
    return y, f, J, steps, k == 2
