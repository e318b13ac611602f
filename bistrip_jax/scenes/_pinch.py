r"""Pinch test of a short bistrip segment, sec. 6.2 ("Measuring the ridge stiffness").

**Model.** A short segment of a bistrip (ridge length `L`, flap width `w`) is pinched by
equal and opposite forces at the free edges (the "tips") of its two flaps.  Nothing varies
along the ridge, so each cross-section is a planar problem: two inextensible elastica
flaps of length `w` and bending modulus `D = B / w` per unit ridge length (sec. 2,
`B = w D`), joined at the ridge by the elastic hinge `Q_r` of sec. 3.3
(`eq:ridgeConstitutiveLaw`, `eq:linearRidgeConstitutiveLaw`).  All forces and moments below
are carried by a length `w` of ridge (a per-unit-length quantity times `w`).

**Units.** Lengths in units of `w`, forces in units of `B / w**2`, moments in units of
`B / w` (so `B = 1`, `w = 1`).  Then the only parameters are

- `Kr_hat = w**2 Kr / B` (the paper's $\hat K_r$; `Kr_bar = (r0 / w)**2 Kr_hat`),
- the natural half ridge angle `beta_n` (or, for a non-linear hinge, the whole law
  $\hat Q_r = w^2 Q_r / B$ given as an :class:`~bistrip_jax.model._ridge.AbstractRidgeLaw` in
  these units; `LinearRidge(Kr=Kr_hat, beta_n=beta_n)` is the linear law),

and the load is `f_hat = f w**2 / B`, with `f` the pinching force on a ridge length `w`
(equivalently `f_hat = p w**3 / B = p w**2 / D` for a force `p` per unit ridge length, or
`F w**3 / (B L)` for a total force `F` on a segment of ridge length `L`).

**Geometry** (figure: `docs/figures/pinch_geometry.png`, text: `docs/pinch.md`).  The
ridge is the origin of the cross-section plane `(x, y)`; `x` runs along the symmetry
(bisector) plane of the two flaps, into the opening of the V, `y` across it.  The upper
flap is the curve `r(S) = (X(S), Y(S))`, `0 <= S <= 1` (arc length from the ridge), with
tangent `(cos theta(S), sin theta(S))`; the lower flap is its mirror image `y -> -y`.

- `theta0 = theta(0)`: the angle between a flap (at the ridge) and the symmetry plane,
  `theta0 = pi/2 - beta` with `beta` the half ridge angle of the paper; the dihedral angle
  between the flaps at the ridge is `2 theta0 = pi - 2 beta` and the hinge's turning angle
  is `2 beta = pi - 2 theta0`.
- `phi`: the angle at the ridge between the segments ridge -> tip of the two flaps,
  `phi = 2 atan2(Y(1), X(1))`.  With straight flaps `phi = 2 theta0`; bent flaps give
  `phi < 2 theta0`.  `phi <= 0` means the tips have met or crossed the symmetry plane
  (interpenetration, outside the model's physical range: reported, not prevented).

**Load and sign.** The tip of the upper flap carries the force `(0, -f_hat)`, the lower
one `(0, +f_hat)`: `f_hat > 0` pushes the tips towards each other (pinching, it closes the
dihedral); `f_hat < 0` pulls them apart.  The pair is collinear, so the segment as a whole
is in equilibrium.

**Equations.** The internal force in the upper flap is `n = (0, -f_hat)` (force balance),
the bending moment is `m = theta'` (`B = 1`), and moment balance `m' + t x n = 0` gives the
planar elastica

    theta''(S) = f_hat cos(theta(S)),      X' = cos theta,  Y' = sin theta,
    theta(0) = theta0,   theta'(1) = 0      (free tip: a point force and no moment),

and the hinge balance at the ridge (stationarity of the energy
`U_r(beta) + 2 int_0^1 theta'^2 / 2 dS + 2 f_hat Y(1)` with respect to `theta0`, using
`dU_r/dbeta = 2 Q_r`, sec. 3.3):

    theta'(0) = -Q_hat_r(2 beta) = -Q_hat_r(pi - 2 theta0)
              = -Kr_hat (2 beta - 2 beta_n)                  (linear law).

Each flap's root moment per unit ridge length `D theta_s(0) = (B / w) theta_s(0)` balances
the hinge moment per unit ridge length `Q_r`: both flaps load the hinge, but the hinge
energy is counted once and its work is `2 delta beta Q_r`, so the factor is one (not two)
per flap.  Integrating moment balance from the root to the tip gives the exact identity
`Q_hat_r = f_hat X(1)` (hinge moment = force times its lever arm), which the tests check.

**Numerics.** Shooting on the single unknown `theta0`: integrate the initial-value problem
from `S = 0` (`theta'(0)` given by the hinge law) with diffrax (Tsit5 on a fixed grid of
`num_steps` steps, so outputs are smooth functions of the parameters) and find the root of
`theta'(1) = 0` with :class:`optimistix.Newton`.  Derivatives with respect to `Kr_hat`,
`beta_n`, `f_hat` come from the implicit function theorem (optimistix `ImplicitAdjoint`).
The default diffrax adjoint is :class:`diffrax.DirectAdjoint`, which supports both forward
(`jax.jacfwd`, needed by Newton and by Levenberg--Marquardt) and reverse (`jax.grad`)
mode; `diffrax.ForwardMode()` is a forward-only alternative (`jax.grad` through it fails:
reverse mode through a while loop).

**Closed forms** used as checks (derivation in `docs/pinch.md`), with
`theta_n = pi/2 - beta_n`:

- small load: `d theta0/d f_hat = -sin(beta_n) / (2 Kr_hat)` and
  `d phi/d f_hat = -sin(beta_n) (1/Kr_hat + 2/3)` at `f_hat = 0`, so the curve
  `(theta0, phi)` leaves the rest point `(theta_n, 2 theta_n)` with slope
  `d phi / d theta0 = 2 + 4 Kr_hat / 3`;
- rigid hinge (`Kr_hat -> oo`): `theta0 = theta_n` and the flap is a cantilever with a tip
  load `f_hat` at angle `theta_n` to it: tip rotation `-f_hat cos(theta_n) / 2` for small load;
- soft hinge (`Kr_hat -> 0` with `g = f_hat / Kr_hat` fixed): the flaps stay straight
  (`phi = 2 theta0 + O(f_hat)`) and rotate until `2 (theta_n - theta0) = g cos(theta0)`.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from .._config import check_x64
from .._validation import check_beta_n, check_finite, check_positive
from ..model._ridge import AbstractRidgeLaw, LinearRidge

__all__ = [
    "PinchShooting",
    "PinchSolution",
    "solve_pinch",
    "pinch_outputs",
    "pinch_curve",
    "pinch_shape",
    "pinch_linear_response",
]


class PinchShooting(eqx.Module):
    """Shooting algorithm for the pinch scene (one unknown, `theta0`).

    **Arguments:**

    - `num_steps`: fixed number of Tsit5 steps on `0 <= S <= 1` (static).  The global error
      falls as `num_steps**-5`; with 64 steps the error on `phi` is below 1e-9 at
      `Kr_hat = 4, beta_n = 0.5, f_hat = 3` (`tests/test_pinch.py::test_grid_convergence`).
    - `rtol`, `atol`: Newton tolerances on `theta0` (radians) and on the scaled residual.
    - `max_newton_steps`: Newton iteration cap (static).
    - `adjoint`: diffrax adjoint; `DirectAdjoint()` (forward and reverse mode) or
      `ForwardMode()` (forward only).
    """

    num_steps: int = eqx.field(static=True, default=64)
    rtol: float = eqx.field(static=True, default=1e-12)
    atol: float = eqx.field(static=True, default=1e-12)
    max_newton_steps: int = eqx.field(static=True, default=64)
    adjoint: diffrax.AbstractAdjoint = diffrax.DirectAdjoint()

    def __check_init__(self):
        if not (isinstance(self.num_steps, int) and self.num_steps >= 1):
            raise ValueError(f"num_steps must be an integer >= 1, got {self.num_steps!r}.")
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError(
                f"rtol and atol must be > 0, got rtol={self.rtol!r}, atol={self.atol!r}."
            )
        if not (isinstance(self.max_newton_steps, int) and self.max_newton_steps >= 1):
            raise ValueError(
                f"max_newton_steps must be an integer >= 1, got {self.max_newton_steps!r}."
            )


class PinchSolution(eqx.Module):
    """Equilibrium of the pinch scene (units of the module docstring).

    - `theta0`: flap angle to the symmetry plane at the ridge, `pi/2 - beta`.
    - `phi`: angle between the segments ridge -> tip of the two flaps.
    - `beta`: half ridge angle, `pi/2 - theta0`.
    - `kappa0`: flap curvature at the root, `theta'(0) = -Q_hat_r(2 beta)`.
    - `tip`: `(X(1), Y(1))` of the upper flap, shape `(..., 2)`.
    - `tip_angle`: `theta(1)`.
    - `tip_residual`: `theta'(1)` at the returned `theta0` (should be ~0).
    - `result`: :class:`optimistix.RESULTS` of the Newton solve.
    - `num_steps`: Newton steps taken.
    """

    theta0: Float[Array, "..."]
    phi: Float[Array, "..."]
    beta: Float[Array, "..."]
    kappa0: Float[Array, "..."]
    tip: Float[Array, "... 2"]
    tip_angle: Float[Array, "..."]
    tip_residual: Float[Array, "..."]
    result: optx.RESULTS
    num_steps: Array


def _rhs(S, y, f_hat):
    """Planar elastica with a tip force `(0, -f_hat)`: `y = (theta, theta', X, Y)`."""
    del S
    theta, kappa = y[0], y[1]
    return jnp.stack([kappa, f_hat * jnp.cos(theta), jnp.cos(theta), jnp.sin(theta)])


def _integrate(theta0, law, f_hat, solver: PinchShooting, ts=None):
    """State at the tip `S = 1` for a given root angle `theta0`, or at the arc lengths
    `ts` when given."""
    kappa0 = -law.moment(jnp.pi - 2.0 * theta0)
    zero = jnp.zeros_like(theta0)
    y0 = jnp.stack([theta0, kappa0, zero, zero])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_rhs),
        diffrax.Tsit5(),
        t0=0.0,
        t1=1.0,
        dt0=1.0 / solver.num_steps,
        y0=y0,
        args=f_hat,
        stepsize_controller=diffrax.ConstantStepSize(),
        saveat=diffrax.SaveAt(t1=True) if ts is None else diffrax.SaveAt(ts=ts),
        max_steps=solver.num_steps,
        adjoint=solver.adjoint,
    )
    return sol.ys[-1] if ts is None else sol.ys


def _hinge_stiffness(law, theta):
    """`|d Q_hat_r / d(2 beta)|` at `2 beta = pi - 2 theta` (residual scaling only)."""
    _, dq = jax.jvp(law.moment, (jnp.pi - 2.0 * theta,), (jnp.ones_like(theta),))
    return jnp.abs(dq)


def _default_guess(law, f_hat):
    """Initial `theta0` from the small-load response (closed form, module docstring)."""
    if isinstance(law, LinearRidge):
        beta_n = jnp.asarray(law.beta_n, dtype=float)
        Kr = jnp.asarray(law.Kr, dtype=float)
        # Linear response -f sin(beta_n) / (2 Kr), with the lever arm capped so a soft hinge
        # does not start Newton far outside (0, pi).
        return jnp.pi / 2 - beta_n - f_hat * jnp.sin(beta_n) / (2.0 * Kr + jnp.abs(f_hat))
    raise ValueError(
        f"solve_pinch needs `theta0_init` for a ridge law of type {type(law).__name__} "
        "(the default guess is only known for LinearRidge)."
    )


def _solve(law, f_hat, theta0_init, solver: PinchShooting) -> PinchSolution:
    """Unjitted, unchecked core (vmappable); never throws."""
    f_hat = jnp.asarray(f_hat, dtype=float)
    # Scale the residual theta'(1) by 1 + 2 Q_r' so its size does not grow with Kr_hat
    # (d theta'(1) / d theta0 ~ 2 Kr_hat for a stiff hinge); a constant, not differentiated.
    scale = jax.lax.stop_gradient(1.0 + 2.0 * _hinge_stiffness(law, theta0_init))

    def residual(theta0, args):
        law_, f_ = args
        return _integrate(theta0, law_, f_, solver)[1] / scale

    sol = optx.root_find(
        residual,
        optx.Newton(rtol=solver.rtol, atol=solver.atol),
        theta0_init,
        args=(law, f_hat),
        max_steps=solver.max_newton_steps,
        throw=False,
    )
    theta0 = sol.value
    yt = _integrate(theta0, law, f_hat, solver)
    tip = yt[2:4]
    # A NaN anywhere (e.g. a singular Newton step) is a failure even if Newton says otherwise.
    bad = ~jnp.isfinite(theta0) | ~jnp.all(jnp.isfinite(yt))
    result = optx.RESULTS.where(bad, optx.RESULTS.nonlinear_divergence, sol.result)
    return PinchSolution(
        theta0=theta0,
        phi=2.0 * jnp.arctan2(tip[1], tip[0]),
        beta=jnp.pi / 2 - theta0,
        kappa0=-law.moment(jnp.pi - 2.0 * theta0),
        tip=tip,
        tip_angle=yt[0],
        tip_residual=yt[1],
        result=result,
        num_steps=sol.stats["num_steps"],
    )


def _check_inputs(Kr_hat=None, beta_n=None, f_hat=None):
    check_x64()
    if Kr_hat is not None:
        check_positive("Kr_hat", Kr_hat)
    if beta_n is not None:
        check_beta_n(beta_n)
    if f_hat is not None:
        check_finite("f_hat", f_hat)


@eqx.filter_jit
def _solve_jit(law, f_hat, theta0_init, solver, throw):
    sol = _solve(law, f_hat, theta0_init, solver)
    if throw:
        theta0 = sol.result.error_if(sol.theta0, sol.result != optx.RESULTS.successful)
        sol = eqx.tree_at(lambda s: s.theta0, sol, theta0)
    return sol


def solve_pinch(
    law: AbstractRidgeLaw,
    f_hat: Float[ArrayLike, ""],
    solver: PinchShooting = PinchShooting(),
    *,
    theta0_init: Float[ArrayLike, ""] | None = None,
    throw: bool = True,
) -> PinchSolution:
    r"""Equilibrium of the pinch test for one load, sec. 6.2.

    Solves `theta'' = f_hat cos(theta)`, `theta'(0) = -Q_hat_r(pi - 2 theta0)`,
    `theta'(1) = 0` (module docstring) by shooting on `theta0`.

    **Arguments:**

    - `law`: the hinge law $\hat Q_r$ in the scene's units (moment per ridge length `w` in
      units of `B / w`), e.g. `LinearRidge(Kr=Kr_hat, beta_n=beta_n)`.
    - `f_hat`: dimensionless pinching force `f w**2 / B` (> 0 pushes the tips together).
    - `solver`: a :class:`PinchShooting`.
    - `theta0_init`: initial guess for `theta0` (radians); required for a law other than
      `LinearRidge`.
    - `throw`: raise at run time if Newton fails (use `False` under `vmap`).

    **Returns:** a :class:`PinchSolution` (scalar fields).

    **Raises:** `ValueError` for a non-finite `f_hat`, `Kr_hat <= 0` or a non-finite
    `beta_n` (concrete inputs), or a missing `theta0_init`; a runtime error (via
    `eqx.error_if`) if `throw` and Newton fails.
    """
    _check_inputs(f_hat=f_hat)
    if isinstance(law, LinearRidge):
        _check_inputs(Kr_hat=law.Kr, beta_n=law.beta_n)
    f_hat = jnp.asarray(f_hat, dtype=float)
    if theta0_init is None:
        theta0_init = _default_guess(law, f_hat)
    else:
        check_finite("theta0_init", theta0_init)
    theta0_init = jnp.asarray(theta0_init, dtype=float)
    return _solve_jit(law, f_hat, theta0_init, solver, throw)


def _outputs(Kr_hat, beta_n, f_hat, solver):
    law = LinearRidge(Kr=Kr_hat, beta_n=beta_n)
    sol = _solve(law, f_hat, _default_guess(law, f_hat), solver)
    return sol.theta0, sol.phi, sol.result


@eqx.filter_jit
def _outputs_jit(Kr_hat, beta_n, f_hat, solver):
    theta0, phi, result = _outputs(Kr_hat, beta_n, f_hat, solver)
    theta0 = result.error_if(theta0, result != optx.RESULTS.successful)
    return theta0, phi


def pinch_outputs(
    Kr_hat: Float[ArrayLike, ""],
    beta_n: Float[ArrayLike, ""],
    f_hat: Float[ArrayLike, ""],
    solver: PinchShooting = PinchShooting(),
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    r"""Measured angles `(theta0, phi)` of the pinch test with a linear hinge, sec. 6.2.

    Differentiable in all three arguments by `jax.jacfwd`, and by `jax.grad` with the
    default `DirectAdjoint` (module docstring).

    **Arguments:** `Kr_hat`: `w**2 Kr / B > 0`; `beta_n`: natural half ridge angle,
    radians; `f_hat`: dimensionless pinching force; `solver`: a :class:`PinchShooting`.

    **Returns:** `(theta0, phi)` in radians.

    **Raises:** `ValueError` for bad concrete inputs; a runtime error if Newton fails.
    """
    _check_inputs(Kr_hat, beta_n, f_hat)
    return _outputs_jit(
        jnp.asarray(Kr_hat, dtype=float),
        jnp.asarray(beta_n, dtype=float),
        jnp.asarray(f_hat, dtype=float),
        solver,
    )


@eqx.filter_jit
def _curve_jit(Kr_hat, beta_n, forces, solver):
    return jax.vmap(_outputs, in_axes=(None, None, 0, None))(Kr_hat, beta_n, forces, solver)


def pinch_curve(
    Kr_hat: Float[ArrayLike, ""],
    beta_n: Float[ArrayLike, ""],
    forces: Float[ArrayLike, " n"],
    solver: PinchShooting = PinchShooting(),
) -> tuple[Float[Array, " n"], Float[Array, " n"], optx.RESULTS]:
    r"""The paper's parametric curve `f -> (theta0(Kr_hat, f), phi(Kr_hat, f))`, sec. 6.2.

    Batched over `forces` with `vmap`; one compilation per number of forces, none per
    parameter value.

    **Arguments:** `Kr_hat > 0`; `beta_n` (radians); `forces`: 1-d array of `f_hat`;
    `solver`: a :class:`PinchShooting`.

    **Returns:** `(theta0, phi, result)`, each of shape `(n,)`; `result` holds one
    :class:`optimistix.RESULTS` per force (no exception: check
    `result == optx.RESULTS.successful`).

    **Raises:** `ValueError` for bad concrete inputs or `forces` not 1-d.
    """
    _check_inputs(Kr_hat, beta_n, forces)
    forces = jnp.asarray(forces, dtype=float)
    if forces.ndim != 1:
        raise ValueError(f"forces must be a 1-d array, got shape {forces.shape}.")
    return _curve_jit(
        jnp.asarray(Kr_hat, dtype=float), jnp.asarray(beta_n, dtype=float), forces, solver
    )


@eqx.filter_jit
def _shape_jit(law, f_hat, theta0, num_points, solver):
    return _integrate(theta0, law, f_hat, solver, ts=jnp.linspace(0.0, 1.0, num_points))[:, 2:4]


def pinch_shape(
    law: AbstractRidgeLaw,
    f_hat: Float[ArrayLike, ""],
    num_points: int = 65,
    solver: PinchShooting = PinchShooting(),
    *,
    theta0_init: Float[ArrayLike, ""] | None = None,
) -> Float[Array, "num_points 2"]:
    r"""Centerline `(X(S), Y(S))` of the upper flap at equilibrium (sec. 6.2), for plots.

    **Arguments:** as :func:`solve_pinch`; `num_points >= 2` samples of `S` in `[0, 1]`.

    **Returns:** an array of shape `(num_points, 2)`; the lower flap is `(X, -Y)`.

    **Raises:** as :func:`solve_pinch`, and `ValueError` for `num_points < 2`.
    """
    if not (isinstance(num_points, int) and num_points >= 2):
        raise ValueError(f"num_points must be an integer >= 2, got {num_points!r}.")
    sol = solve_pinch(law, f_hat, solver, theta0_init=theta0_init, throw=True)
    return _shape_jit(law, jnp.asarray(f_hat, dtype=float), sol.theta0, num_points, solver)


def pinch_linear_response(
    Kr_hat: Float[ArrayLike, "..."], beta_n: Float[ArrayLike, "..."]
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    r"""Small-load slopes `(d theta0/d f_hat, d phi/d f_hat)` at `f_hat = 0`, closed form.

    Linear beam (`theta = theta0 + f cos(theta_n) (S**2/2 - S)`) plus hinge compliance
    (`theta'(0) = 2 Kr_hat (theta0 - theta_n)`), `theta_n = pi/2 - beta_n`; derivation in
    `docs/pinch.md`.

    **Arguments:** `Kr_hat > 0`; `beta_n`: radians.

    **Returns:** `(-sin(beta_n) / (2 Kr_hat), -sin(beta_n) (1 / Kr_hat + 2 / 3))`.

    **Raises:** `ValueError` for `Kr_hat <= 0` or a non-finite `beta_n`.
    """
    _check_inputs(Kr_hat, beta_n)
    Kr_hat = jnp.asarray(Kr_hat, dtype=float)
    s = jnp.sin(jnp.asarray(beta_n, dtype=float))
    return -s / (2.0 * Kr_hat), -s * (1.0 / Kr_hat + 2.0 / 3.0)

