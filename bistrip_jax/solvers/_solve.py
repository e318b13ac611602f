r"""Solve the closed ring's periodic BVP (`eq:auto-BVP`) from a guess: the public API.

>>> params = RingParameters(Kr_bar=155.0, beta0=0.535, beta_n=0.4)
>>> sol = solve_ring(params, seed="ridge", n=2, amplitude=0.05)
>>> sol.converged, float(sol.I_r)

Newton from optimistix (`optx.Newton`, exact Jacobians by forward mode through diffrax);
derivatives of any output with respect to the parameters by the implicit function theorem
(`optx.ImplicitAdjoint`), with `jax.jacfwd` (see :func:`solution_derivatives`).
"""

from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._export_cache import export_jit
from .._config import check_x64
from ..base_state._params import RingParameters
from ..model import lambda_plus_nearly_circular, omega_II_from_beta
from ..model import state as st
from . import _postprocess as postprocess
from ._block_linear import BlockShooting
from ._results import RESULTS
from .shooting import (
    FAMILIES,
    Family,
    Shooting,
    check_dense_size,
    circle_nodes,
    segment_starts,
    default_num_segments,
    family_code,
    shooting_residual,
)

Seed = Literal["none", "ridge", "centerline"]

#: a converged solution whose beta drops below this is at the model's edge (sec. 4.2)
BETA_EDGE = 1e-3

_TRACES = {"solve": 0}


#: default step tolerance (`rtol = atol`) of each method.  Newton: 1e-7, since optimistix
#: stops once the step just taken and the residual before it are both below it, so the point
#: returned is one quadratically convergent step past them.  Measured on the re-solve at
#: beta_n = 0.181 from 0.180 (benchmarks/solve.py): relative steps 3.5e-2, 1.4e-2, 3.0e-3,
#: 6.2e-5, 1.7e-8, 1.4e-14, max|F| after them ... 5.8e-9, 7.1e-15, 7.3e-15: with 1e-7 Newton
#: stops after the 5th step (residual 7e-15), with 1e-8 or 1e-10 after a 6th that changes
#: nothing.  The chord method and Levenberg-Marquardt converge linearly, so a step of 1e-7
#: can leave an error of that order: they keep 1e-10 (measured: the chord re-solve 2e-4
#: away then agrees with Newton to 1e-9 in I_r; at 1e-7 it was off by 1.1e-9).
#: `residual_tol` is checked on its own in every case.
STEP_TOL = {"newton": 1e-7, "chord": 1e-10, "levenberg-marquardt": 1e-10}

#: `linear_solver="auto"` solves the Newton steps by the structured QR
#: (:class:`solvers.block_linear.BlockShooting`) above this many segments, densely (LU) up to
#: it (``benchmarks/linear_scaling.py``)
BLOCK_FROM_SEGMENTS = 64

LINEAR_SOLVERS = ("auto", "dense", "block")


def linear_route(linear_solver: str, num_segments: int) -> str:
    """`"dense"` or `"block"`: the route of `linear_solver` (`"auto"`: block above
    :data:`BLOCK_FROM_SEGMENTS` segments).

    **Raises:** `ValueError` for an unknown `linear_solver`.
    """
    if linear_solver not in LINEAR_SOLVERS:
        raise ValueError(f"linear_solver must be one of {LINEAR_SOLVERS}, got {linear_solver!r}.")
    if linear_solver == "auto":
        return "block" if num_segments > BLOCK_FROM_SEGMENTS else "dense"
    return linear_solver


class NewtonOptions(eqx.Module):
    """Options of the Newton solve (static).

    **Arguments:** `rtol`, `atol`: optimistix's Cauchy termination (on the step; default
    `None`: :data:`STEP_TOL` of the method, 1e-7 for Newton, 1e-10 for the others);
    `residual_tol`: the largest accepted max-norm of the scaled residual once Newton stops,
    checked independently (optimistix does not look at the residual itself);
    `mu_tol`: the largest accepted `|mu|` (the unfolding unknown, 0 on true solutions of
    `eq:auto-BVP`: a converged point with a larger one solves the relaxed problem only);
    `max_steps`: Newton iteration limit; `method`: `"newton"` (default),
    `"chord"` (`optx.Chord`: the Jacobian once, at the guess, then one residual evaluation
    and one triangular solve per step; for re-solves from a very near solution, where a
    Jacobian costs ~10-20 residuals; from 1e-3 away in `beta_n` near the ridge threshold
    it did not converge: ``benchmarks/solve.py``) or `"levenberg-marquardt"`
    (damped, for poor guesses); `linear_solver`: the Newton and chord steps' linear solve,
    `"dense"` (LU of the dense Jacobian, `O(M^3)`), `"block"` (the structured QR of
    :mod:`solvers.block_linear`, `O(M)` time and memory, no size limit) or `"auto"`
    (default: dense up to :data:`BLOCK_FROM_SEGMENTS` segments, block above);
    Levenberg-Marquardt always solves densely.
    """

    rtol: float | None = eqx.field(static=True, default=None)
    atol: float | None = eqx.field(static=True, default=None)
    residual_tol: float = eqx.field(static=True, default=1e-8)
    mu_tol: float = eqx.field(static=True, default=1e-4)
    max_steps: int = eqx.field(static=True, default=40)
    method: str = eqx.field(static=True, default="newton")
    linear_solver: str = eqx.field(static=True, default="auto")

    def __check_init__(self):
        for name in ("rtol", "atol", "residual_tol", "mu_tol"):
            v = getattr(self, name)
            if v is None and name in ("rtol", "atol"):
                continue
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}.")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be an integer >= 1, got {self.max_steps!r}.")
        if self.method not in ("newton", "chord", "levenberg-marquardt"):
            raise ValueError(f"method must be 'newton', 'chord' or 'levenberg-marquardt', got {self.method!r}.")
        linear_route(self.linear_solver, 2)  # raises on an unknown one

    def route(self, num_segments: int) -> str:
        """`"dense"` or `"block"` for `num_segments` segments (Levenberg-Marquardt: dense)."""
        return "dense" if self.method == "levenberg-marquardt" else linear_route(self.linear_solver, num_segments)

    def solver(self, num_segments: int = 2):
        rtol = STEP_TOL[self.method] if self.rtol is None else self.rtol
        atol = STEP_TOL[self.method] if self.atol is None else self.atol
        kw = {"linear_solver": BlockShooting(num_segments)} if self.route(num_segments) == "block" else {}
        if self.method == "newton":
            return optx.Newton(rtol=rtol, atol=atol, **kw)
        if self.method == "chord":
            return optx.Chord(rtol=rtol, atol=atol, **kw)
        return optx.LevenbergMarquardt(rtol=rtol, atol=atol)


class RingSolution(eqx.Module):
    """A solution of the ring BVP (or a failed attempt, flagged by `result`).

    **Attributes:** `params`; `family` (which periodicity condition was relaxed);
    `z` (shooting unknowns); `nodes` `(M, 17)`; `mu` (unfolding unknown, ~0 on true
    solutions); `s` `(K,)` and `X` `(K, 17)` on a uniform grid of `[0, 2 pi)`;
    `I_r`, `I_c` (`eq:auto-buckling-indicators`); `energy`; `residual_norm` (max-norm of
    the scaled residual); `iterations`; `beta_min`; `result` (:class:`RESULTS`);
    `shooting` (the discretisation).
    """

    params: RingParameters
    z: jax.Array
    nodes: jax.Array
    mu: jax.Array
    s: jax.Array
    X: jax.Array
    I_r: jax.Array
    I_c: jax.Array
    energy: jax.Array
    residual_norm: jax.Array
    iterations: jax.Array
    beta_min: jax.Array
    result: RESULTS
    shooting: Shooting  # its `pieces` is traced (solvers.shooting.Shooting)
    family: jax.Array  # one-hot weights, shooting.family_code

    @property
    def family_name(self) -> str:
        return FAMILIES[int(jnp.argmax(self.family))]

    @property
    def beta(self):
        return self.X[:, st.BETA]

    @property
    def converged(self) -> bool:
        """Python bool (concrete solutions only)."""
        return bool(self.result == RESULTS.successful)

    @property
    def reason(self) -> str:
        """The failure message, `""` on success (concrete solutions only)."""
        return RESULTS[self.result]


def circle_guess(params: RingParameters, shooting: Shooting):
    """The circular state at the shooting nodes, `(M, 17)`."""
    return circle_nodes(params, shooting)


def mode_guess(params: RingParameters, shooting: Shooting, family: Family, n: int, amplitude: float):
    r"""Circular state plus `amplitude` times the linear mode of wavenumber `n` (sec. 5):

    - ridge (pure bending, `eq:strainIncrements-II-DiffEq`): $\hat\beta = a\cos ns$,
      so $\beta'(0) = 0$ (phase condition);
    - centerline (pure twist, `eq:eigenvalueProblemCenterline`): $\hat\psi_I = a\sin ns$,
      $\hat\Omega_{III} = a(n^2 - 1)\sin ns$ (`eq:strainIncrements-III-v2`), $\Omega_{III}(0) = 0$.

    Only the scalar fields are perturbed; Newton corrects the frame and position.
    """
    nodes = circle_nodes(params, shooting)
    s = segment_starts(shooting)
    if family == "ridge":
        beta = params.beta0 + amplitude * jnp.cos(n * s)
        beta_pp = -amplitude * n**2 * jnp.cos(n * s)
        Om2 = omega_II_from_beta(beta, params.kappa_g)
        nodes = nodes.at[:, st.BETA].set(beta)
        nodes = nodes.at[:, st.BETA_P].set(-amplitude * n * jnp.sin(n * s))
        # the multiplier that keeps the ridge balanced to first order,
        # eq:linearizedCaseEliminateLambdaPlus
        nodes = nodes.at[:, st.LAMBDA_P].set(
            lambda_plus_nearly_circular(Om2, beta, beta_pp, params.kappa_g, params.ridge))
    elif family == "centerline":
        nodes = nodes.at[:, st.OMEGA_III].add(amplitude * (n**2 - 1) * jnp.sin(n * s))
    else:
        raise ValueError(f"family must be 'ridge' or 'centerline', got {family!r}.")
    return nodes


def _outcome(opt_result, finite, beta_min, res_norm, mu, newton):
    """Map the optimistix result and our own checks to one :class:`RESULTS` value."""
    r = RESULTS.where(jnp.abs(mu) > newton.mu_tol, RESULTS.unfolding_nonzero, RESULTS.successful)
    r = RESULTS.where(res_norm > newton.residual_tol, RESULTS.not_converged, r)
    r = RESULTS.where(opt_result == optx.RESULTS.singular, RESULTS.singular_jacobian, r)
    r = RESULTS.where(opt_result == optx.RESULTS.nonlinear_max_steps_reached, RESULTS.max_steps_reached, r)
    r = RESULTS.where(beta_min < BETA_EDGE, RESULTS.beta_reached_zero, r)
    return RESULTS.where(finite, r, RESULTS.nonfinite)


@export_jit
def _solve(params, z0, shooting, family, newton, points_per_segment):
    _TRACES["solve"] += 1
    fn = lambda z, p: shooting_residual(z, p, shooting, family)
    sol = optx.root_find(fn, newton.solver(shooting.num_segments), z0, params, max_steps=newton.max_steps, throw=False)
    z = sol.value
    F = fn(z, params)
    res_norm = jnp.max(jnp.abs(F))
    x = shooting.unpack(z, params)
    nodes, mu = x.nodes, x.mu
    s, X = postprocess.dense_states(shooting, nodes, params, points_per_segment)
    finite = jnp.all(jnp.isfinite(X)) & jnp.isfinite(res_norm)
    beta_min = jnp.min(X[:, st.BETA])
    beta_min = jnp.where(jnp.isfinite(beta_min), beta_min, nodes[0, st.BETA])
    I_r, I_c = postprocess.indicators(X)
    result = _outcome(sol.result, finite, beta_min, res_norm, mu, newton)
    return RingSolution(
        params=params, z=z, nodes=nodes, mu=mu, s=s, X=X, I_r=I_r, I_c=I_c,
        energy=postprocess.total_energy(X, params), residual_norm=res_norm,
        iterations=sol.stats["num_steps"], beta_min=beta_min, result=result,
        shooting=shooting, family=family,
    )


def _initial_nodes(params, guess, seed, n, amplitude, family, shooting):
    if guess is None:
        if seed in (None, "none"):
            return circle_guess(params, shooting)
        return mode_guess(params, shooting, seed, n, amplitude)
    if isinstance(guess, RingSolution):
        guess = guess.nodes
    guess = np.asarray(guess)
    if guess.shape != (shooting.num_segments, st.STATE_SIZE):
        raise ValueError(
            f"guess must have shape (num_segments, 17) = ({shooting.num_segments}, 17) (the state at "
            f"the segment starts), got {guess.shape}. Pass a RingSolution of the same Shooting, or "
            f"resample it."
        )
    if not np.all(np.isfinite(guess)):
        raise ValueError("guess contains non-finite values (inf/NaN).")
    return jnp.asarray(guess, dtype=float)


def solve_ring(
    params: RingParameters,
    guess=None,
    *,
    seed: Seed | None = None,
    n: int = 2,
    amplitude: float = 0.05,
    family: Family | None = None,
    shooting: Shooting | None = None,
    newton: NewtonOptions = NewtonOptions(),
    points_per_segment: int = 8,
    throw: bool = True,
) -> RingSolution:
    """Solve the ring BVP by multiple shooting and Newton.

    **Arguments:**

    - `params`: :class:`RingParameters` (`Kr_bar`, `beta0`, `beta_n`).
    - `guess`: `None` (then `seed` decides), a previous :class:`RingSolution` or an array of
      the states at the segment starts, `(M, 17)`.
    - `seed`: `"none"` (circular state), `"ridge"` or `"centerline"` (circle plus
      `amplitude` times the linear mode of wavenumber `n`, :func:`mode_guess`).
    - `family`: which periodicity condition is relaxed to balance the phase condition
      (default: the seed's family; `"ridge"` for the circle).
    - `shooting`: :class:`Shooting` (default: `Tsit5`, 8 fixed steps per segment,
      `default_num_segments(Kr_bar)` segments).
    - `newton`: :class:`NewtonOptions`; `points_per_segment`: output grid density.
    - `throw`: raise `RuntimeError` with the reason when the solve fails.

    **Returns:** :class:`RingSolution`.

    **Raises:** `ValueError` for bad input (before any compilation); `RuntimeError` on a
    failed solve when `throw=True`.
    """
    check_x64()
    if seed not in (None, "none", "ridge", "centerline"):
        raise ValueError(f"seed must be 'none', 'ridge' or 'centerline', got {seed!r}.")
    if guess is None and seed in ("ridge", "centerline"):
        from .._validation import check_finite, check_n

        check_n(n)
        check_finite("amplitude", amplitude)
    if family is None:
        family = seed if seed in ("ridge", "centerline") else (
            guess.family_name if isinstance(guess, RingSolution) else "ridge")
    family_code(family)  # raises on an unknown family
    if shooting is None:
        shooting = guess.shooting if isinstance(guess, RingSolution) else Shooting(
            num_segments=default_num_segments(float(params.Kr_bar)))
    if newton.route(shooting.num_segments) == "dense":
        check_dense_size(shooting)
    if not isinstance(points_per_segment, int) or points_per_segment < 1:
        raise ValueError(f"points_per_segment must be an integer >= 1, got {points_per_segment!r}.")
    nodes0 = _initial_nodes(params, guess, seed, int(n), amplitude, family, shooting)
    z0 = shooting.pack(nodes0, params)
    sol = _solve(params, z0, shooting, family_code(family), newton, points_per_segment)
    if throw and not sol.converged:
        raise RuntimeError(
            f"solve_ring failed: {sol.reason} (residual {float(sol.residual_norm):.3e}, "
            f"{int(sol.iterations)} Newton steps, beta_min {float(sol.beta_min):.3e})."
        )
    return sol


def solution_derivatives(params: RingParameters, guess, *, family: Family = "ridge",
                         shooting: Shooting | None = None, newton: NewtonOptions = NewtonOptions(),
                         outputs=("I_r", "I_c", "energy")):
    """Derivatives of solution outputs with respect to `(Kr_bar, beta0, beta_n)` by the
    implicit function theorem through the root find (`optx.ImplicitAdjoint`), in forward
    mode (`jax.jacfwd`; reverse mode cannot pass the ForwardMode diffrax solves).

    Blows up at folds and bifurcations, where the Jacobian is singular: to fit a fold or a
    threshold, differentiate the augmented system that defines it instead.

    **Returns:** `dict` output name -> array `(3,)` (or `(..., 3)`), in the order
    `(Kr_bar, beta0, beta_n)`.
    """
    if isinstance(guess, RingSolution):
        shooting = shooting or guess.shooting
        guess = guess.nodes
    shooting = shooting or Shooting(num_segments=default_num_segments(float(params.Kr_bar)))
    z0 = shooting.pack(jnp.asarray(guess), params)

    def outs(theta):
        p = RingParameters(theta[0], theta[1], theta[2])  # tracers: range checks skipped
        sol = _solve(p, z0, shooting, family_code(family), newton, 8)
        return {k: getattr(sol, k) for k in outputs}

    theta = jnp.stack([params.Kr_bar, params.beta0, params.beta_n])
    return jax.jacfwd(outs)(theta)
