r"""Pieces shared by the least-squares fits (:mod:`.pinch_fit`, :mod:`.ring_fit`,
:mod:`.ring_branch_fit`): standard errors from the Jacobian at the optimum, and residuals
whose Jacobian is materialised for Levenberg--Marquardt.
"""

import jax
import jax.numpy as jnp
import numpy as np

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
