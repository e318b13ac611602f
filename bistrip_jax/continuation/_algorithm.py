"""The continuation algorithm and its settings, grouped as BifurcationKit's `NewtonPar`
inside `ContinuationPar`: `PseudoArclength(corrector, newton, steps, detection, weights,
max_points)`. Every group checks its values when it is built.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._correctors import AbstractCorrector, NewtonCorrector


def _check_positive(owner, module, names, zero_ok=False):
    """Each field of `names` a finite number `> 0` (`>= 0` with `zero_ok`), or `ValueError`."""
    for name in names:
        v = getattr(module, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
            raise ValueError(f"{owner}: {name} must be a finite number {'>=' if zero_ok else '>'} 0, got {v!r}.")


class NewtonSettings(eqx.Module):
    """Tolerances of every Newton (and chord) solve of a continuation.

    **Arguments:**

    - `rtol`, `atol`: optimistix tolerances (step `<= atol + rtol |x|` and max-norm of the
      previous residual `<= atol`).
    - `max_steps`: Newton iterations per corrector (static).
    - `residual_tol`: a point is accepted only if `max|F| <=` this at the returned point
      (default: `atol`).

    **Raises:** `ValueError` for a non-positive tolerance or `max_steps < 1`.
    """

    rtol: float = 1e-10
    atol: float = 1e-10
    max_steps: int = eqx.field(default=20, static=True)
    residual_tol: float | None = None

    def __check_init__(self):
        _check_positive("NewtonSettings", self, ("rtol", "atol"))
        if self.residual_tol is not None and not self.residual_tol > 0:
            raise ValueError(f"NewtonSettings: residual_tol must be > 0, got {self.residual_tol!r}.")
        if not self.max_steps >= 1:
            raise ValueError(f"NewtonSettings: max_steps must be >= 1, got {self.max_steps!r}.")

    @property
    def tolerance(self) -> float:
        """The largest accepted `max|F|` (and hyperplane residual): `residual_tol`, else `atol`."""
        return self.atol if self.residual_tol is None else self.residual_tol


#: the first guesses of a pseudo-arclength corrector (`StepControl.predictor`)
PREDICTORS = ("tangent", "quadratic")


class StepControl(eqx.Module):
    """Arclength steps: their size, growth and acceptance.

    **Arguments:**

    - `ds`: initial arclength step (weighted norm). `ds_min`, `ds_max`: bounds on it; the
      branch stops when a step fails at every size down to `ds_min`.
    - `step_growth`, `easy_newton_steps`: grow `ds` by this factor after a corrector that
      took at most this many steps (optimistix counts the confirming step: an exact guess
      takes 2, a quadratic convergence from a 1e-2 guess to 1e-12 takes 4).
    - `min_tangent_cos`: reject a step whose tangent turns by more than `arccos` of it.
    - `max_corrector_distance`: reject a step whose corrector moved farther than this
      times `ds` from the predictor.
    - `predictor` (static): the corrector's first guess.
      `"tangent"`: `x + ds t` (Keller's). `"quadratic"`: `x + ds t + ds^2 kappa / 2`, with
      `kappa = (t - t_prev) / ds_prev` the curvature of the branch from the last two
      tangents (zero at a start point): an error `O(ds^3)` instead of `O(ds^2)`, so fewer
      corrector steps. The hyperplane `t^T W (y - x - ds t) = 0` is the same for both, so
      at a given `ds` both correct onto the same point.

    **Raises:** `ValueError` for non-positive steps, `ds` outside `[ds_min, ds_max]`,
    `step_growth < 1`, `min_tangent_cos` outside `[-1, 1)`, an unknown `predictor`.
    """

    ds: float = 1e-2
    ds_min: float = 1e-8
    ds_max: float = 1e-1
    step_growth: float = 1.5
    easy_newton_steps: int = 4
    min_tangent_cos: float = 0.8
    max_corrector_distance: float = 1.0
    predictor: str = eqx.field(default="tangent", static=True)

    def __check_init__(self):
        _check_positive("StepControl", self, ("ds", "ds_min", "ds_max", "max_corrector_distance"))
        if not (self.ds_min <= self.ds <= self.ds_max):
            raise ValueError(
                "StepControl: need ds_min <= ds <= ds_max, got "
                f"ds_min={self.ds_min!r}, ds={self.ds!r}, ds_max={self.ds_max!r}."
            )
        if self.step_growth < 1:
            raise ValueError(f"StepControl: step_growth must be >= 1, got {self.step_growth!r}.")
        if not (-1 <= self.min_tangent_cos < 1):
            raise ValueError(f"StepControl: min_tangent_cos must lie in [-1, 1), got {self.min_tangent_cos!r}.")
        if self.predictor not in PREDICTORS:
            raise ValueError(f"StepControl: predictor must be one of {PREDICTORS}, got {self.predictor!r}.")


class Detection(eqx.Module):
    """Detection and location of special points (module `special_points`).

    **Arguments:**

    - `folds`: look for folds (sign changes of `dp/ds`); `branch_points`: compute
      `sigma_min` and `det_sign` at each point (one SVD and one LU per point; on the block
      route one structured factorisation and four steps of inverse iteration,
      `BlockJacobian.test_functions`) and look for branch points (both static).
    - `null_rtol`: relative tolerance for a singular value to count as zero (branch point
      acceptance, null-space dimension).
    - `dip_ratio`: a sampled local minimum of `sigma_min` is a branch-point candidate when
      it is below `dip_ratio` times the larger of its two neighbours.
    - `locate_rtol`, `locate_atol`, `locate_max_steps`: tolerances (in arclength) and
      steps of the searches that locate folds and branch points.
    - `locate_ptol`: the host fold search (`continue_branch`) also stops at the first probe
      whose estimated distance in `p` to the turn is at most `locate_ptol`: near a fold
      `p(s) = p* - c (s - s*)^2 / 2`, so a probe of slope `t_p = dp/ds` lies
      `t_p^2 / (2 c)` below `p*` (`c` the slope of `dp/ds` across the bracket).  `0` (the
      default): the arclength tolerances only.  The traced search (`first_fold`) ignores it.

    **Raises:** `ValueError` for non-positive `null_rtol` or `locate_atol`, or a negative
    `locate_ptol`.
    """

    folds: bool = eqx.field(default=True, static=True)
    branch_points: bool = eqx.field(default=True, static=True)
    null_rtol: float = 1e-6
    dip_ratio: float = 0.5
    locate_rtol: float = 1e-13
    locate_atol: float = 1e-14
    locate_max_steps: int = eqx.field(default=200, static=True)
    locate_ptol: float = 0.0

    def __check_init__(self):
        _check_positive("Detection", self, ("null_rtol", "locate_atol"))
        _check_positive("Detection", self, ("locate_ptol",), zero_ok=True)


class PseudoArclength(eqx.Module):
    """Pseudo-arclength continuation with adaptive steps (the algorithm object).

    **Arguments:**

    - `corrector`: an `AbstractCorrector`: `NewtonCorrector()` (default) or
      `ChordCorrector(max_steps)` (one Jacobian per point instead of one per Newton step).
    - `newton`: a `NewtonSettings` (tolerances of every solve).
    - `steps`: a `StepControl` (arclength steps).
    - `detection`: a `Detection` (folds, branch points, their location).
    - `weights`: `W = diag(weights)`, shape `(N + 1,)` (last entry for `p`), positive;
      default all ones. Choose `w_i ~ 1 / (typical size of du_i/dp)^2`.
    - `max_points`: most points of a branch from `continue_branch` (start included; static).

    **Raises:** `ValueError` for a group of the wrong type, `max_points < 1`, or
    non-positive weights.
    """

    corrector: AbstractCorrector = eqx.field(default_factory=NewtonCorrector)
    newton: NewtonSettings = eqx.field(default_factory=NewtonSettings)
    steps: StepControl = eqx.field(default_factory=StepControl)
    detection: Detection = eqx.field(default_factory=Detection)
    weights: Float[Array, " N1"] | None = None
    max_points: int = eqx.field(default=1000, static=True)

    def __check_init__(self):
        for name, cls in (("corrector", AbstractCorrector), ("newton", NewtonSettings),
                          ("steps", StepControl), ("detection", Detection)):
            v = getattr(self, name)
            if not isinstance(v, cls):
                raise ValueError(f"PseudoArclength: {name} must be a {cls.__name__}, got {v!r}.")
        if not self.max_points >= 1:
            raise ValueError(f"PseudoArclength: max_points must be >= 1, got {self.max_points!r}.")
        if self.weights is not None and not isinstance(self.weights, jax.core.Tracer):
            w = np.asarray(self.weights)
            if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ValueError(
                    "PseudoArclength: weights must be a 1-D array of finite positive "
                    f"numbers of shape (N + 1,), got {w!r}."
                )

    def weights_for(self, n1: int, dtype):
        """`weights` as an array of shape `(n1,)` (all ones when not given)."""
        if self.weights is None:
            return jnp.ones(n1, dtype=dtype)
        return jnp.asarray(self.weights, dtype=dtype)
