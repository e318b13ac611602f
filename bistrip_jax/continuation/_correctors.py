r"""Correctors of a continuation step: Newton or chord on the bordered system
`[F(x); n^T (x - a)] = 0` (as `optimistix.Newton` and `optimistix.Chord`: two final
classes over one abstract class, told apart by a class variable).

With `n = W t` and `a = x_prev + ds t` this is the pseudo-arclength corrector; with
`n = e_p` it solves at fixed `p` (landing on a bound); with any other `n` it solves on a
hyperplane (a start point, a switched point, a probe of a fold or branch-point search).
"""

import abc
import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from equinox import AbstractClassVar

from ._broyden import Broyden
from ._problem import all_finite


def _root_find(fn, y0, newton, method, max_steps, linear_solver):
    """`method` (`optimistix.Newton`, `optimistix.Chord` or `Broyden`, called with
    `rtol`, `atol` and `linear_solver`) on `fn(y) = 0` from `y0` with the tolerances of
    `newton` (a `NewtonSettings`) and the `lineax` `linear_solver` of the problem's route,
    without a check of its own.

    **Returns:** `(y, num_steps, converged)`: `converged` is optimistix's verdict (a small
    step and a small residual at the *previous* iterate) and a finite `y`.
    """
    solver = method(rtol=newton.rtol, atol=newton.atol, linear_solver=linear_solver)
    sol = optx.root_find(lambda y, _: fn(y), solver, y0, None, max_steps=max_steps, throw=False)
    y = sol.value
    return y, sol.stats["num_steps"], (sol.result == optx.RESULTS.successful) & all_finite(y)


def _bordered(F, normal, anchor):
    def G(x):
        return jnp.concatenate([F(x), jnp.dot(normal, x - anchor)[None]])

    return G


def with_fixed_jacobian(F, J, mv=jnp.matmul):
    """`F` whose derivative is replaced by the fixed matrix `J` (`F` itself is unchanged):
    optimistix's Chord then iterates with `J` instead of forming a Jacobian of its own.

    `F: R^{N+1} -> R^N`, `J` `(N, N + 1)` (or any form with `mv(J, dx) = J dx`: the blocks
    of `BlockJacobian`). Used by the chord corrector with `J` the Jacobian at the last
    point of the branch, which the tangent already computed."""

    @jax.custom_jvp
    def G(x, J):
        return F(x)

    @G.defjvp
    def _jvp(primals, tangents):
        x, J = primals
        dx, _ = tangents
        return F(x), mv(J, dx)

    return lambda x: G(x, J)


def newton_correct(problem, newton, x0, normal, anchor):
    """`optimistix.Newton` (at most `newton.max_steps` steps) on the bordered system from
    `x0`. No final check (:func:`problem.accepted`).

    **Returns:** `(x, num_steps, converged)`.
    """
    return _root_find(_bordered(problem.F, normal, anchor), x0, newton, optx.Newton, newton.max_steps,
                      problem.linear_algebra.linear_solver())


def fixed_matrix_correct(problem, newton, x0, normal, anchor, J, max_steps, method):
    """`method` (`optimistix.Chord` or `Broyden`) with the fixed bordered matrix
    `[J; normal]` (one factorisation, no new Jacobian), `J` a Jacobian `[F_u F_p]` near
    `x0` in the form of the problem's route, at most `max_steps` steps. No final check.

    **Returns:** `(x, num_steps, converged)`.
    """
    la = problem.linear_algebra
    F = with_fixed_jacobian(problem.F, J, la.mv)
    return _root_find(_bordered(F, normal, anchor), x0, newton, method, max_steps, la.linear_solver())


class AbstractCorrector(eqx.Module):
    """A corrector of the continuation step (module docstring).

    `reuses_jacobian`: whether the corrector iterates with the Jacobian `J` of the
    previous point (which the tangent there computed). When it does, the step falls back
    on Newton where it fails (`PseudoArclength`'s step, module `step`).
    """

    reuses_jacobian: AbstractClassVar[bool]

    @abc.abstractmethod
    def correct(self, problem, newton, x0, normal, anchor, J, use_jacobian):
        """Solve the bordered system from `x0` (no final check).

        **Arguments:** `problem` (a `ContinuationProblem`), `newton` (a
        `NewtonSettings`), `x0`, `normal`, `anchor` (shape `(N + 1,)`), `J` (`(N, N + 1)`,
        the Jacobian at the previous point, or zeros), `use_jacobian` (traced bool: iterate
        with `J`; otherwise Newton).

        **Returns:** `(x, num_steps, converged)`.
        """


class NewtonCorrector(AbstractCorrector):
    """`optimistix.Newton` on the bordered system: one Jacobian per step, quadratic
    convergence (`NewtonSettings.max_steps` steps at most). `J` is not used."""

    reuses_jacobian: ClassVar[bool] = False

    def correct(self, problem, newton, x0, normal, anchor, J, use_jacobian):
        return newton_correct(problem, newton, x0, normal, anchor)


class _AbstractFixedMatrixCorrector(AbstractCorrector):
    """A corrector that iterates from the previous point's Jacobian `J` (one residual and
    one triangular solve a step, no new Jacobian) with the root finder of `_method`, and
    falls back on `optimistix.Newton` where `use_jacobian` is false (a start solve, and
    the step's fallback). `max_steps` (static, >= 1) bounds its steps.

    **Raises:** `ValueError` if `max_steps < 1`.
    """

    max_steps: eqx.AbstractVar[int]
    reuses_jacobian: ClassVar[bool] = True

    def __check_init__(self):
        if not self.max_steps >= 1:
            raise ValueError(f"{type(self).__name__}: max_steps must be >= 1, got {self.max_steps!r}.")

    @abc.abstractmethod
    def _method(self):
        """The root finder class (or a partial of it) called with `rtol`, `atol` and
        `linear_solver`."""

    def correct(self, problem, newton, x0, normal, anchor, J, use_jacobian):
        int_dtype = jnp.asarray(0).dtype
        method = self._method()

        def fixed(J):
            x, steps, converged = fixed_matrix_correct(problem, newton, x0, normal, anchor, J, self.max_steps,
                                                       method)
            return x, jnp.asarray(steps, dtype=int_dtype), converged

        def newton_(J):
            x, steps, converged = newton_correct(problem, newton, x0, normal, anchor)
            return x, jnp.asarray(steps, dtype=int_dtype), converged

        return jax.lax.cond(use_jacobian, fixed, newton_, J)


class ChordCorrector(_AbstractFixedMatrixCorrector):
    """`optimistix.Chord` with the previous point's Jacobian: one residual and one
    triangular solve per step instead of one Jacobian, at the price of linear convergence
    (more, cheap, steps).  Where `use_jacobian` is false, `optimistix.Newton` (a start
    solve, and the step's fallback).

    **Arguments:** `max_steps`: chord steps per corrector (static, >= 1).

    **Raises:** `ValueError` if `max_steps < 1`.
    """

    max_steps: int = eqx.field(default=40, static=True)

    def _method(self):
        return optx.Chord


class BroydenCorrector(_AbstractFixedMatrixCorrector):
    """Broyden's good method (`Broyden`, module `broyden`) from the previous point's
    Jacobian: as `ChordCorrector` (one residual and one triangular solve a step, no new
    Jacobian), plus a rank-one secant update of the matrix after every step, which makes
    the convergence superlinear instead of linear. Where `use_jacobian` is false,
    `optimistix.Newton` (a start solve, and the step's fallback).

    **Arguments:** `max_steps`: Broyden steps per corrector (static, >= 1).

    **Raises:** `ValueError` if `max_steps < 1`.
    """

    max_steps: int = eqx.field(default=40, static=True)

    def _method(self):
        return functools.partial(Broyden, history=self.max_steps)
