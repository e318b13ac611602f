r"""The chord method, Broyden's or Newton's, chosen by a traced flag, as one `optimistix`
root finder that ends with the residual and its Jacobian at the root.

A solve that tries the chord method first and falls back on Newton's where it fails (the
stability polish, `stability.equilibrium`; a continuation step's corrector,
`continuation.correctors`) is, with optimistix's two solvers, two root finds in its
program, and its caller evaluates the residual with its Jacobian once more at the root
(the polish's second variation, the continuation's tangent): the residual and its
Jacobian are traced and compiled once for each. `ChordOrNewton` is all of it in one
solver, `options["newton"]` (a traced bool) telling the methods apart, so the program
holds the residual once and the residual with its Jacobian once:

- chord: the Jacobian at the first iterate (or the matrix the caller gives, e.g. the
  previous continuation point's), factorised once, then `y_{k+1} = y_k - B_0^{-1} F(y_k)`;
  with `secant`, Broyden's rank-one updates of that matrix (`continuation.Broyden`);
- Newton: a new Jacobian and factorisation at every iterate;
- then one more evaluation of the residual with its Jacobian at the last iterate, which
  does not move it: the root find's `state` holds `f` and `matrix` there;
- where `options["frozen"]` (a traced bool) is true, that evaluation alone, at `y0`: no
  step (a point known to be a root, e.g. the stability's exact circle, goes through the
  same program as the points to polish).

The Jacobian comes from `linear_algebra` (:class:`DenseLU`: `jax.jacfwd` of the residual,
its primal from the same pass, and `lineax.LU`, as optimistix's `Chord` and `Newton` use
on a square operator; the continuation's block route its structured QR). Termination is
their Cauchy criterion: the step below `atol + rtol |y|` and the previous residual below
`atol` (max norms).
"""

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int, PyTree


class DenseLU(eqx.Module):
    """Dense Jacobians and their LU factorisations for :class:`ChordOrNewton`."""

    def linearise_square(self, G, y):
        """`(dG/dy, G(y))` from one forward-mode pass (`jax.jacfwd`, the residual its primal)."""
        return jax.jacfwd(lambda y: (G(y),) * 2, has_aux=True)(y)

    def factorise(self, B):
        """`lineax.LU`'s state of `B` (its factors only: `B` is not kept in it)."""
        return lx.LU().init(lx.MatrixLinearOperator(B), options={})

    def solve(self, factorisation, rhs):
        """`B^{-1} rhs` with a :meth:`factorise` of `B`."""
        return lx.LU().compute(jax.lax.stop_gradient(factorisation), rhs, options={})[0]


def secant_step(S, k, z):
    """Broyden's step `s_k` from the chord's `z = -B_0^{-1} F(x_k)` and the past steps
    `S[:k]` (`S` `(history, N)`, `k` traced): with Sherman-Morrison,
    `z += s_{j+1} (s_j . z) / |s_j|^2` for `j = 0 .. k - 2`, then
    `s_k = z / (1 - s_{k-1} . z / |s_{k-1}|^2)` (`continuation.Broyden`)."""
    norms2 = jnp.sum(S * S, axis=1)
    safe2 = jnp.where(norms2 > 0, norms2, 1.0)

    def update(j, z):  # z += s_{j+1} (s_j . z) / |s_j|^2 for j <= k - 2
        return jnp.where(j <= k - 2, z + S[j + 1] * (jnp.dot(S[j], z) / safe2[j]), z)

    z = jax.lax.fori_loop(0, S.shape[0] - 1, update, z)
    last = jnp.maximum(k - 1, 0)
    return jnp.where(k >= 1, z / (1.0 - jnp.dot(S[last], z) / safe2[last]), z)


class _State(eqx.Module):
    f: Float[Array, " N"]  # the residual at the last evaluated iterate
    diff: Float[Array, " N"]
    matrix: PyTree  # the chord's matrix, or the last fresh Jacobian (linear_algebra's form)
    factorisation: PyTree
    steps: Float[Array, "history N"]  # Broyden's past steps
    step: Int[Array, ""]  # steps taken, the final evaluation not counted
    pending: Bool[Array, ""]  # the last step ended the iteration: evaluate at y, then stop
    converged: Bool[Array, ""]  # it ended by the Cauchy criterion
    final: Bool[Array, ""]  # f and matrix are those at y
    result: optx.RESULTS


class ChordOrNewton(optx.AbstractRootFinder):
    """The chord method (Broyden's with `secant`), or Newton's where `options["newton"]`
    (a traced bool, default false; always with `always_newton`) is true, for `y` a 1-D
    array, ending with the residual and its Jacobian at the root (module docstring).

    **Arguments:** `rtol`, `atol` (as `optimistix.Chord`'s and `Newton`'s Cauchy
    termination); `max_steps`, `newton_max_steps` (static: the steps of each method, or
    `None`: the root find's `max_steps` alone; give the root find one more, for the final
    evaluation); `linear_algebra` (default :class:`DenseLU`); `secant` (static; needs
    `max_steps`, the steps kept), `always_newton` (static); `evaluate_unconverged`
    (static: the final evaluation also after `max_steps` steps without convergence, for a
    caller that judges the last iterate by its residual); `norm` (default
    `optimistix.max_norm`).

    **Options:** `newton`; `matrix` (optional: the chord's first matrix in the form of
    `linear_algebra`; without it the chord's first iterate evaluates the Jacobian);
    `frozen` (optional, traced: no step, the evaluation at `y0` alone; the result is then
    `nonlinear_max_steps_reached`: nothing was solved).
    """

    rtol: float
    atol: float
    max_steps: int | None = eqx.field(static=True, default=None)
    newton_max_steps: int | None = eqx.field(static=True, default=None)
    linear_algebra: Any = DenseLU()
    secant: bool = eqx.field(static=True, default=False)
    always_newton: bool = eqx.field(static=True, default=False)
    evaluate_unconverged: bool = eqx.field(static=True, default=False)
    norm: Any = optx.max_norm

    def __check_init__(self):
        if self.secant and self.max_steps is None:
            raise ValueError("ChordOrNewton: secant updates need max_steps (the steps kept).")

    def _newton(self, options):
        return jnp.array(True) if self.always_newton else jnp.asarray(options.get("newton", False), dtype=bool)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        del aux_struct, tags
        la = self.linear_algebra
        if "matrix" in options:
            B0 = options["matrix"]
        else:
            shape = jax.eval_shape(lambda y: la.linearise_square(lambda v: fn(v, args)[0], y)[0], y)
            B0 = jax.tree.map(jnp.zeros_like, shape)
        zeros = lambda B: jax.tree.map(jnp.zeros_like, jax.eval_shape(la.factorise, B))  # noqa: E731
        if self.always_newton or "matrix" not in options:
            fac0 = zeros(B0)
        else:
            fac0 = jax.lax.cond(self._newton(options), zeros, la.factorise, B0)
        history = self.max_steps if self.secant and not self.always_newton else 1
        false = jnp.array(False)
        return _State(f=jnp.full(f_struct.shape, jnp.inf, f_struct.dtype), diff=jnp.full_like(y, jnp.inf),
                      matrix=B0, factorisation=fac0, steps=jnp.zeros((history,) + y.shape, y.dtype),
                      step=jnp.array(0), pending=jnp.asarray(options.get("frozen", False), dtype=bool),
                      converged=false, final=false,
                      result=optx.RESULTS.successful)

    def _limit(self, options):
        unbounded = jnp.iinfo(jnp.asarray(0).dtype).max  # None: the root find's max_steps only
        chord, newton = (unbounded if m is None else m for m in (self.max_steps, self.newton_max_steps))
        return jnp.where(self._newton(options), newton, chord)

    def step(self, fn, y, args, options, state: _State, tags):
        del tags
        la, newton, pending, k = self.linear_algebra, self._newton(options), state.pending, state.step
        G = lambda y: fn(y, args)[0]  # noqa: E731

        def fresh(y):
            B, g = la.linearise_square(G, y)
            return g, B, la.factorise(B)

        def kept(y):
            return G(y), state.matrix, state.factorisation

        first = (k == 0) if "matrix" not in options else jnp.array(False)
        if self.always_newton:
            g, B, fac = fresh(y)
        else:
            g, B, fac = jax.lax.cond(newton | pending | first, fresh, kept, y)
        z = -la.solve(fac, g)
        if self.secant and not self.always_newton:
            s = jnp.where(newton, z, secant_step(state.steps, k, z))
            steps = state.steps.at[jnp.minimum(k, state.steps.shape[0] - 1)].set(s)
        else:
            s, steps = z, state.steps
        s = jnp.where(pending, 0.0, s)  # the final evaluation does not move the root
        y_scale = self.atol + self.rtol * jnp.abs(y)
        cauchy = (self.norm(s / y_scale) < 1) & (self.norm(g) < self.atol)
        ended = cauchy | ((k + 1 >= self._limit(options)) if self.evaluate_unconverged else False)
        # a singular matrix at the root itself is the caller's concern (a branch point's tangent)
        solved = jnp.all(jnp.isfinite(s)) | pending
        new_state = _State(f=g, diff=-s, matrix=B, factorisation=fac, steps=steps,
                           step=k + jnp.where(pending, 0, 1), pending=~pending & ended,
                           converged=jnp.where(pending, state.converged, cauchy), final=pending,
                           result=optx.RESULTS.where(solved, optx.RESULTS.successful, optx.RESULTS.singular))
        return y + s, new_state, None

    def terminate(self, fn, y, args, options, state: _State, tags):
        del fn, args, tags
        exhausted = (state.step >= self._limit(options)) & ~state.pending
        diverged = ~jnp.all(jnp.isfinite(y))
        failed = state.result != optx.RESULTS.successful
        unconverged = (state.final & ~state.converged) | (exhausted & ~state.final)
        result = optx.RESULTS.where(
            failed, state.result, optx.RESULTS.where(
                diverged, optx.RESULTS.nonlinear_divergence,
                optx.RESULTS.where(unconverged, optx.RESULTS.nonlinear_max_steps_reached, optx.RESULTS.successful)))
        return state.final | exhausted | diverged | failed, result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def chord_then_newton(fn, y0, args, rtol: float, atol: float, max_steps: int, accept, frozen=False):
    """The chord method on `fn(y, args) = 0` (`fn` returns the residual, `y` 1-D) from `y0`,
    and where its root is not accepted, Newton's from `y0`: both as one `ChordOrNewton`
    root find in a loop of at most two attempts (one copy of `fn` and one of `fn` with its
    Jacobian in the program). `accept(y, F) -> bool` judges an attempt's last iterate `y`
    by its residual `F`. `frozen` (a traced bool): no step, `y0` taken for the root (its
    residual and Jacobian evaluated, `accept` asked as for a root found).

    **Returns:** `(y, F, J, num_steps, newton)`: the last attempt's root, the residual and
    Jacobian there (the root find's final evaluation; NaN where the iterate is not
    finite), its root find's steps, and whether it was Newton's.
    """
    solver = ChordOrNewton(rtol=rtol, atol=atol, max_steps=max_steps, newton_max_steps=max_steps,
                           evaluate_unconverged=True)
    int_dtype = jnp.asarray(0).dtype

    def attempt(newton):
        sol = optx.root_find(fn, solver, y0, args, options=dict(newton=newton, frozen=frozen),
                             max_steps=max_steps + 1, throw=False)
        st = sol.state
        nan_unless_final = lambda a: jnp.where(st.final, a, jnp.nan)  # noqa: E731
        return sol.value, nan_unless_final(st.f), nan_unless_final(st.matrix), jnp.asarray(st.step, int_dtype)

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
