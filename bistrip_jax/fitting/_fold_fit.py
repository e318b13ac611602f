r"""Fit of the ridge stiffness `Kr_bar` (and optionally a common offset of `beta0`) to
observed **snap-back points** of rings: the natural angle `beta_n` at which a buckled ring
jumps back to the circle, i.e. the fold of its buckled branch (the turning point of the
subcritical ridge branch, fig. `PhaseDiagram`; the boundary of the bistability window
`[threshold, fold]`), computed from the shooting BVP `eq:auto-BVP` (sec. 7) augmented by
the fold condition (:mod:`bistrip_jax.scenes._ring_folds`).

**The experiment this fits.**  Several rings with creases of one material (a common
`Kr_bar`) are cut with removed sectors `gamma_i`, hence known circular angles `beta0_i`
(`eq:planar-beta0`).  On each, the crease's natural angle is lowered until the buckled
shape snaps back to the circle; that angle `beta_n_i` is the fold of the ridge branch of
wavenumber `n` (default 2) at `(Kr_bar, beta0_i)`:

    min over (log Kr_bar, [delta]) of  sum_i (beta_fold(Kr_bar, beta0_i + delta) - beta_n_i)**2.

`delta` (with `fit_beta0=True`) is one offset common to every `beta0_i`: a systematic
error of the measured sectors (or of the crease's effective `beta0`).  A single `beta0`
shared by all rings cannot be fitted together with `Kr_bar` from folds alone (every
observation is then the same point of the model: the Jacobian has rank 1); the offset is
identified only through the variation of `d beta_fold / d beta0` over the data's spread of
`beta0_i`, hence weakly (large standard errors unless the `beta0_i` differ by ~0.1 rad).

**The model.**  `beta_fold(Kr_bar, beta0)` is the last unknown of the fold system
`G(y; Kr_bar, beta0) = 0` (:func:`bistrip_jax.scenes.solve_fold`, Newton by
`optimistix`), and its derivatives `d beta_fold / d(Kr_bar, beta0)` come from the implicit
function theorem (`jax.jacfwd` through the root find, the fold system's exact JVP rule): no
finite differences.  The derivatives of the whole solution `y` come with them (two tangents
in forward mode), and give every later solve a first-order predictor.

**Warm starts.**  The first guesses come from one fold curve: the first fold of the branch
at `(Kr_bar_init, min beta0_i)` (:func:`bistrip_jax.scenes.start_fold`, one branch
continuation, unless `start=` gives a fold), continued in `Kr_bar` to `Kr_bar_init` when
the start lies elsewhere and then in `beta0` over the data's range
(:func:`bistrip_jax.scenes.fold_curve`, solved exactly at each `beta0_i`).  Each later
evaluation starts observation `i` from its last converged fold, moved by the tangent
`dy/dtheta (theta - theta_last)`.  A fold solve that fails (Newton did not converge, or it
fell onto the circle's solution of the fold system, amplitude below
:data:`CIRCLE_AMPLITUDE`) counts as a residual of :data:`FAILED_RESIDUAL` with a zero
Jacobian row (Levenberg--Marquardt rejects the step); it does not replace the warm start.
A failure at the initial guess raises; one at the optimum leaves `converged == False` with
the reason (no silent `NaN`).

Standard errors: `sigma**2 (J^T J)**-1`, `sigma**2 = RSS / (m - p)`, delta method for
`Kr_bar` (:func:`bistrip_jax.fitting._least_squares.jacobian_covariance`).  The fold
solves with their Jacobian are one ahead-of-time compiled function per data size and
fold system (a `jax.lax.map` over the observations: no batched LU), called through a host
callback (:func:`bistrip_jax.fitting._least_squares.callback_residuals`).
"""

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
from ..scenes._ring_folds import (
    FoldArgs,
    FoldCurve,
    default_fold_shooting,
    fold_amplitude,
    fold_args,
    fold_curve,
    solve_fold,
    start_fold,
)
from ..solvers.shooting import Shooting
from ._least_squares import (AbstractKrBarFit, callback_residuals, failed_solves, fit_statistics, kr_bar_fields,
                             levenberg_marquardt)

__all__ = ["FoldFit", "fit_folds", "fold_points", "fold_fit_curve"]

#: a failed fold solve counts as a residual this large (radians; folds are O(0.1))
FAILED_RESIDUAL = 1.0
#: below this amplitude (:func:`scenes._ring_folds.fold_amplitude`) a solution of the fold
#: system is the circle at its threshold (the fold system's second solution), not a fold
CIRCLE_AMPLITUDE = 1e-3


class FoldFit(AbstractKrBarFit):
    """Result of :func:`fit_folds` (angles in radians).

    - `Kr_bar`, `Kr_bar_se`, `log_Kr_bar`, `log_Kr_bar_se`: estimate and standard errors.
    - `beta0_offset`, `beta0_offset_se`: the fitted common offset of `beta0` (0 and 0
      unless `fit_beta0`); `beta0` `(m,)`: the data's `beta0_i` plus the offset.
    - `beta_n_model` `(m,)`: the folds at the optimum; `jacobian` `(m, p)`: `d residuals /
      d (log Kr_bar, [offset])` there (implicit function theorem); `folds` `(m, N + 1)`:
      the fold system's unknowns `(z, beta_n)` there.
    - `solves_ok` `(m,)`: each fold solve at the optimum converged on a fold.
    - the statistics of :class:`AbstractFit`: `residuals` (model minus data), `rss`,
      `residual_norm`, `sigma` (the estimated noise of the snap-back angles),
      `covariance` `(p, p)` (`inf` when a solve failed), `jac_condition`, `converged`,
      `result`, `num_steps`, `dof` (`m - p`).
    - `family`, `n`, `fit_beta0`, `num_evaluations` (static).
    """

    beta0: Float[Array, " m"]
    beta0_offset: Float[Array, ""]
    beta0_offset_se: Float[Array, ""]
    beta_n_model: Float[Array, " m"]
    jacobian: Float[Array, "m p"]
    folds: Float[Array, "m N1"]
    solves_ok: Array
    family: str = eqx.field(static=True)
    n: int = eqx.field(static=True)
    fit_beta0: bool = eqx.field(static=True)
    num_evaluations: int = eqx.field(static=True)

    def _failures(self) -> tuple:  # failed solves first: the optimiser's steps depend on them
        return self._inner_failure(), optx.RESULTS[self.result]

    def _inner_failure(self) -> str:
        return failed_solves(self.solves_ok, "the fold solve did not converge on a fold")

    def to_dict(self) -> dict:
        """The result as a JSON-able dict (floats and lists)."""
        f = lambda x: float(x)  # noqa: E731
        lst = lambda x: np.asarray(x).tolist()  # noqa: E731
        return dict(
            Kr_bar=f(self.Kr_bar), Kr_bar_se=f(self.Kr_bar_se), log_Kr_bar=f(self.log_Kr_bar),
            log_Kr_bar_se=f(self.log_Kr_bar_se), beta0_offset=f(self.beta0_offset),
            beta0_offset_se=f(self.beta0_offset_se), fit_beta0=bool(self.fit_beta0), family=self.family,
            n=int(self.n), beta0=lst(self.beta0), beta_n_model=lst(self.beta_n_model),
            residuals=lst(self.residuals), solves_ok=lst(self.solves_ok), residual_norm=f(self.residual_norm),
            sigma=f(self.sigma), dof=int(self.dof), jac_condition=f(self.jac_condition),
            converged=bool(self.converged), reason=self.reason, num_steps=int(self.num_steps),
            num_evaluations=int(self.num_evaluations))


# ----------------------------------------------------------------------------- the model

def _eval_raw(thetas, guesses, dynamic, static):
    """Folds at `thetas` `(m, 2)` from `guesses` `(m, N + 1)`, one after the other
    (`lax.map`): `(y (m, N+1), ok (m,), dy/dtheta (m, N+1, 2), amplitude (m,))`."""
    args = eqx.combine(dynamic, static)

    def one(a):
        th, y0 = a

        def f(t):
            y, ok = solve_fold(t, y0, args)
            return y, (y, ok)

        dy, (y, ok) = jax.jacfwd(f, has_aux=True)(th)
        return y, ok, dy, fold_amplitude(y, th, args)

    return jax.lax.map(one, (thetas, guesses))


_COMPILED: dict = {}


def _compiled_eval(thetas, guesses, dynamic, static):
    """Ahead-of-time compiled :func:`_eval_raw`, one per data size and fold system (a jitted
    function called from the optimiser's callback thread is traced again; the executable
    is not)."""
    leaves, treedef = jax.tree_util.tree_flatten(dynamic)
    key = (thetas.shape, guesses.shape, static, treedef, tuple((x.shape, str(x.dtype)) for x in leaves))
    if key not in _COMPILED:
        if len(_COMPILED) >= 8:
            _COMPILED.pop(next(iter(_COMPILED)))
        spec = lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype)  # noqa: E731
        fn = lambda th, g, d: _eval_raw(th, g, d, static)  # noqa: E731
        _COMPILED[key] = jax.jit(fn).lower(spec(thetas), spec(guesses), jax.tree_util.tree_map(spec, dynamic)).compile()
    return _COMPILED[key]


def _evaluate(thetas, guesses, args: FoldArgs):
    """NumPy `(y, ok, dy/dtheta)` of the folds at `thetas` from `guesses`; `ok` also
    requires a fold off the circle (:data:`CIRCLE_AMPLITUDE`)."""
    dynamic, static = eqx.partition(args, eqx.is_array)
    thetas, guesses = jnp.asarray(thetas, float), jnp.asarray(guesses, float)
    out = _compiled_eval(thetas, guesses, dynamic, static)(thetas, guesses, dynamic)
    y, ok, dy, amp = (np.asarray(x) for x in out)
    ok = ok & (np.abs(amp) > CIRCLE_AMPLITUDE) & np.all(np.isfinite(y), axis=1) \
        & np.all(np.isfinite(dy), axis=(1, 2))
    return y, ok, dy


def _start_guesses(Kr_bar, beta0, family, n, shooting, start, max_points):
    """Guesses `(m, N + 1)` of the folds at `(Kr_bar, beta0_i)` from one fold curve
    (module docstring) and the :class:`FoldArgs` of the fits; `ValueError` where the curve
    does not reach a `beta0_i`."""
    lo, hi = float(np.min(beta0)), float(np.max(beta0))
    if start is None:
        start = start_fold(RingParameters(Kr_bar, lo, 0.0), shooting, family, n)
    y, args = np.asarray(start[0]), start[1]
    Ks, bs = float(args.params.Kr_bar), float(args.params.beta0)
    if Ks != Kr_bar:  # continue the start fold in Kr_bar to Kr_bar_init
        c = fold_curve(args.params, family, n, vary="Kr_bar", to=Kr_bar, at=[Kr_bar], shooting=shooting,
                       max_points=max_points, start=(y, args))
        if not np.isfinite(c.at_beta_n[0]):
            raise ValueError(f"the fold curve in Kr_bar from the start fold (Kr_bar = {Ks:g}) did not reach "
                             f"Kr_bar_init = {Kr_bar:g} ({c.end_reason}): pass a start fold closer to it.")
        y = _solve_one(np.array([Kr_bar, bs]), _at_u(c, Kr_bar), args)
    params = RingParameters(Kr_bar, bs, float(y[-1]))
    args = fold_args(params, shooting, family, y, n=n)
    guesses = np.empty((beta0.shape[0], y.shape[0]))
    guesses[beta0 == bs] = y
    for sel, to in ((beta0 < bs, lo), (beta0 > bs, hi)):
        if not np.any(sel):
            continue
        values = np.unique(beta0[sel])
        c = fold_curve(params, family, n, vary="beta0", to=to, at=list(values), shooting=shooting,
                       max_points=max_points, start=(y, args))
        missing = values[~np.isfinite(c.at_beta_n)]
        if missing.size:
            raise ValueError(f"the fold curve in beta0 at Kr_bar = {Kr_bar:g} from beta0 = {bs:g} does not reach "
                             f"beta0 = {missing.tolist()} ({c.end_reason}): no fold of the {family} n = {n} branch "
                             "there (a supercritical bifurcation, or past the model's edge).")
        for v in values:
            guesses[beta0 == v] = _at_u(c, v)
    return guesses, args


def _at_u(curve: FoldCurve, value):
    """A guess of the fold at `curve.vary = value`: linear interpolation between the
    curve's points bracketing it (its nearest point if none does)."""
    P, U = np.asarray(getattr(curve, curve.vary)), curve.u
    for k in range(len(P) - 1):
        a, b = P[k], P[k + 1]
        if min(a, b) <= value <= max(a, b) and a != b:
            t = (value - a) / (b - a)
            return (1 - t) * U[k] + t * U[k + 1]
    return U[int(np.argmin(np.abs(P - value)))]


def _solve_one(theta, y0, args):
    y, ok = solve_fold(jnp.asarray(theta, float), jnp.asarray(y0), args)
    if not bool(ok):
        raise ValueError(f"the fold solve at (Kr_bar, beta0) = {tuple(np.asarray(theta).tolist())} did not converge.")
    return np.asarray(y)


class _WarmStartModel:
    """`evaluate(z) -> (beta_fold, J)` for :func:`callback_residuals`, each fold solve
    starting from the last converged one plus the tangent predictor (module docstring)."""

    def __init__(self, beta0, fit_beta0, data, guesses, args):
        self.beta0, self.fit_beta0, self.data, self.args = beta0, fit_beta0, data, args
        self.Y = np.asarray(guesses, float)
        self.dY = np.zeros(self.Y.shape + (2,))
        self.theta = None  # where Y was solved (None: guesses not solved yet)
        self.count = 0

    def thetas(self, z):
        K = float(np.exp(z[0]))
        off = float(z[1]) if self.fit_beta0 else 0.0
        return np.stack([np.full(self.beta0.shape, K), self.beta0 + off], axis=1)

    def solve(self, z):
        th = self.thetas(z)
        m = self.beta0.shape[0]
        if not np.all((th[:, 1] > 0) & (th[:, 1] < math.pi / 2)) or not np.all(np.isfinite(th)):
            return np.full(m, np.nan), np.zeros((m, 2)), np.zeros(m, bool), self.Y
        guess = self.Y if self.theta is None else self.Y + np.einsum("mij,mj->mi", self.dY, th - self.theta)
        y, ok, dy = _evaluate(th, guess, self.args)
        self.count += 1
        if self.theta is None:
            self.theta = th.copy()
        self.Y[ok], self.dY[ok], self.theta[ok] = y[ok], dy[ok], th[ok]
        # d beta_fold / d(log Kr_bar, offset) = (Kr_bar d/dKr_bar, d/dbeta0)
        J = np.stack([th[:, 0] * dy[:, -1, 0], dy[:, -1, 1]], axis=1)
        return y[:, -1], J, ok, y

    def __call__(self, z):
        b, J, ok, _ = self.solve(z)
        J = J if self.fit_beta0 else J[:, :1]
        return np.where(ok, b, self.data + FAILED_RESIDUAL), np.where(ok[:, None], J, 0.0)


def _check_fold_data(beta0, beta_n, fit_beta0):
    check_x64()
    beta0 = np.asarray(beta0, dtype=float)
    beta_n = np.asarray(beta_n, dtype=float)
    if beta0.ndim != 1 or beta_n.shape != beta0.shape:
        raise ValueError(f"beta0 and beta_n must be 1-d arrays of the same length, got shapes {beta0.shape} "
                         f"and {beta_n.shape}.")
    for name, a in (("beta0", beta0), ("beta_n", beta_n)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{name} has non-finite values (NaN or inf) at rows {bad[:10].tolist()}; remove or "
                             "fix those measurements.")
    p = 2 if fit_beta0 else 1
    if beta0.shape[0] < p + 1:
        raise ValueError(f"need at least {p + 1} snap-back points to fit Kr_bar"
                         + (" and a beta0 offset" if fit_beta0 else "")
                         + f" ({p} unknown{'s' if p > 1 else ''} and one degree of freedom for the standard "
                         f"errors), got {beta0.shape[0]}.")
    check_beta0(beta0)
    if fit_beta0 and np.unique(beta0).size < 2:
        raise ValueError("fit_beta0 needs rings of at least two different beta0: with one beta0 every "
                         "snap-back point is the same point of the model, and the offset is not identified.")
    bad = np.flatnonzero(~((beta_n > -math.pi / 2) & (beta_n < math.pi / 2)))
    if bad.size:
        raise ValueError(f"beta_n must lie in (-pi/2, pi/2) (radians), got values at rows {bad[:10].tolist()}.")
    return beta0, beta_n


def fold_points(Kr_bar, beta0, *, family: str = "ridge", n: int = 2, shooting: Shooting | None = None,
                start=None, max_points: int = 200):
    r"""The snap-back points (folds) of the `family`, `n` branch at `(Kr_bar, beta0_i)`:
    the model of :func:`fit_folds`, from one fold curve (module docstring).

    **Arguments:** `Kr_bar > 0`; `beta0` `(m,)` in `(0, pi/2)`; `family`, `n`: the branch;
    `shooting` (default :func:`scenes.default_fold_shooting`, Dopri8 32 x 8); `start`:
    `(y, args)` of a fold (:func:`scenes.start_fold`), anywhere on the fold surface
    reachable by a curve in `Kr_bar` then `beta0` (default: computed at
    `(Kr_bar, min beta0)`); `max_points` of each fold curve.

    **Returns:** `(beta_n (m,), d beta_n / d(Kr_bar, beta0) (m, 2), ok (m,), y (m, N + 1),
    args)`: the folds, their implicit derivatives, the converged flags, the fold system's
    unknowns and its :class:`scenes.FoldArgs` (for :func:`fit_folds`' `start`).

    **Raises:** `ValueError` for bad input, a branch without a fold, or a `beta0_i` that the
    fold curve does not reach.
    """
    check_x64()
    check_positive("Kr_bar", Kr_bar)
    check_n(n)
    beta0 = np.atleast_1d(np.asarray(beta0, dtype=float))
    check_beta0(beta0)
    sh = default_fold_shooting() if shooting is None else shooting
    guesses, args = _start_guesses(float(Kr_bar), beta0, family, int(n), sh, start, max_points)
    th = np.stack([np.full(beta0.shape, float(Kr_bar)), beta0], axis=1)
    y, ok, dy = _evaluate(th, guesses, args)
    return y[:, -1], dy[:, -1, :], ok, y, args


def fit_folds(
    beta0: Float[ArrayLike, " m"],
    beta_n: Float[ArrayLike, " m"],
    *,
    Kr_bar_init: float,
    fit_beta0: bool = False,
    family: str = "ridge",
    n: int = 2,
    shooting: Shooting | None = None,
    start=None,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 50,
    max_points: int = 200,
) -> FoldFit:
    r"""Fit `Kr_bar` (and optionally a common offset of `beta0`) to the snap-back angles
    `beta_n_i` observed on rings of circular angles `beta0_i` (module docstring).

    **Arguments:**

    - `beta0`, `beta_n`: 1-d arrays of the same length `m` (radians): each ring's circular
      ridge angle (`eq:planar-beta0` of its removed sector) and the natural angle at which
      its buckled shape snapped back to the circle.
    - `Kr_bar_init`: the initial guess of `Kr_bar` (the fold has no closed form; the
      threshold's closed form `eq:RidgeModeCriterion` with the snap-back angle in place of
      the threshold overestimates `Kr_bar`).
    - `fit_beta0`: also fit one offset common to every `beta0_i` (needs two different
      `beta0_i` at least).
    - `family`, `n`: the branch (default the ridge branch `n = 2`).
    - `shooting`: the discretisation (default :func:`scenes.default_fold_shooting`, Dopri8
      32 x 8: the diagram's); `start`: a fold `(y, args)` to begin the warm-start curve
      from (:func:`scenes.start_fold` or :func:`fold_points`' last two outputs), default one
      branch continuation at `(Kr_bar_init, min beta0_i)`.
    - `rtol`, `atol`, `max_steps`: Levenberg--Marquardt settings (in `log Kr_bar`; the
      folds are solved to 1e-11, so that much tighter tolerances stall on the model's
      own noise: with 1e-10, measured, 50 steps without convergence on Dopri8 32 x 8);
      `max_points` of each warm-start fold curve.

    **Returns:** :class:`FoldFit`; a fit whose fold solves fail at the optimum, or that does
    not converge, has `converged == False` and a `reason`.

    **Raises:** `ValueError` for bad data (shapes, NaN/inf, fewer than `p + 1` points, `beta0`
    outside `(0, pi/2)`, `beta_n` outside `(-pi/2, pi/2)`, `fit_beta0` with one `beta0`),
    bad settings, a branch without a fold, or fold solves that fail at the initial guess.
    """
    beta0, beta_n = _check_fold_data(beta0, beta_n, fit_beta0)
    check_positive("Kr_bar_init", Kr_bar_init)
    check_n(n)
    if family not in ("ridge", "centerline"):
        raise ValueError(f"family must be 'ridge' or 'centerline', got {family!r}.")
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}.")
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    sh = default_fold_shooting() if shooting is None else shooting
    K0 = float(Kr_bar_init)
    guesses, args = _start_guesses(K0, beta0, family, int(n), sh, start, max_points)
    model = _WarmStartModel(beta0, bool(fit_beta0), beta_n, guesses, args)
    p = 2 if fit_beta0 else 1
    z0 = np.array([math.log(K0), 0.0][:p])
    _, _, ok0, _ = model.solve(z0)
    if not np.all(ok0):
        bad = np.flatnonzero(~ok0).tolist()
        raise ValueError(f"the fold solves failed at the initial guess Kr_bar_init = {K0:.6g} at points {bad} "
                         f"(beta0 = {beta0[bad].tolist()}): Newton did not converge from the fold curve's guesses.")
    fn = callback_residuals(model, beta0.shape[0], p)
    z, result, num_steps = levenberg_marquardt(fn, jnp.asarray(z0), jnp.asarray(beta_n), float(rtol), float(atol),
                                               max_steps)
    z = np.asarray(z)
    b, Jfull, ok, y = model.solve(z)
    J = Jfull if fit_beta0 else Jfull[:, :1]
    r = jnp.asarray(np.where(ok, b, np.nan) - beta_n)
    se, stats = fit_statistics(jnp.asarray(np.where(ok[:, None], J, 0.0)), jnp.where(jnp.isfinite(r), r, 0.0),
                               result, bool(np.all(ok)), inf_errors_unless_ok=True)
    stats["residuals"] = r
    off = float(z[1]) if fit_beta0 else 0.0
    return FoldFit(
        **kr_bar_fields(z[0], se[0]), beta0=jnp.asarray(beta0 + off), beta0_offset=jnp.asarray(off),
        beta0_offset_se=se[1] if fit_beta0 else jnp.zeros(()), beta_n_model=jnp.asarray(np.where(ok, b, np.nan)),
        jacobian=jnp.asarray(J), folds=jnp.asarray(y), solves_ok=jnp.asarray(ok), family=family, n=int(n),
        fit_beta0=bool(fit_beta0), num_evaluations=model.count, num_steps=num_steps, **stats)


def fold_fit_curve(fit: FoldFit, beta0_range=None, *, shooting: Shooting | None = None,
                   max_points: int = 200) -> FoldCurve:
    """The fold curve in `beta0` at the fitted `Kr_bar` through the fit's folds (for a
    plot of data and model), from the fold of the smallest `beta0` to the largest (or over
    `beta0_range = (lo, hi)`, which must contain them), starting from the fit's own fold
    (no branch continuation); the fit's `beta0` values are solved exactly (`at`).

    **Raises:** `ValueError` for a fit whose solves failed at the optimum.
    """
    if not bool(np.all(np.asarray(fit.solves_ok))):
        raise ValueError("the fit's fold solves failed at the optimum: no fold curve to draw.")
    b0 = np.asarray(fit.beta0)
    k = int(np.argmin(b0))
    lo, hi = (float(b0.min()), float(b0.max())) if beta0_range is None else map(float, beta0_range)
    if not (lo <= b0.min() and b0.max() <= hi):
        raise ValueError(f"beta0_range {(lo, hi)} must contain the fit's beta0 values.")
    sh = default_fold_shooting() if shooting is None else shooting
    y = np.asarray(fit.folds[k])
    params = RingParameters(float(fit.Kr_bar), float(b0[k]), float(y[-1]))
    args = fold_args(params, sh, fit.family, y, n=fit.n)
    if lo < b0[k]:  # start at the lower end so that one curve covers the range
        c = fold_curve(params, fit.family, fit.n, vary="beta0", to=lo, at=[lo], shooting=sh, max_points=max_points,
                       start=(y, args))
        if not np.isfinite(c.at_beta_n[0]):
            raise ValueError(f"the fold curve does not reach beta0 = {lo:g} ({c.end_reason}).")
        y = _solve_one(np.array([float(fit.Kr_bar), lo]), _at_u(c, lo), args)
        params = RingParameters(float(fit.Kr_bar), lo, float(y[-1]))
        args = fold_args(params, sh, fit.family, y, n=fit.n)
    to = hi if hi > params.beta0 else float(params.beta0) + 1e-3
    return fold_curve(params, fit.family, fit.n, vary="beta0", to=to, at=list(np.unique(b0)), shooting=sh,
                      max_points=max_points, start=(y, args))
