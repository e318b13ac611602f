r"""Pieces shared by the least-squares fits (:mod:`.pinch_fit`, :mod:`.ring_fit`,
:mod:`.ring_branch_fit`): the statistics every fit reports (:class:`AbstractFit`,
:func:`fit_statistics`), standard errors from the Jacobian at the optimum, and residuals
whose Jacobian is materialised for Levenberg--Marquardt.
"""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

#: beyond this condition number of J, 1/s**2 is dominated by rounding (float64)
SINGULAR_CONDITION = 1e12


def jacobian_covariance(J, r):
    r"""Covariance and standard errors of a least-squares estimate from the Jacobian `J`
    `(N, p)` of the residuals `r` `(N,)` at the optimum (Gauss--Newton approximation):
    `cov = sigma**2 (J^T J)**-1` with `sigma**2 = RSS / (N - p)`, from the SVD of `J`.

    **Returns:** `(cov (p, p), se (p,), sigma2, cond)`; `cov` and `se` are `inf` when
    `cond(J) >= 1e12` (the parameters are not identified).
    """
    N, p = J.shape
    rss = jnp.sum(r**2)
    sigma2 = rss / (N - p)
    # (J^T J)^-1 from the SVD of J: cov = sigma^2 V diag(1/s^2) V^T.
    _, s, vt = jnp.linalg.svd(J, full_matrices=False)
    cond = s[0] / s[-1]
    singular = ~(cond < SINGULAR_CONDITION)
    cov = sigma2 * (vt.T / s[None, :] ** 2) @ vt
    cov = jnp.where(singular, jnp.inf, cov)
    return cov, jnp.sqrt(jnp.diag(cov)), sigma2, cond


class AbstractFit(eqx.Module):
    """The statistics of a least-squares fit at its optimum, shared by every fit result
    (:func:`fit_statistics` computes them).

    - `residuals`: model minus data, `(N,)`; `rss`, `residual_norm` (`sqrt(rss)`);
      `sigma`: `sqrt(rss / dof)`, the estimated noise of the data.
    - `covariance` `(p, p)` of the fitted unknowns; `jac_condition`: condition number of
      the Jacobian of the residuals.
    - `converged`: `True` only if Levenberg--Marquardt succeeded, every inner solve at
      the optimum succeeded and the standard errors are finite.
    - `result` (:class:`optimistix.RESULTS`), `num_steps`; `dof` (static, `N - p`).
    """

    residuals: Float[Array, " N"]
    rss: Float[Array, ""]
    residual_norm: Float[Array, ""]
    sigma: Float[Array, ""]
    covariance: Float[Array, "p p"]
    jac_condition: Float[Array, ""]
    converged: Array
    result: optx.RESULTS
    num_steps: Array
    dof: int = eqx.field(static=True)

    def _failures(self) -> tuple:
        """The messages that may explain a failed fit, most specific first (`""`: does
        not apply); the optimiser's message and then the inner solves' by default."""
        return optx.RESULTS[self.result], self._inner_failure()

    def _inner_failure(self) -> str:
        return ""

    #: the reason when nothing else explains a failed fit
    _singular: ClassVar[str] = "the Jacobian at the optimum is singular: the parameters are not identified"

    @property
    def reason(self) -> str:
        """Why the fit stopped, in words ("converged" on success)."""
        if bool(self.converged):
            return "converged"
        return next((m for m in self._failures() if m), self._singular)


def failed_solves(solves_ok, what: str) -> str:
    """`""` when every inner solve at the optimum succeeded (`solves_ok`, one flag a
    point), else `what` and the indices of the points whose solve failed."""
    ok = np.asarray(solves_ok)
    if bool(np.all(ok)):
        return ""
    return f"{what} at points {np.flatnonzero(~ok).tolist()} at the optimum"


class AbstractKrBarFit(AbstractFit):
    """The statistics of :class:`AbstractFit` and the fitted ring stiffness, shared by the
    fits of `Kr_bar` (:class:`.OnsetFit`, :class:`.BranchFit`).

    - `Kr_bar`, `Kr_bar_se`: estimate and standard error (delta method from the log).
    - `log_Kr_bar`, `log_Kr_bar_se`: the fitted unknown and its standard error.
    """

    Kr_bar: Float[Array, ""]
    Kr_bar_se: Float[Array, ""]
    log_Kr_bar: Float[Array, ""]
    log_Kr_bar_se: Float[Array, ""]


def kr_bar_fields(log_Kr_bar, log_Kr_bar_se) -> dict:
    """The fields of :class:`AbstractKrBarFit` from the fitted `log Kr_bar` and its
    standard error: `Kr_bar = exp(log Kr_bar)`, `Kr_bar_se = Kr_bar log_Kr_bar_se`."""
    log_Kr_bar = jnp.asarray(log_Kr_bar)
    Kr = jnp.exp(log_Kr_bar)
    return dict(Kr_bar=Kr, Kr_bar_se=Kr * log_Kr_bar_se, log_Kr_bar=log_Kr_bar, log_Kr_bar_se=log_Kr_bar_se)


def fit_statistics(J, r, result, inner_ok, *, inf_errors_unless_ok: bool = False):
    """The fields of :class:`AbstractFit` (a dict, `num_steps` apart) and the standard
    errors `se` `(p,)` from the Jacobian `J` `(N, p)` and the residuals `r` `(N,)` at the
    optimum (:func:`jacobian_covariance`), the optimiser's `result` and whether every inner
    solve at the optimum succeeded (`inner_ok`, a bool or a traced scalar);
    `inf_errors_unless_ok`: covariance and errors `inf` when an inner solve failed (no
    meaningful errors from failed solves).

    **Returns:** `(se, fields)`.
    """
    N, p = J.shape
    cov, se, sigma2, cond = jacobian_covariance(J, r)
    if inf_errors_unless_ok and not inner_ok:
        cov = jnp.full((p, p), jnp.inf)
        se = jnp.full((p,), jnp.inf)
    rss = jnp.sum(r**2)
    converged = (result == optx.RESULTS.successful) & inner_ok & jnp.all(jnp.isfinite(se))
    return se, dict(residuals=r, rss=rss, residual_norm=jnp.sqrt(rss), sigma=jnp.sqrt(sigma2),
                    covariance=cov, jac_condition=cond, converged=converged, result=result,
                    dof=N - p)


@eqx.filter_jit
def levenberg_marquardt(fn, z0, data, rtol, atol, max_steps):
    """`optimistix.least_squares` of `fn(z, data)` from `z0` by Levenberg--Marquardt
    (`throw=False`), jitted: `(z, result, num_steps)`."""
    sol = optx.least_squares(fn, optx.LevenbergMarquardt(rtol=rtol, atol=atol), z0,
                             args=data, max_steps=max_steps, throw=False)
    return sol.value, sol.result, sol.stats["num_steps"]


def callback_residuals(evaluate, num_residuals: int, num_unknowns: int):
    r"""Residuals `r(z) - data` for :func:`optimistix.least_squares` whose values and
    Jacobian come from a host function `evaluate(z) -> (r (N,), J (N, p))` (NumPy arrays),
    called through `jax.pure_callback`, with a `custom_jvp` that applies `J`.

    Why: the model behind `evaluate` (thresholds from the exact Jacobian of the ODE,
    shooting solves) is an expensive graph.  Compiled once on its own (one jitted function
    returning the residuals and their forward-mode Jacobian), it is shared by every
    Levenberg--Marquardt step, the evaluation at the optimum and the checks, instead of
    being inlined (and compiled again) into the optimiser's graph; and `evaluate` may keep
    the last inner solution as the next warm start.  `evaluate` must be a function of `z`
    (a warm start changes the result only within the inner solver's tolerance).  Tangents
    of `data` enter exactly.

    **Returns:** `fn(z, data) -> (N,)`.
    """
    shapes = (jax.ShapeDtypeStruct((num_residuals,), jnp.float64),
              jax.ShapeDtypeStruct((num_residuals, num_unknowns), jnp.float64))

    def host(z):
        r, J = evaluate(np.asarray(z))
        return np.asarray(r, dtype=np.float64), np.asarray(J, dtype=np.float64)

    @jax.custom_jvp
    def residuals(z, data):
        r, _ = jax.pure_callback(host, shapes, z)
        return r - data

    @residuals.defjvp
    def _jvp(primals, tangents):
        z, data = primals
        dz, ddata = tangents
        r, J = jax.pure_callback(host, shapes, z)
        return r - data, J @ dz - ddata

    return residuals
