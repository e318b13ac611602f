r"""Fit of the ridge stiffness to pinch-test measurements, sec. 6.2.

The paper measured, for several unknown-to-the-model loads, the dihedral variable
`theta0 = pi/2 - beta` and the tip angle `phi` (geometry in
:mod:`bistrip_jax.scenes._pinch` and `docs/pinch.md`), and read `Kr_hat = w**2 Kr / B` off
the simulated curve `f -> (theta0(Kr_hat, f), phi(Kr_hat, f))` the points lay on.  Here the
same idea is a least-squares problem: the loads `f_i` are nuisance unknowns, one per point,
and

    min over (log Kr_hat, [beta_n], f_1..f_m) of
        sum_i (theta0_i - theta0(f_i))**2 + (phi_i - phi(f_i))**2,

solved with :class:`optimistix.LevenbergMarquardt`.  Its Jacobian is forward-mode
(`jax.linearize`) through the implicit derivative of the shooting solve.  `Kr_hat` is
fitted as `log Kr_hat` (positive by construction).  The reported standard errors are
`sqrt(diag(sigma**2 (J^T J)**-1))` with `sigma**2 = RSS / (2 m - p)` (`2 m` residuals,
`p` unknowns), the marginal error of `log Kr_hat` propagated to `Kr_hat` by the delta method
(`se(Kr_hat) = Kr_hat se(log Kr_hat)`).  Both angles are weighted equally (the same
measurement noise on each is assumed).

Departure from the paper: the paper fitted by eye; this fit also returns a standard error
and the loads.  The scale of the loads (`f_hat = f w**2 / B`) does not enter `Kr_hat`, so
the loads need not be measured.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from .._config import check_x64
from .._validation import check_finite, check_positive
from ..model._ridge import LinearRidge
from ..scenes._pinch import PinchShooting, _outputs, _solve
from ._least_squares import AbstractFit, fit_statistics

__all__ = ["PinchFit", "fit_pinch", "pinch_fit_objective", "kr_bar_from_kr_hat"]


class PinchFit(AbstractFit):
    """Result of :func:`fit_pinch` (angles in radians, loads as `f_hat = f w**2 / B`).

    - `Kr_hat`, `Kr_hat_se`: estimate and standard error (delta method from log).
    - `log_Kr_hat`, `log_Kr_hat_se`: the fitted unknown and its marginal standard error.
    - `beta_n`, `beta_n_se`: natural half ridge angle; `beta_n_se = 0` when it was fixed.
    - `forces`, `forces_se`: fitted loads `f_i` and their standard errors.
    - `theta0_model`, `phi_model`: the model's angles at the fitted loads.
    - the statistics of :class:`AbstractFit`: `residuals` (model minus data,
      `(theta0 residuals, phi residuals)` concatenated), `rss`, `residual_norm`, `sigma`
      (the estimated noise per angle), `covariance` over the unknowns
      `(log Kr_hat, [beta_n], f)`, `jac_condition`, `converged` (the inner solves: every
      shooting solve at the optimum), `result`, `num_steps`, `dof` (`2 m - p`).
    - `fit_beta_n` (static): whether `beta_n` was fitted.
    """

    Kr_hat: Float[Array, ""]
    Kr_hat_se: Float[Array, ""]
    log_Kr_hat: Float[Array, ""]
    log_Kr_hat_se: Float[Array, ""]
    beta_n: Float[Array, ""]
    beta_n_se: Float[Array, ""]
    forces: Float[Array, " m"]
    forces_se: Float[Array, " m"]
    theta0_model: Float[Array, " m"]
    phi_model: Float[Array, " m"]
    fit_beta_n: bool = eqx.field(static=True)

    def _inner_failure(self) -> str:
        if not bool(jnp.all(jnp.isfinite(jnp.diag(self.covariance)))):
            return ""  # singular
        return "a shooting solve failed at the optimum (no equilibrium found for some load)"


def kr_bar_from_kr_hat(
    Kr_hat: Float[ArrayLike, "..."], r0: Float[ArrayLike, "..."], w: Float[ArrayLike, "..."]
) -> Float[Array, "..."]:
    r"""`Kr_bar = (r0 / w)**2 Kr_hat`, sec. 6.2 (with `eq:dimensionlessRidgeStiffness`).

    **Arguments:** `Kr_hat`: `w**2 Kr / B`; `r0`: radius of the circular ring; `w`: flap
    width (same unit as `r0`).

    **Returns:** `Kr_bar = r0**2 Kr / B`.

    **Raises:** `ValueError` if `r0` or `w` is not finite and > 0, or `Kr_hat` is not.
    """
    check_positive("Kr_hat", Kr_hat)
    check_positive("r0", r0)
    check_positive("w", w)
    return (jnp.asarray(r0, dtype=float) / jnp.asarray(w, dtype=float)) ** 2 * jnp.asarray(
        Kr_hat, dtype=float
    )


def _unpack(z, beta_n_fixed, fit_beta_n):
    if fit_beta_n:
        return z[0], z[1], z[2:]
    return z[0], beta_n_fixed, z[1:]


def _model(z, beta_n_fixed, fit_beta_n, solver):
    log_Kr, beta_n, forces = _unpack(z, beta_n_fixed, fit_beta_n)
    return jax.vmap(_outputs, in_axes=(None, None, 0, None))(
        jnp.exp(log_Kr), beta_n, forces, solver
    )


def _residual_fn(fit_beta_n, solver):
    def residuals(z, args):
        theta0, phi, beta_n_fixed = args
        th, ph, _ = _model(z, beta_n_fixed, fit_beta_n, solver)
        return jnp.concatenate([th - theta0, ph - phi])

    return residuals


def _lm_residual_fn(fit_beta_n, solver):
    """The residuals with a `custom_jvp` that materialises the Jacobian by `jax.jacfwd`.

    Levenberg--Marquardt linearises its function once per step; a Jacobian materialised
    up front keeps that linear map a plain matrix product, so the optimiser never
    transposes or re-batches the implicit derivative of the shooting solves.
    """
    raw = _residual_fn(fit_beta_n, solver)

    @jax.custom_jvp
    def residuals(z, theta0, phi, beta_n_fixed):
        return raw(z, (theta0, phi, beta_n_fixed))

    @residuals.defjvp
    def _jvp(primals, tangents):
        z, theta0, phi, beta_n_fixed = primals
        dz, dtheta0, dphi, _ = tangents
        args = (theta0, phi, beta_n_fixed)
        r = raw(z, args)
        J = jax.jacfwd(raw)(z, args)
        return r, J @ dz - jnp.concatenate([dtheta0, dphi])

    return lambda z, args: residuals(z, *args)


@eqx.filter_jit
def _objective_jit(z, theta0, phi, beta_n_fixed, fit_beta_n, solver):
    r = _residual_fn(fit_beta_n, solver)(z, (theta0, phi, beta_n_fixed))
    return 0.5 * jnp.sum(r**2)


@eqx.filter_jit
def _fit_jit(z0, theta0, phi, beta_n_fixed, fit_beta_n, solver, rtol, atol, max_steps):
    fn = _residual_fn(fit_beta_n, solver)
    args = (theta0, phi, beta_n_fixed)
    sol = optx.least_squares(
        _lm_residual_fn(fit_beta_n, solver),
        optx.LevenbergMarquardt(rtol=rtol, atol=atol),
        z0,
        args=args,
        max_steps=max_steps,
        throw=False,
    )
    z = sol.value
    th, ph, inner = _model(z, beta_n_fixed, fit_beta_n, solver)
    r = jnp.concatenate([th - theta0, ph - phi])
    J = jax.jacfwd(fn)(z, args)
    inner_ok = jnp.all(inner == optx.RESULTS.successful)
    se, stats = fit_statistics(J, r, sol.result, inner_ok)
    log_Kr, beta_n, forces = _unpack(z, beta_n_fixed, fit_beta_n)
    if fit_beta_n:
        beta_n_se, forces_se = se[1], se[2:]
    else:
        beta_n_se, forces_se = jnp.zeros(()), se[1:]
    Kr = jnp.exp(log_Kr)
    return PinchFit(
        Kr_hat=Kr,
        Kr_hat_se=Kr * se[0],
        log_Kr_hat=log_Kr,
        log_Kr_hat_se=se[0],
        beta_n=jnp.asarray(beta_n, dtype=float),
        beta_n_se=beta_n_se,
        forces=forces,
        forces_se=forces_se,
        theta0_model=th,
        phi_model=ph,
        num_steps=sol.stats["num_steps"],
        fit_beta_n=fit_beta_n,
        **stats,
    )


def _check_data(theta0, phi, fit_beta_n):
    check_x64()
    theta0 = np.asarray(theta0, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if theta0.ndim != 1 or phi.ndim != 1 or theta0.shape != phi.shape:
        raise ValueError(
            "theta0 and phi must be 1-d arrays of the same length, got shapes "
            f"{theta0.shape} and {phi.shape}."
        )
    for name, a in (("theta0", theta0), ("phi", phi)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(
                f"{name} has non-finite values (NaN or inf) at rows {bad[:10].tolist()}; "
                "remove or fix those measurements."
            )
    m = theta0.shape[0]
    n_global = 2 if fit_beta_n else 1
    # 2 m residuals against m + n_global unknowns; need at least one degree of freedom.
    m_min = n_global + 1
    if m < m_min:
        raise ValueError(
            f"need at least {m_min} points to fit Kr_hat"
            + (" and beta_n" if fit_beta_n else "")
            + f" (each point adds one unknown load; 2 m residuals must exceed m + "
            f"{n_global} unknowns), got {m}."
        )
    if np.any((theta0 <= 0) | (theta0 >= np.pi)):
        raise ValueError(
            "theta0 must lie in (0, pi) radians (theta0 = pi/2 - beta, the flap angle to the "
            f"symmetry plane), got values in [{theta0.min()}, {theta0.max()}]; were the angles "
            "given in degrees?"
        )
    return theta0, phi


# Loads scanned by the initial guess; covers |tip rotation| up to ~1.5 rad.
_GUESS_FORCES = np.linspace(-2.0, 10.0, 49)
# A coarse, loose solver is enough for a starting point (the fit itself uses `solver`).
_GUESS_SOLVER = PinchShooting(num_steps=32, rtol=1e-8, atol=1e-8, max_newton_steps=16)
_RIGID = 1e9  # a hinge this stiff moves theta0 by f X / (2 Kr) < 1e-8 rad on the grid


@eqx.filter_jit
def _cantilever_table(theta0, forces, solver):
    """`phi` and `X(1)` of a flap clamped at each measured `theta0_i`, for each load.

    Given `theta0`, the flap is a cantilever whatever the hinge (the hinge only sets
    `theta0`), so this table needs no hinge parameter.
    """

    def one(th0, f):
        law = LinearRidge(Kr=jnp.asarray(_RIGID), beta_n=jnp.pi / 2 - th0)
        sol = _solve(law, f, th0, solver)
        ok = sol.result == optx.RESULTS.successful
        return jnp.where(ok, sol.phi, jnp.nan), sol.tip[0]

    return jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(theta0, forces)


def _initial_guess(theta0, phi, beta_n, forces_init, Kr_hat_init):
    """Unknowns from the data alone, without any hinge parameter.

    1. Loads: a flap clamped at the measured `theta0_i` is a cantilever, so `f_i` is the
       load whose cantilever tip angle gives the measured `phi_i` (interpolated in a table
       over `_GUESS_FORCES`).
    2. Hinge: the exact identity `Q_hat_r = f X(1)` (module docstring of
       :mod:`bistrip_jax.scenes._pinch`) gives the hinge moment of each point; a linear
       regression of it against the turning angle `pi - 2 theta0` gives `Kr_hat` (slope)
       and, when unknown, `beta_n` (intercept `-2 Kr_hat beta_n`).
    """
    table_phi, table_X = (np.asarray(a) for a in _cantilever_table(
        jnp.asarray(theta0), jnp.asarray(_GUESS_FORCES), _GUESS_SOLVER))
    grid = _GUESS_FORCES
    if forces_init is None:
        forces = np.empty_like(theta0)
        for i in range(theta0.shape[0]):
            d = table_phi[i] - phi[i]
            good = np.isfinite(d)
            k = int(np.argmin(np.where(good, np.abs(d), np.inf)))
            forces[i] = grid[k]
            # Linear interpolation towards the neighbour on the other side of the data.
            for j in (k - 1, k + 1):
                if 0 <= j < grid.size and good[j] and d[j] * d[k] < 0:
                    forces[i] = grid[k] + (grid[j] - grid[k]) * d[k] / (d[k] - d[j])
                    break
    else:
        forces = np.asarray(forces_init, dtype=float)
    X = np.array([np.interp(forces[i], grid, table_X[i]) for i in range(theta0.shape[0])])
    Q = forces * X  # hinge moment of each point
    turning = np.pi - 2.0 * theta0  # 2 beta
    if beta_n is None:
        A = np.stack([turning, np.ones_like(turning)], axis=1)
        (Kr, c), *_ = np.linalg.lstsq(A, Q, rcond=None)
        beta_n = float(-c / (2.0 * Kr)) if Kr > 0 else float(np.mean(turning) / 2)
    else:
        u = turning - 2.0 * beta_n
        Kr = float(np.sum(Q * u) / np.sum(u * u)) if np.sum(u * u) > 0 else -1.0
    if Kr_hat_init is None:
        Kr_hat_init = float(np.clip(Kr, 1e-3, 1e5)) if Kr > 0 else 1e3
    return math.log(Kr_hat_init), float(beta_n), forces


def fit_pinch(
    theta0: Float[ArrayLike, " m"],
    phi: Float[ArrayLike, " m"],
    *,
    beta_n: float | None = None,
    fit_beta_n: bool = False,
    Kr_hat_init: float | None = None,
    forces_init: Float[ArrayLike, " m"] | None = None,
    solver: PinchShooting = PinchShooting(),
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 200,
) -> PinchFit:
    r"""Fit `Kr_hat` (and optionally `beta_n`) to pinch measurements, sec. 6.2.

    The loads are unknown (module docstring); the measured angles are `theta0 = pi/2 - beta`
    and `phi` (geometry in :mod:`bistrip_jax.scenes._pinch`).

    **Arguments:**

    - `theta0`, `phi`: 1-d arrays of measured angles, radians, same length `m`.
    - `beta_n`: the natural half ridge angle if known (radians); with `fit_beta_n=True`
      it is the initial guess (default: from a linear regression of the data).
    - `fit_beta_n`: also fit `beta_n`.
    - `Kr_hat_init`: initial `Kr_hat` (default: from the small-load closed form).
    - `forces_init`: initial loads `f_hat` (default: from `phi - 2 theta0`).
    - `solver`: the :class:`~bistrip_jax.scenes._pinch.PinchShooting` for each equilibrium.
    - `rtol`, `atol`, `max_steps`: Levenberg--Marquardt settings.

    **Returns:** a :class:`PinchFit`.  A fit that did not converge comes back with
    `converged == False` and a `reason`; it is never reported as a success.

    **Raises:** `ValueError` for arrays of different or wrong shape, NaN or infinite
    values, `theta0` outside `(0, pi)`, fewer points than unknowns (`m < 2`, or `m < 3`
    with `fit_beta_n`), `beta_n` missing when not fitted, or bad initial guesses.
    """
    theta0, phi = _check_data(theta0, phi, fit_beta_n)
    if beta_n is None and not fit_beta_n:
        raise ValueError("beta_n is unknown: pass beta_n=... or fit_beta_n=True.")
    if beta_n is not None:
        check_finite("beta_n", beta_n)
        beta_n = float(beta_n)
    if Kr_hat_init is not None:
        check_positive("Kr_hat_init", Kr_hat_init)
        Kr_hat_init = float(Kr_hat_init)
    if forces_init is not None:
        check_finite("forces_init", forces_init)
        if np.shape(forces_init) != theta0.shape:
            raise ValueError(
                f"forces_init must have shape {theta0.shape}, got {np.shape(forces_init)}."
            )
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}.")
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    log_Kr0, beta_n0, forces0 = _initial_guess(
        theta0, phi, None if (fit_beta_n and beta_n is None) else beta_n, forces_init,
        Kr_hat_init,
    )
    if fit_beta_n:
        z0 = np.concatenate([[log_Kr0, beta_n0], forces0])
    else:
        z0 = np.concatenate([[log_Kr0], forces0])
    return _fit_jit(
        jnp.asarray(z0),
        jnp.asarray(theta0),
        jnp.asarray(phi),
        jnp.asarray(beta_n0, dtype=float),
        bool(fit_beta_n),
        solver,
        float(rtol),
        float(atol),
        max_steps,
    )


def pinch_fit_objective(
    unknowns: Float[ArrayLike, " p"],
    theta0: Float[ArrayLike, " m"],
    phi: Float[ArrayLike, " m"],
    *,
    beta_n: Float[ArrayLike, ""] = 0.0,
    fit_beta_n: bool = False,
    solver: PinchShooting = PinchShooting(),
) -> Float[Array, ""]:
    r"""Half the sum of squared residuals minimised by :func:`fit_pinch`, sec. 6.2.

    Differentiable in `unknowns` (and in the data) by `jax.grad` and `jax.jacfwd` with the
    default `DirectAdjoint` solver.

    **Arguments:** `unknowns`: `(log Kr_hat, f_1..f_m)`, or `(log Kr_hat, beta_n,
    f_1..f_m)` with `fit_beta_n`; `theta0`, `phi`: data, radians; `beta_n`: the fixed
    natural angle (ignored with `fit_beta_n`); `solver`: a `PinchShooting`.

    **Returns:** `0.5 * sum(residuals**2)`.

    **Raises:** `ValueError` if the shapes do not match.
    """
    unknowns = jnp.asarray(unknowns, dtype=float)
    theta0 = jnp.asarray(theta0, dtype=float)
    phi = jnp.asarray(phi, dtype=float)
    p = theta0.shape[0] + (2 if fit_beta_n else 1)
    if unknowns.shape != (p,) or phi.shape != theta0.shape:
        raise ValueError(
            f"unknowns must have shape ({p},) for {theta0.shape[0]} points, got "
            f"{unknowns.shape}; theta0 {theta0.shape} and phi {phi.shape} must match."
        )
    return _objective_jit(
        unknowns, theta0, phi, jnp.asarray(beta_n, dtype=float), bool(fit_beta_n), solver
    )
