r"""Fit of the ridge stiffness `Kr_bar` (and optionally `beta0`) to the ridge branch of the
ring: the buckling indicator `I_r = <beta'^2>^{1/2}` (`eq:auto-buckling-indicators`)
observed at several natural angles `beta_n_j`, through the shooting solver (sec. 7).

    min over (log Kr_bar, [beta0]) of  sum_j (I_r(Kr_bar, beta0, beta_n_j) - I_r_j)**2,

solved with :class:`optimistix.LevenbergMarquardt`.  Each residual evaluation solves the
`m` ring BVPs (multiple shooting + Newton, :func:`bistrip_jax.solvers.solve_ring`'s
compiled solve, batched with `vmap`, ridge family) and differentiates them in forward mode
(`jax.jacfwd` through the root find: implicit function theorem; reverse mode cannot pass
the `ForwardMode` diffrax solves).  `I_r` is invariant under the shift along `s` (and the
reflection) of a solution, so the arbitrary phase of a measured ring does not enter: that is
why this fit uses `I_r` and not the raw profile `beta(s)`.

**Warm starts.**  Each evaluation starts every Newton solve from the solutions of the
previous evaluation (the first from the linear ridge mode with the amplitude
`a_j = sqrt(2) I_r_j / n` read off the data, :func:`bistrip_jax.solvers.mode_guess`).  A
solve that fails, or that falls back onto the circle (`max beta - min beta < 1e-6`),
counts as a residual of `FAILED_RESIDUAL` with a zero Jacobian row, so that
Levenberg--Marquardt rejects the step that led there; it does not replace the warm start.
At the optimum every solve must have converged on the branch, or the fit is not converged.
The solves and their Jacobian are one ahead-of-time compiled function per data size and
discretisation, called through a host callback
(:func:`bistrip_jax.fitting._least_squares.callback_residuals`).

Standard errors: `sigma**2 (J^T J)**-1`, `sigma**2 = RSS / (m - p)`, delta method for
`Kr_bar` (as in :mod:`bistrip_jax.fitting._pinch_fit`).  Near the fold of the branch
(`beta_n ~ 0.196` for the default scene) the implicit derivatives blow up: keep the data
away from it.
"""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from .._config import check_x64
from .._validation import check_beta0, check_n, check_positive
from ..base_state._params import RingParameters
from ..model import state as st
from ..solvers import NewtonOptions, Shooting, mode_guess
from ..solvers._results import RESULTS
from ..solvers.shooting import family_code
from ..solvers._solve import _solve
from ._least_squares import (AbstractKrBarFit, callback_residuals, failed_solves, fit_statistics, kr_bar_fields,
                             levenberg_marquardt)
from ._ring_fit import _closed_form_coefficients

__all__ = ["BranchFit", "fit_branch", "ridge_branch_points"]

#: a failed or collapsed solve counts as a residual this large (I_r is O(0.1))
FAILED_RESIDUAL = 1.0
#: below this `max beta - min beta` a solution is the circle, not the ridge branch
CIRCLE_AMPLITUDE = 1e-6

#: default discretisation of the fits: 16 segments x 8 Tsit5 steps
BRANCH_SHOOTING = Shooting(num_segments=16, steps_per_segment=8)


def _eval_raw(u, beta_n, nodes, *, shooting, newton):
    """`I_r` of the `m` solutions at `Kr_bar = exp(u[0])`, `beta0 = u[1]`, each solved
    from `nodes[j]`; with `d I_r / d u` `(m, 2)` and the new nodes, results, amplitudes."""
    fam = family_code("ridge")

    def f(v):
        def one(bn, nd):
            p = RingParameters(jnp.exp(v[0]), v[1], bn)  # tracers: no range checks
            z0 = shooting.pack(nd, p)
            sol = _solve(p, z0, shooting, fam, newton, 8)
            amp = jnp.max(sol.X[:, st.BETA]) - jnp.min(sol.X[:, st.BETA])
            return sol.I_r, (sol.I_r, sol.result._value, sol.nodes, amp)

        I, aux = jax.vmap(one)(beta_n, nodes)
        return I, aux

    J, (I, res, new_nodes, amp) = jax.jacfwd(f, has_aux=True)(u)
    return I, J, res, new_nodes, amp


@functools.lru_cache(maxsize=8)
def _compiled_eval(m, shooting, newton):
    """Ahead-of-time compiled :func:`_eval_raw` (see :func:`._compiled_onset_eval`)."""
    M = shooting.num_segments
    f64 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float64)  # noqa: E731
    fn = functools.partial(_eval_raw, shooting=shooting, newton=newton)
    return jax.jit(fn).lower(f64(2), f64(m), f64(m, M, 17)).compile()


def _evaluate(Kr_bar, beta0, beta_n, nodes, shooting, newton):
    u = jnp.asarray([math.log(Kr_bar), beta0], dtype=float)
    out = _compiled_eval(int(beta_n.shape[0]), shooting, newton)(
        u, jnp.asarray(beta_n, dtype=float), jnp.asarray(nodes, dtype=float))
    I, J, res, new_nodes, amp = (np.asarray(x) for x in out)
    ok = (res == RESULTS.successful._value) & (amp > CIRCLE_AMPLITUDE) & np.isfinite(I)
    return I, J, ok, new_nodes, res


def _seed_nodes(Kr_bar, beta0, beta_n, amplitude, n, shooting):
    return np.stack([
        np.asarray(mode_guess(RingParameters(Kr_bar, beta0, float(b)), shooting, "ridge", n,
                              float(a)))
        for b, a in zip(beta_n, amplitude)])


def ridge_branch_points(
    Kr_bar: float,
    beta0: float,
    beta_n: Float[ArrayLike, " m"],
    *,
    amplitude: Float[ArrayLike, " m"],
    n: int = 2,
    shooting: Shooting = BRANCH_SHOOTING,
    newton: NewtonOptions = NewtonOptions(),
):
    r"""Solutions on the ridge branch at the natural angles `beta_n_j` (the model of
    :func:`fit_branch`), each from the linear ridge mode of wavenumber `n` with amplitude
    `amplitude_j` (`beta = beta0 + a cos(n s)`).

    **Returns:** `(I_r (m,), dI_r/d(log Kr_bar, beta0) (m, 2), ok (m,), nodes (m, M, 17))`;
    `ok` is `False` where the solve failed or fell back onto the circle.

    **Raises:** `ValueError` for out-of-range parameters or shapes.
    """
    check_positive("Kr_bar", Kr_bar)
    check_beta0(beta0)
    check_n(n)
    beta_n = np.atleast_1d(np.asarray(beta_n, dtype=float))
    amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), beta_n.shape)
    nodes = _seed_nodes(float(Kr_bar), float(beta0), beta_n, amplitude, int(n), shooting)
    I, J, ok, new_nodes, _ = _evaluate(float(Kr_bar), float(beta0), beta_n, nodes, shooting,
                                       newton)
    return I, J, ok, new_nodes


class BranchFit(AbstractKrBarFit):
    """Result of :func:`fit_branch`.

    - `Kr_bar`, `Kr_bar_se`, `log_Kr_bar`, `log_Kr_bar_se`: estimate and standard errors.
    - `beta0`, `beta0_se`: fitted (or given, then `beta0_se = 0`) circular ridge angle.
    - `I_r_model` `(m,)`, `jacobian` `(m, p)` at the optimum.
    - `solves_ok` `(m,)`: each shooting solve at the optimum converged on the branch.
    - the statistics of :class:`AbstractFit`: `residuals` (model minus data), `rss`,
      `residual_norm`, `sigma`, `covariance` `(p, p)` over `(log Kr_bar, [beta0])` (`inf`
      when a solve failed), `jac_condition`, `converged` (the inner solves: every solve on
      the branch), `result`, `num_steps`, `dof` (`m - p`).
    - `num_evaluations` (residual evaluations, each one batched solve), `fit_beta0`
      (static).
    """

    beta0: Float[Array, ""]
    beta0_se: Float[Array, ""]
    I_r_model: Float[Array, " m"]
    jacobian: Float[Array, "m p"]
    solves_ok: Array
    num_evaluations: int = eqx.field(static=True)
    fit_beta0: bool = eqx.field(static=True)

    def _failures(self) -> tuple:  # failed solves first: the optimiser's steps depend on them
        return self._inner_failure(), optx.RESULTS[self.result]

    def _inner_failure(self) -> str:
        return failed_solves(self.solves_ok, "the shooting solve failed or fell back onto the circle")


class _WarmStartModel:
    """`evaluate(z) -> (I_r, J)` for :func:`callback_residuals`, starting every solve from
    the last successful ones (module docstring)."""

    def __init__(self, beta0, fit_beta0, beta_n, data, nodes, shooting, newton):
        self.beta0, self.fit_beta0 = beta0, fit_beta0
        self.beta_n, self.data, self.nodes = beta_n, data, nodes
        self.shooting, self.newton = shooting, newton
        self.count = 0

    def unpack(self, z):
        return float(np.exp(z[0])), (float(z[1]) if self.fit_beta0 else self.beta0)

    def solve(self, z):
        Kr, b0 = self.unpack(z)
        if not (0.0 < b0 < math.pi / 2):  # the optimiser stepped out of the model's domain
            m = self.beta_n.shape[0]
            return (np.full(m, np.nan), np.zeros((m, 2)), np.zeros(m, bool), self.nodes)
        I, J, ok, new_nodes, _ = _evaluate(Kr, b0, self.beta_n, self.nodes, self.shooting,
                                           self.newton)
        self.count += 1
        if np.all(ok):
            self.nodes = new_nodes  # warm start of the next evaluation
        return I, J, ok, new_nodes

    def __call__(self, z):
        I, J, ok, _ = self.solve(z)
        J = J if self.fit_beta0 else J[:, :1]
        I = np.where(ok, I, self.data + FAILED_RESIDUAL)
        return I, np.where(ok[:, None], J, 0.0)


def _check_branch_data(beta_n, I_r, fit_beta0):
    check_x64()
    beta_n = np.asarray(beta_n, dtype=float)
    I_r = np.asarray(I_r, dtype=float)
    if beta_n.ndim != 1 or I_r.shape != beta_n.shape:
        raise ValueError("beta_n and I_r must be 1-d arrays of the same length, got shapes "
                         f"{beta_n.shape} and {I_r.shape}.")
    if beta_n.shape[0] == 0:
        raise ValueError("no data: beta_n is empty.")
    for name, a in (("beta_n", beta_n), ("I_r", I_r)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{name} has non-finite values (NaN or inf) at rows "
                             f"{bad[:10].tolist()}; remove or fix those measurements.")
    p = 2 if fit_beta0 else 1
    if beta_n.shape[0] < p + 1:
        raise ValueError(
            f"need at least {p + 1} points to fit Kr_bar" + (" and beta0" if fit_beta0 else "")
            + f" ({p} unknowns and one degree of freedom for the standard errors), got "
            f"{beta_n.shape[0]}.")
    if np.any(I_r <= 0):
        raise ValueError("I_r must be > 0 on the ridge branch (I_r = 0 is the circle), got "
                         f"values at rows {np.flatnonzero(I_r <= 0)[:10].tolist()}.")
    return beta_n, I_r


def _initial_Kr(beta_n, I_r, beta0, n):
    """`I_r**2` is linear in `beta_n` near the threshold (pitchfork): extrapolate it to 0
    for the threshold, and invert the closed form `eq:RidgeModeCriterion` for `Kr_bar`."""
    A = np.stack([beta_n, np.ones_like(beta_n)], axis=1)
    (slope, icpt), *_ = np.linalg.lstsq(A, I_r**2, rcond=None)
    if slope == 0:
        return None
    threshold = -icpt / slope
    a, c = _closed_form_coefficients(beta0, float(n))
    return float(c / (a - threshold)) if a > threshold else None


def fit_branch(
    beta_n: Float[ArrayLike, " m"],
    I_r: Float[ArrayLike, " m"],
    *,
    beta0: float,
    fit_beta0: bool = False,
    n: int = 2,
    Kr_bar_init: float | None = None,
    shooting: Shooting = BRANCH_SHOOTING,
    newton: NewtonOptions = NewtonOptions(),
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 50,
) -> BranchFit:
    r"""Fit `Kr_bar` (and optionally `beta0`) to `I_r` measured on the ridge branch of
    wavenumber `n` at natural angles `beta_n` (module docstring).

    **Arguments:**

    - `beta_n`, `I_r`: 1-d arrays, same length `m` (radians; `I_r` dimensionless,
      units of sec. 7: `r0 = 1`).
    - `beta0`: the circular ridge angle (radians, in `(0, pi/2)`); with `fit_beta0=True`,
      the initial guess.
    - `n`: wavenumber of the branch (default 2).
    - `Kr_bar_init`: initial guess (default: threshold extrapolated from `I_r**2`, inverted
      with the closed form `eq:RidgeModeCriterion`; an initial guess only).
    - `shooting`, `newton`: discretisation and Newton options of every solve (default 16
      segments x 8 Tsit5 steps: enough for `Kr_bar` up to ~50; use
      `Shooting(num_segments=default_num_segments(Kr_bar))` for stiffer ridges).
    - `rtol`, `atol`, `max_steps`: Levenberg--Marquardt settings.

    **Returns:** :class:`BranchFit`; a fit whose solves fail at the optimum, or that does not
    converge, has `converged == False` and a `reason`.

    **Raises:** `ValueError` for empty data, shapes, NaN/inf, fewer than `p + 1` points,
    `I_r <= 0`, `beta0` outside `(0, pi/2)`, bad `n` or settings, or no usable initial guess.
    """
    beta_n, I_r = _check_branch_data(beta_n, I_r, fit_beta0)
    check_beta0(beta0)
    check_n(n)
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}.")
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    beta0 = float(beta0)
    if Kr_bar_init is None:
        Kr_bar_init = _initial_Kr(beta_n, I_r, beta0, n)
        if Kr_bar_init is None or not Kr_bar_init > 0:
            raise ValueError("could not guess Kr_bar from the data (I_r**2 does not "
                             "extrapolate to a threshold below beta0): pass Kr_bar_init=...")
    check_positive("Kr_bar_init", Kr_bar_init)
    Kr0 = float(Kr_bar_init)
    nodes = _seed_nodes(Kr0, beta0, beta_n, math.sqrt(2.0) * I_r / n, int(n), shooting)
    model = _WarmStartModel(beta0, bool(fit_beta0), beta_n, I_r, nodes, shooting, newton)
    _, _, ok0, _ = model.solve(np.array([math.log(Kr0), beta0]))
    if not np.all(ok0):
        bad = np.flatnonzero(~ok0).tolist()
        raise ValueError(
            f"the initial solves failed at points {bad} (Kr_bar_init = {Kr0:.6g}): no ridge "
            "branch found there from the linear mode; pass a closer Kr_bar_init, check n and "
            "beta0, or drop points near the fold.")
    p = 2 if fit_beta0 else 1
    z0 = np.array([math.log(Kr0), beta0][:p])
    fn = callback_residuals(model, beta_n.shape[0], p)
    z, result, num_steps = levenberg_marquardt(fn, jnp.asarray(z0), jnp.asarray(I_r), float(rtol),
                                   float(atol), max_steps)
    z = np.asarray(z)
    I, Jfull, ok, _ = model.solve(z)
    J = Jfull if fit_beta0 else Jfull[:, :1]
    r = jnp.asarray(I - I_r)
    se, stats = fit_statistics(jnp.asarray(J), r, result, bool(np.all(ok)), inf_errors_unless_ok=True)
    return BranchFit(
        **kr_bar_fields(z[0], se[0]),
        beta0=jnp.asarray(model.unpack(z)[1]),
        beta0_se=se[1] if fit_beta0 else jnp.zeros(()),
        I_r_model=jnp.asarray(I), jacobian=jnp.asarray(J), solves_ok=jnp.asarray(ok),
        num_steps=num_steps, num_evaluations=model.count, fit_beta0=bool(fit_beta0), **stats,
    )
