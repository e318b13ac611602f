r"""Fit of the ridge stiffness `Kr_bar` to observed buckling onsets of the ring (sec. 5, 7).

A ring cut from an annulus (removed sector `gamma`, hence `beta0` by `eq:planar-beta0`)
with a crease of natural half angle `beta_n` stays circular until `beta_n` reaches the
ridge threshold of wavenumber `n` (`eq:RidgeModeCriterion`).  Observations
`(beta0_i, beta_n_i)` of rings at their onset give the least-squares problem

    min over log Kr_bar of  sum_i (beta_n^*(Kr_bar, beta0_i) - beta_n_i)**2,

solved with :class:`optimistix.LevenbergMarquardt` (`Kr_bar` fitted as `log Kr_bar`,
positive by construction).

**The threshold is not the closed form.**  `beta_n^*` is the root in `beta_n` of the
real test function of :mod:`bistrip_jax.stability._circle_modes`,

    T(beta_n) = Im det(A(beta_n) - i n I) / S,   S = prod_k |row_k(A(beta_c) - i n I)|,

where `A` is the exact Jacobian (`jax.jacfwd`) of the full 17-dim ODE in the frame
co-rotating with the circle: the circle has a mode of wavenumber `n` exactly where
`A` has the eigenvalue `i n`.  The determinant of this 17 x 17 matrix is purely imaginary
(its characteristic polynomial is odd, the system being reversible), so its imaginary
part changes sign at each simple threshold.  `S` is Hadamard's bound on that
determinant at the closed-form threshold `beta_c`: a positive function of
`(Kr_bar, beta0, n)` only, which puts `|T| <= 1` there and keeps the absolute termination
test of Newton meaningful for any `Kr_bar` (the determinant itself spans ~1e4 to 1e12 over
`Kr_bar = 3..1e4`).  Measured: `T` is close to linear within 0.03 rad of the root (a
Hadamard bound evaluated at `beta_n` itself was not: Newton diverged from 0.02 away).
This is the augmented system that defines the onset (``DESIGN.md``: "to fit to a measured threshold, differentiate the
augmented system that defines that point"): `T(Kr_bar, beta0, beta_n) = 0` is solved by
:func:`optimistix.root_find` (Newton from the closed form as the initial guess only), and
its derivatives come from the implicit function theorem (`optx.ImplicitAdjoint`,
`d beta_n^* / d p = -T_p / T_beta_n`): `jax.grad` and `jax.jacfwd` both work (no
diffrax solve is involved; `jnp.linalg.det`'s own derivative is zero at an exactly
singular matrix, so :func:`_det` supplies the adjugate from an SVD).  At the root the null vector of `A - i n I` must be a ridge
mode (`|beta| > |Omega_III|` components, appendix B); otherwise the threshold solve is
flagged as failed (it found the centerline threshold of the same `n`).

Standard errors: `sqrt(diag(sigma**2 (J^T J)**-1))`, `sigma**2 = RSS / (m - 1)`, the
error of `log Kr_bar` propagated to `Kr_bar` by the delta method
(:func:`bistrip_jax.fitting._least_squares.jacobian_covariance`).  The thresholds and
their derivatives are one compiled function (:func:`_onset_eval`) that the optimiser calls
through a host callback (:func:`bistrip_jax.fitting._least_squares.callback_residuals`):
inlined in the optimiser's graph the same computation took ~2 min to compile here.

**Which variable carries the noise.**  The residual is in `beta_n`.  When the measured
quantity is the removed sector `gamma` at onset (the crease being known), its noise
enters `beta_n` through the slope `d beta_n^* / d beta0`; for points of similar `beta0`
this is a common factor and the fit is unchanged, otherwise the fit is a (consistent)
unweighted approximation.  As `Kr_bar -> oo` the threshold tends to
`beta0 - tan(beta0) / (1 + 2 tan(beta0)**2)` and depends on `Kr_bar` only through
`1/Kr_bar`: stiff ridges are weakly identified by onsets (large `log Kr_bar_se`).
"""

import functools
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from .._config import check_x64
from .._validation import (
    check_beta0,
    check_finite,
    check_gamma,
    check_Kr_bar,
    check_n,
    check_positive,
)
from ..analysis._thresholds import threshold_map
from ..base_state._params import RingParameters
from ..base_state._ring import beta0_from_gamma
from ..model import state as st
from ..stability._circle_modes import corotating_jacobian
from ._least_squares import AbstractKrBarFit, callback_residuals, fit_statistics, kr_bar_fields, levenberg_marquardt

__all__ = [
    "OnsetFit",
    "fit_onset",
    "onset_fit_objective",
    "onset_test_function",
    "onset_threshold",
    "ridge_onset",
]

#: Newton tolerance of the threshold solve, radians of beta_n (quadratic convergence
#: takes the last step well below it)
THRESHOLD_TOL = 1e-12


@jax.custom_jvp
def _det(B):
    """`det(B)` whose derivative `tr(adj(B) dB)` stays exact where `B` is singular.

    `jnp.linalg.det`'s own rule returns a zero derivative when `B` is singular to rounding
    (measured: exactly at the threshold, where the smallest singular value is 2e-17), and the
    implicit function theorem evaluates the derivative exactly there.  Here the adjugate
    comes from the SVD `B = U S V^H`: `adj(B) = det(U) det(V^H) V diag(prod_{j != i} s_j) U^H`,
    well defined at rank `n - 1`.
    """
    return jnp.linalg.det(B)


@_det.defjvp
def _det_jvp(primals, tangents):
    (B,), (dB,) = primals, tangents
    u, s, vh = jnp.linalg.svd(B)
    phase = jnp.linalg.det(u) * jnp.linalg.det(vh)  # unitary factors: |phase| = 1
    # prod_{j != i} s_j without dividing by a vanishing s_i
    left = jnp.cumprod(jnp.concatenate([jnp.ones(1, s.dtype), s[:-1]]))
    right = jnp.cumprod(jnp.concatenate([jnp.ones(1, s.dtype), s[::-1][:-1]]))[::-1]
    cof = (left * right).astype(B.dtype)
    adj = phase * (vh.conj().T * cof[None, :]) @ u.conj().T
    return jnp.linalg.det(B), jnp.sum(adj.T * dB)


def _shifted_jacobian(beta_n, Kr_bar, beta0, n):
    """`A - i n I`, complex `(17, 17)`."""
    p = RingParameters(Kr_bar, beta0, beta_n)  # under tracing: no range checks
    A = corotating_jacobian(p).astype(jnp.complex128)
    return A - (1j * jnp.asarray(n, dtype=jnp.complex128)) * jnp.eye(17, dtype=jnp.complex128)


def _hadamard_scale(Kr_bar, beta0, n):
    """Hadamard's bound `prod_k |row_k(A - i n I)|` at the closed-form threshold: a
    positive function of the parameters only (module docstring)."""
    guess, _, _ = threshold_map(Kr_bar, beta0, n)
    B = _shifted_jacobian(guess, Kr_bar, beta0, n)
    return jnp.prod(jnp.sqrt(jnp.sum(jnp.abs(B) ** 2, axis=1)))


def _test_function(beta_n, Kr_bar, beta0, n, scale):
    return jnp.imag(_det(_shifted_jacobian(beta_n, Kr_bar, beta0, n))) / scale


def onset_test_function(beta_n, Kr_bar, beta0, n):
    r"""The real test function `T` of the module docstring at one point: zero exactly at
    the thresholds (both families) of wavenumber `n`, `|T| <= 1` at the closed-form
    threshold's parameters.  Pure and traceable.

    **Arguments:** scalars `beta_n`, `Kr_bar`, `beta0` (radians, units of sec. 7) and the
    wavenumber `n` (float or int).
    """
    return _test_function(beta_n, Kr_bar, beta0, n, _hadamard_scale(Kr_bar, beta0, n))


def _is_ridge_mode(beta_n, Kr_bar, beta0, n):
    """The null vector of `A - i n I` at a root moves `beta`, not `Omega_III` (appendix B)."""
    _, _, vh = jnp.linalg.svd(_shifted_jacobian(beta_n, Kr_bar, beta0, n))
    v = vh[-1]
    return jnp.abs(v[st.BETA]) > jnp.abs(v[st.OMEGA_III])


def _threshold(Kr_bar, beta0, n, offset=0.0):
    """`(beta_n^*, ok)`: the ridge threshold from the root of `T` (module docstring),
    Newton started `offset` away from the closed form."""
    guess, _, _ = threshold_map(Kr_bar, beta0, n)  # the closed form: initial guess only
    guess = guess + offset
    # T = D / S with S > 0 independent of beta_n: at the root T_p = D_p / S, so S needs
    # no derivative
    scale = jax.lax.stop_gradient(_hadamard_scale(Kr_bar, beta0, n))
    fn = lambda b, a: _test_function(b, *a)  # noqa: E731
    sol = optx.root_find(
        fn, optx.Newton(rtol=THRESHOLD_TOL, atol=THRESHOLD_TOL), guess,
        args=(Kr_bar, beta0, n, scale), max_steps=50, throw=False,
    )
    b = sol.value
    ok = (sol.result == optx.RESULTS.successful) & jnp.isfinite(b)
    ok = ok & _is_ridge_mode(jax.lax.stop_gradient(b), jax.lax.stop_gradient(Kr_bar),
                             jax.lax.stop_gradient(beta0), n)
    return b, ok


def onset_threshold(Kr_bar, beta0, n=2):
    r"""Traceable form of :func:`ridge_onset` (no range checks, no jit): the ridge
    threshold from the root of `T` for scalar `Kr_bar`, `beta0`, `n`; differentiable by
    `jax.grad` and `jax.jacfwd` (implicit function theorem on `T = 0`).

    **Returns:** `(beta_n^*, ok)`.
    """
    return _threshold(jnp.asarray(Kr_bar, dtype=float), jnp.asarray(beta0, dtype=float),
                      jnp.asarray(n, dtype=float))


def _onset_eval(u, beta0, n, offset):
    """The compiled :func:`_onset_eval_raw` for `m = len(beta0)` points."""
    return _compiled_onset_eval(int(beta0.shape[0]))(u, beta0, n, offset)


@functools.lru_cache(maxsize=16)
def _compiled_onset_eval(m):
    """Ahead-of-time compiled evaluation for `m` points.  Called from the optimiser's host
    callback as well as directly; a jitted function called from the callback's thread was
    traced and compiled a second time (measured), the compiled executable is not."""
    f64 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float64)  # noqa: E731
    return jax.jit(_onset_eval_raw).lower(f64(2), f64(m), f64(), f64(m)).compile()


def _onset_eval_raw(u, beta0, n, offset):
    """Thresholds at `Kr_bar = exp(u[0])` and `beta0 + u[1]`, with their derivatives
    `d / d log Kr_bar` and `d / d beta0` (one forward pass, implicit function theorem).
    One compiled function serves the fit's steps, its optimum and :func:`ridge_onset`."""

    def f(v):
        b, ok = jax.vmap(_threshold, in_axes=(None, 0, None, 0))(
            jnp.exp(v[0]), beta0 + v[1], n, offset)
        return b, (b, ok)

    J, (b, ok) = jax.jacfwd(f, has_aux=True)(u)
    return b, ok, J[:, 0], J[:, 1]


def ridge_onset(Kr_bar, beta0, n=2, *, guess_offset=0.0, derivatives=False):
    r"""The ridge threshold `beta_n^*(Kr_bar, beta0, n)` from the exact Jacobian of the
    full ODE (module docstring), `eq:RidgeModeCriterion` without its closed form.

    **Arguments:** `Kr_bar > 0` (scalar); `beta0` in `(0, pi/2)`: scalar or 1-d array;
    integer `n >= 2`; `guess_offset`: start Newton this far (radians, scalar or shaped like
    `beta0`) from the closed form (to check that the answer does not depend on it);
    `derivatives`: also return the implicit derivatives.

    **Returns:** `(beta_n^*, ok)`, or `(beta_n^*, ok, d beta_n^*/d Kr_bar,
    d beta_n^*/d beta0)` with `derivatives=True`, shaped like `beta0`; `ok` is `False`
    where Newton failed or the root found is not a ridge mode.  For derivatives inside
    your own `jax.grad` / `jax.jacfwd`, use :func:`onset_threshold`.

    **Raises:** `ValueError` for out-of-range concrete input.
    """
    check_Kr_bar(Kr_bar)
    check_beta0(beta0)
    check_n(n)
    check_finite("guess_offset", guess_offset)
    if np.ndim(Kr_bar) != 0 or np.ndim(beta0) > 1:
        raise ValueError(f"Kr_bar must be a scalar and beta0 a scalar or 1-d array, got "
                         f"shapes {np.shape(Kr_bar)} and {np.shape(beta0)}.")
    b0 = jnp.atleast_1d(jnp.asarray(beta0, dtype=float))
    if np.ndim(guess_offset) > 1 or np.size(guess_offset) not in (1, b0.shape[0]):
        raise ValueError(f"guess_offset must be a scalar or shaped like beta0 {b0.shape}, got "
                         f"shape {np.shape(guess_offset)}.")
    offset = jnp.broadcast_to(jnp.ravel(jnp.asarray(guess_offset, dtype=float)), b0.shape)
    u = jnp.asarray([math.log(float(Kr_bar)), 0.0], dtype=float)
    b, ok, d_logK, d_b0 = _onset_eval(u, b0, jnp.asarray(float(n), dtype=float), offset)
    out = (b, ok, d_logK / float(Kr_bar), d_b0) if derivatives else (b, ok)
    if np.ndim(beta0) == 0:
        out = tuple(x[0] for x in out)
    return out


class OnsetFit(AbstractKrBarFit):
    """Result of :func:`fit_onset` (angles in radians).

    - `Kr_bar`, `Kr_bar_se`: estimate and standard error (delta method from the log).
    - `log_Kr_bar`, `log_Kr_bar_se`: the fitted unknown and its standard error.
    - `beta0`: the circular ridge angles of the data (from `gamma` when given), `(m,)`.
    - `beta_n_model`: the fitted thresholds at the data's `beta0`, `(m,)`.
    - `jacobian`: `d residuals / d log Kr_bar` `(m, 1)` at the optimum (implicit
      function theorem).
    - `thresholds_ok` `(m,)`: each threshold solve at the optimum converged on a ridge mode.
    - `n`: the wavenumber.
    - the statistics of :class:`AbstractFit`: `residuals` `(m,)`, `rss`, `residual_norm`,
      `sigma` (the estimated noise of `beta_n`), `covariance` `(1, 1)` (of `log Kr_bar`),
      `jac_condition`, `converged` (the inner solves: the thresholds), `result`,
      `num_steps`, `dof` (`m - 1`).
    """

    beta0: Float[Array, " m"]
    beta_n_model: Float[Array, " m"]
    jacobian: Float[Array, "m 1"]
    thresholds_ok: Array
    n: Array

    _singular: ClassVar[str] = "the Jacobian at the optimum is singular: Kr_bar is not identified"

    def _inner_failure(self) -> str:
        if bool(jnp.all(self.thresholds_ok)):
            return ""
        bad = np.flatnonzero(~np.asarray(self.thresholds_ok)).tolist()
        return f"the threshold solve failed (or found a centerline mode) at points {bad} at the optimum"


#: a failed threshold solve counts as a residual this large (radians), with a zero
#: Jacobian row, so that Levenberg--Marquardt rejects the step that led there
FAILED_RESIDUAL = 1.0


def _onset_model(log_Kr, beta0, n):
    """Thresholds and `d / d log Kr_bar` at `(exp(log_Kr), beta0_i)`, NumPy arrays."""
    b, ok, dlogK, _ = _onset_eval(jnp.asarray([log_Kr, 0.0], dtype=float), beta0, n,
                                  jnp.zeros(beta0.shape, dtype=float))
    return np.asarray(b), np.asarray(ok), np.asarray(dlogK)


def _onset_residual_fn(beta_n, beta0, n):
    def evaluate(z):
        b, ok, dlogK = _onset_model(float(z[0]), beta0, n)
        b = np.where(ok, b, beta_n + FAILED_RESIDUAL)
        return b, np.where(ok, dlogK, 0.0)[:, None]

    return callback_residuals(evaluate, beta_n.shape[0], 1)


def _closed_form_coefficients(beta0, n):
    """`beta_n^* = a - c / Kr_bar` (`eq:RidgeModeCriterion` rearranged)."""
    t = np.tan(beta0)
    a = beta0 - 0.5 * t / (0.5 + t**2)
    c = 0.5 * t * (n**2 + 0.5 * t**2) / (0.5 + t**2)
    return a, c


def _check_onset_data(beta_n, beta0, gamma, n):
    check_x64()
    check_n(n)
    if not isinstance(n, (int, np.integer)):
        raise ValueError(f"n must be a Python integer >= 2, got {n!r}.")
    if (beta0 is None) == (gamma is None):
        raise ValueError("give exactly one of beta0=... (radians) or gamma=... (the removed "
                         "sector, radians, eq:planar-beta0).")
    beta_n = np.asarray(beta_n, dtype=float)
    angle_name = "beta0" if gamma is None else "gamma"
    angle = np.asarray(beta0 if gamma is None else gamma, dtype=float)
    if beta_n.ndim != 1 or angle.shape != beta_n.shape:
        raise ValueError(
            f"beta_n and {angle_name} must be 1-d arrays of the same length, got shapes "
            f"{beta_n.shape} and {angle.shape}.")
    if beta_n.shape[0] == 0:
        raise ValueError("no data: beta_n is empty.")
    for name, a in (("beta_n", beta_n), (angle_name, angle)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{name} has non-finite values (NaN or inf) at rows "
                             f"{bad[:10].tolist()}; remove or fix those measurements.")
    if beta_n.shape[0] < 2:
        raise ValueError(
            f"need at least 2 points to fit Kr_bar (one unknown, and one degree of freedom "
            f"for its standard error), got {beta_n.shape[0]}.")
    if gamma is None:
        check_beta0(angle)
        b0 = angle
    else:
        check_gamma(angle)
        b0 = np.asarray(beta0_from_gamma(angle))
    above = np.flatnonzero(beta_n >= b0)
    if above.size:
        raise ValueError(
            f"beta_n >= beta0 at rows {above[:10].tolist()}: the ridge threshold always lies "
            "below beta0 (overcurved side, eq:RidgeModeCriterion), so these rings are not at "
            "a ridge onset (a centerline onset, or swapped columns?).")
    return beta_n, b0


def fit_onset(
    beta_n: Float[ArrayLike, " m"],
    *,
    beta0: Float[ArrayLike, " m"] | None = None,
    gamma: Float[ArrayLike, " m"] | None = None,
    n: int = 2,
    Kr_bar_init: float | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 100,
) -> OnsetFit:
    r"""Fit `Kr_bar` to rings observed at their ridge buckling onset (module docstring).

    **Arguments:**

    - `beta_n`: natural half ridge angles of the creases, radians, `(m,)`.
    - `beta0` or `gamma` (exactly one): the circular ridge angle of each ring, or the
      removed sector (`beta0 = arccos(1 - gamma / 2 pi)`, `eq:planar-beta0`), `(m,)`.
    - `n`: wavenumber of the onset mode (integer `>= 2`; default 2, the first ridge mode).
    - `Kr_bar_init`: initial guess (default: the closed form `eq:RidgeModeCriterion`,
      linear in `1/Kr_bar`, fitted by linear least squares; `1e4` if that is not positive).
    - `rtol`, `atol`, `max_steps`: Levenberg--Marquardt settings.

    **Returns:** :class:`OnsetFit`; a failed fit has `converged == False` and a `reason`.

    **Raises:** `ValueError` for empty data, arrays of different shapes, NaN/inf, fewer
    than 2 points, `beta0` outside `(0, pi/2)` or `gamma` outside `(0, 2 pi)`,
    `beta_n >= beta0` (no ridge onset there), a bad `n` or bad settings.
    """
    beta_n, b0 = _check_onset_data(beta_n, beta0, gamma, n)
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}.")
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    if Kr_bar_init is None:
        a, c = _closed_form_coefficients(b0, float(n))
        u = float(np.sum(c * (a - beta_n)) / np.sum(c * c))
        Kr_bar_init = 1.0 / u if u > 1e-8 else 1e4
    else:
        check_positive("Kr_bar_init", Kr_bar_init)
    beta0_j, n_j = jnp.asarray(b0, dtype=float), jnp.asarray(float(n), dtype=float)
    fn = _onset_residual_fn(beta_n, beta0_j, n_j)
    z, result, num_steps = levenberg_marquardt(fn, jnp.asarray([math.log(float(Kr_bar_init))]),
                                   jnp.asarray(beta_n), float(rtol), float(atol), max_steps)
    # the optimum: thresholds, flags and Jacobian from the same compiled evaluation
    b, ok, dlogK = _onset_model(float(z[0]), beta0_j, n_j)
    r = jnp.asarray(b - beta_n)
    J = jnp.asarray(dlogK)[:, None]
    se, stats = fit_statistics(J, r, result, bool(np.all(ok)))
    return OnsetFit(
        **kr_bar_fields(z[0], se[0]), beta0=beta0_j,
        beta_n_model=jnp.asarray(b), jacobian=J, thresholds_ok=jnp.asarray(ok), n=n_j,
        num_steps=num_steps, **stats,
    )


def onset_fit_objective(
    log_Kr_bar: Float[ArrayLike, ""],
    beta_n: Float[ArrayLike, " m"],
    beta0: Float[ArrayLike, " m"],
    n: int = 2,
) -> Float[Array, ""]:
    r"""Half the sum of squared residuals minimised by :func:`fit_onset`, as a traceable
    function of `log Kr_bar` (scalar); differentiable by `jax.grad` and `jax.jacfwd`.

    **Raises:** `ValueError` if `beta_n` and `beta0` differ in shape.
    """
    beta_n = jnp.asarray(beta_n, dtype=float)
    beta0 = jnp.asarray(beta0, dtype=float)
    if beta_n.shape != beta0.shape or beta_n.ndim != 1:
        raise ValueError(f"beta_n {beta_n.shape} and beta0 {beta0.shape} must be 1-d arrays "
                         "of the same shape.")
    Kr = jnp.exp(jnp.asarray(log_Kr_bar, dtype=float))
    b, _ = jax.vmap(onset_threshold, in_axes=(None, 0, None))(Kr, beta0, float(n))
    return 0.5 * jnp.sum((b - beta_n) ** 2)
