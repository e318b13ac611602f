r"""Correctors of a continuation step: Newton, chord or Broyden on the bordered system
`[F(x); n^T (x - a)] = 0` (final classes over one abstract class, told apart by class
variables, as `optimistix.Newton` and `optimistix.Chord`).

With `n = W t` and `a = x_prev + ds t` this is the pseudo-arclength corrector; with
`n = e_p` it solves at fixed `p` (landing on a bound); with any other `n` it solves on a
hyperplane (a start point, a switched point, a probe of a fold or branch-point search).

Every corrector is one `optimistix` root find (`solvers.ChordOrNewton`, with the route's
linear algebra): Newton's steps, or the fixed first matrix `[J; n^T]` (chord, Broyden's
secant updates), chosen by a traced flag, and after the step that meets the Cauchy
criterion one more evaluation of the residual with its Jacobian at the root, which the
step's tangent, acceptance and next corrector use. The step's program so holds the
residual's integration once and the residual with its variational equations once (two
copies of each with a root find per method and the tangent's linearisation apart,
``docs/profile.md``).
"""

import abc
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from equinox import AbstractClassVar

from ..solvers._chord_or_newton import ChordOrNewton
from ._problem import all_finite


def _bordered(F, normal, anchor):
    def G(x):
        return jnp.concatenate([F(x), jnp.dot(normal, x - anchor)[None]])

    return G


class Correction(NamedTuple):
    """A corrector's outcome: `x`, `num_steps`, `converged` (the root find's verdict and a
    finite `x`), and where it converged the Jacobian `jacobian` (`J = [F_u F_p]` in the
    route's form), the residual `residual` and the factorisation `factorisation` of the
    bordered `[[J], [normal^T]]` at `x` (the root find's last evaluation)."""

    x: jax.Array
    num_steps: jax.Array
    converged: jax.Array
    jacobian: object
    residual: jax.Array
    factorisation: object


def bordered_correct(problem, newton, x0, normal, anchor, J, use_newton, max_steps: int, secant: bool = True,
                     always_newton: bool = False, frozen=False):
    """One `solvers.ChordOrNewton` root find on `[F(x); normal^T (x - anchor)] = 0`
    from `x0`, with the tolerances of `newton` (a `NewtonSettings`) and the route of
    `problem.linear_algebra`; `J` the fixed matrix's Jacobian (the previous point's, or
    zeros where Newton's steps are taken), `use_newton` traced; `frozen` (traced): no step,
    the evaluation at `x0` alone (its Jacobian; not converged). No final check
    (`problem.accepted`).

    **Returns:** a :class:`Correction`.
    """
    la = problem.linear_algebra
    solver = ChordOrNewton(rtol=newton.rtol, atol=newton.atol, max_steps=max_steps, newton_max_steps=newton.max_steps,
                           linear_algebra=la, secant=secant, always_newton=always_newton)
    G = _bordered(problem.F, normal, anchor)
    sol = optx.root_find(lambda y, _: G(y), solver, x0, None,
                         options=dict(newton=use_newton, matrix=la.bordered(J, normal), frozen=frozen),
                         max_steps=max(max_steps, newton.max_steps) + 1, throw=False)
    x, state = sol.value, sol.state
    converged = (sol.result == optx.RESULTS.successful) & all_finite(x)
    return Correction(x, state.step, converged, la.unborder(state.matrix), state.f[:-1], state.factorisation)


class AbstractCorrector(eqx.Module):
    """A corrector of the continuation step (module docstring).

    `reuses_jacobian`: whether the corrector iterates with the Jacobian `J` of the
    previous point (which the tangent there computed). When it does, the step falls back
    on Newton where it fails (`PseudoArclength`'s step, module `step`).
    """

    reuses_jacobian: AbstractClassVar[bool]

    @abc.abstractmethod
    def correct(self, problem, newton, x0, normal, anchor, J, use_jacobian, frozen=False):
        """Solve the bordered system from `x0` (no final check).

        **Arguments:** `problem` (a `ContinuationProblem`), `newton` (a
        `NewtonSettings`), `x0`, `normal`, `anchor` (shape `(N + 1,)`), `J` (`(N, N + 1)`,
        the Jacobian at the previous point, or zeros), `use_jacobian` (traced bool: iterate
        with `J`; otherwise Newton), `frozen` (traced bool: no step, only the residual and
        Jacobian at `x0`, the step's `evaluate` mode).

        **Returns:** a :class:`Correction` (:func:`bordered_correct`).
        """


class NewtonCorrector(AbstractCorrector):
    """Newton's method (as `optimistix.Newton`) on the bordered system: one Jacobian per
    step, quadratic convergence (`NewtonSettings.max_steps` steps at most). `J` is not
    used."""

    reuses_jacobian: ClassVar[bool] = False

    def correct(self, problem, newton, x0, normal, anchor, J, use_jacobian, frozen=False):
        return bordered_correct(problem, newton, x0, normal, anchor, J, jnp.array(True), newton.max_steps,
                                secant=False, always_newton=True, frozen=frozen)


class _AbstractFixedMatrixCorrector(AbstractCorrector):
    """A corrector that iterates from the previous point's Jacobian `J` (one residual and
    one triangular solve a step, no new Jacobian; Broyden's secant updates where `secant`),
    and takes Newton's steps where `use_jacobian` is false (a start solve, and the step's
    fallback), in the same root find. `max_steps` (static, >= 1) bounds its steps.

    **Raises:** `ValueError` if `max_steps < 1`.
    """

    max_steps: eqx.AbstractVar[int]
    reuses_jacobian: ClassVar[bool] = True

    def __check_init__(self):
        if not self.max_steps >= 1:
            raise ValueError(f"{type(self).__name__}: max_steps must be >= 1, got {self.max_steps!r}.")

    #: Broyden's secant updates of the fixed matrix (else the chord method)
    secant: AbstractClassVar[bool]

    def correct(self, problem, newton, x0, normal, anchor, J, use_jacobian, frozen=False):
        return bordered_correct(problem, newton, x0, normal, anchor, J, ~jnp.asarray(use_jacobian, dtype=bool),
                                self.max_steps, secant=self.secant, frozen=frozen)


class ChordCorrector(_AbstractFixedMatrixCorrector):
    """The chord method (as `optimistix.Chord`) with the previous point's Jacobian: one
    residual and one triangular solve per step instead of one Jacobian, at the price of
    linear convergence (more, cheap, steps).  Where `use_jacobian` is false, Newton's
    steps (a start solve, and the step's fallback).

    **Arguments:** `max_steps`: chord steps per corrector (static, >= 1).

    **Raises:** `ValueError` if `max_steps < 1`.
    """

    max_steps: int = eqx.field(default=40, static=True)
    secant: ClassVar[bool] = False


class BroydenCorrector(_AbstractFixedMatrixCorrector):
    """Broyden's good method (`Broyden`, module `broyden`) from the previous point's
    Jacobian: as `ChordCorrector` (one residual and one triangular solve a step, no new
    Jacobian), plus a rank-one secant update of the matrix after every step, which makes
    the convergence superlinear instead of linear. Where `use_jacobian` is false, Newton's
    steps (a start solve, and the step's fallback).

    **Arguments:** `max_steps`: Broyden steps per corrector (static, >= 1).

    **Raises:** `ValueError` if `max_steps < 1`.
    """

    max_steps: int = eqx.field(default=40, static=True)
    secant: ClassVar[bool] = True
