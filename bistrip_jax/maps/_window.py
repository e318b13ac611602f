r"""The ridge branch's bistability window over `(Kr_bar, beta0)`: from the ridge
threshold `n = 2` (where the ridge branch leaves the circle) to the first fold of that
branch.  Between the two, for the default scene `[0.1775, 0.1956]` (paper: 0.177 and
0.196, fig. `PhaseDiagram`), the circle and the buckled ring coexist.  The paper gives it
for that scene; this module maps it over the parameters.

Per grid point, all under `jax.vmap` with fixed shapes:

1. **threshold**: the numeric ridge threshold `n = 2` from the exact co-rotating
   Jacobian (:mod:`maps.numeric`, computed first on the same grid and passed in);
2. **switch**: the circle's shooting unknowns at the threshold, the null vector of the
   phase-conditioned Jacobian (ridge relaxation; the last right singular vector), made
   `W`-orthogonal to the circle's exact tangent; first point on the hyperplane at
   distance `amplitude` along it (as `continuation.switch_branch`);
3. **continue**: `continuation.continue_branch_fixed` (pseudo-arclength, a fixed
   number `num_points` of rows, adaptive steps, `throw=False`), on the ridge
   formulation of `scenes.ring.ring_problem` (its stop condition: `beta` at the
   model's edge or `|mu| > MU_STOP`);
4. **fold**: the first sign change of `dp/ds` between valid points
   (`continuation.fold_mask`), located by `continuation.locate_fold` as the zero
   of `dp/ds` along the branch: each probe solves the bordered pseudo-arclength system
   `[F(x); (W t_a)^T (x - x_a - s t_a)] = 0` by Newton and its tangent from the bordered
   system `[[F_x], [(W t_a)^T]] t = e`; `optimistix.Bisection` finds the root in `s`
   (`p` near a fold is `p* - c (s - s*)^2`: an error `e` in `s` costs `c e^2` in `p`).

Each point gets a status (:mod:`maps.status`): `solved`, `threshold_failed`,
`switch_failed`, `fell_back` (the first point lies on the circle), `no_fold` (no fold
within `num_points`), `step_too_small`, `stop_condition`, `p_bound`,
`fold_not_located`; `threshold`, `fold` and `width` are `NaN` where not solved
(`threshold` is kept whenever the threshold itself was solved).

Discretisation: a fixed :class:`solvers.Shooting` for the whole grid (static shapes).
The default, 32 segments x 8 Tsit5 steps, is the diagram's; its accuracy is measured in
``docs/maps.md`` against a finer run.  Segments must grow with `Kr_bar`
(`solvers.shooting.default_num_segments`); where a grid point needs more, the branch
stops on `|mu|` and says so.
"""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._config import batched_lapack_safe
from ..base_state._params import RingParameters
from ..continuation import NewtonCorrector, PseudoArclength, continue_branch_fixed, fold_mask, locate_fold
from ..continuation._problem import wdot, wnorm
from ..model import state as st
from ..scenes._ring import default_algorithm, ring_problem
from ..solvers.shooting import Shooting, ShootingUnknowns, circle_unknowns, join_point, null_vector, split_point
from .status import RESULTS, to_code
from ._numeric import NumericThresholds, _checked, numeric_threshold_map
from ._tiles import fingerprint, run_tiles


class WindowSettings(eqx.Module):
    """Settings of the window map (the algorithm object).

    **Arguments:**

    - `shooting`: the discretisation (one compilation for the grid; its `pieces` is traced).
    - `continuation`: a `PseudoArclength` (default: `scenes.ring.default_algorithm`
      without branch-point detection).
    - `num_points`: continuation rows per point, the step budget (static).
    - `amplitude`: distance of the switched point from the circle (weighted norm).
    - `beta_n_bounds`: bounds of the continuation in `beta_n`.
    - `min_amplitude`: the first point must move `beta` by at least this (peak to peak
      over the nodes), else it fell back onto the circle.
    - `fold_atol`: bisection tolerance in arclength `s` (the fold's `p` error is about
      its square); `fold_max_steps`: bisection steps (static).
    """

    shooting: Shooting = eqx.field(default_factory=Shooting)  # `pieces` traced
    continuation: PseudoArclength | None = None
    num_points: int = eqx.field(static=True, default=16)
    amplitude: float = 0.05
    beta_n_bounds: tuple = (-math.pi / 2, math.pi / 2)
    min_amplitude: float = 1e-4
    fold_atol: float = 1e-7
    fold_max_steps: int = eqx.field(static=True, default=60)

    def __check_init__(self):
        if not (isinstance(self.num_points, int) and self.num_points >= 2):
            raise ValueError(f"num_points must be an integer >= 2, got {self.num_points!r}.")
        if not (math.isfinite(self.amplitude) and self.amplitude > 0):
            raise ValueError(f"amplitude must be finite and > 0, got {self.amplitude!r}.")
        if not (self.fold_atol > 0 and self.min_amplitude > 0):
            raise ValueError("fold_atol and min_amplitude must be > 0, got "
                             f"{self.fold_atol!r} and {self.min_amplitude!r}.")

    def algorithm(self) -> PseudoArclength:
        if self.continuation is not None:
            return self.continuation
        # Newton, the tangent predictor and their step control (the settings the window map
        # was measured with), not the ring's default Broyden corrector: under vmap its
        # fallback (a lax.cond) runs both correctors on every step
        return default_algorithm(self.shooting, max_points=self.num_points, corrector=NewtonCorrector(),
                                 steps=dict(ds_max=0.1, easy_newton_steps=4, predictor="tangent"),
                                 detection=dict(branch_points=False))

    def settings(self) -> dict:
        alg = self.algorithm()
        n, sc = alg.newton, alg.steps
        fields = {"ds": sc.ds, "ds_min": sc.ds_min, "ds_max": sc.ds_max, "newton_rtol": n.rtol,
                  "newton_atol": n.atol, "newton_max_steps": n.max_steps,
                  "residual_tol": n.residual_tol, "step_growth": sc.step_growth,
                  "easy_newton_steps": sc.easy_newton_steps, "min_tangent_cos": sc.min_tangent_cos,
                  "max_corrector_distance": sc.max_corrector_distance}
        fields["weights"] = None if alg.weights is None else np.asarray(alg.weights).tolist()
        sh = self.shooting
        return {"shooting": {"num_segments": sh.num_segments,
                             "steps_per_segment": sh.steps_per_segment,
                             "solver": type(sh.solver).__name__, "rtol": sh.rtol, "atol": sh.atol},
                "continuation": fields, "num_points": self.num_points,
                "amplitude": self.amplitude, "beta_n_bounds": list(map(float, self.beta_n_bounds)),
                "min_amplitude": self.min_amplitude, "fold_atol": self.fold_atol,
                "fold_max_steps": self.fold_max_steps}


def _switch_start(params: RingParameters, sh: Shooting, w, amplitude):
    """`(x_g, d)`: the switching guess and direction at the circle point `params`."""
    u_bp, du = circle_unknowns(params, sh)
    v, _ = null_vector(u_bp, params, sh, "ridge")
    t = join_point(du, 1.0)
    d = join_point(v, 0.0)
    d = d - wdot(w, d, t) / wdot(w, t, t) * t
    d = d / wnorm(w, d)
    x_bp = join_point(u_bp, params.beta_n)
    return x_bp + amplitude * d, d


def window_point(Kr_bar, beta0, threshold, threshold_status, win: WindowSettings):
    """The window at one grid point, from its ridge threshold `n = 2` (traced;
    vmappable).  The kernel of :func:`window_map`.

    **Returns:** dict of scalars: `threshold`, `fold`, `width`, `status`, `fold_mu`
    (the unfolding unknown at the fold: ~0 on true solutions), `fold_index`,
    `num_valid` (accepted continuation points), `newton_steps` (total).
    """
    sh = win.shooting
    alg = win.algorithm()
    thr_ok = threshold_status == to_code(RESULTS.solved)
    # a failed threshold still runs (fixed shapes) from a harmless circle point; masked
    bc = jnp.where(thr_ok, threshold, beta0 - 0.2)
    params = RingParameters(Kr_bar, beta0, bc)
    n1 = sh.num_unknowns + 1
    w = alg.weights if alg.weights is not None else jnp.ones(n1)
    xg, d = _switch_start(params, sh, w, win.amplitude)
    problem = ring_problem(params, sh, "ridge")
    br = continue_branch_fixed(problem, *split_point(xg), alg, win.num_points, direction=1,
                               p_bounds=win.beta_n_bounds, tangent0=d)
    X = jnp.concatenate([br.u, br.p[:, None]], axis=1)  # the points x = (u, p)
    tp = br.tangents[:, -1]
    valid = br.valid
    moved = jnp.ptp(sh.unpack(br.u[0], params).nodes[:, st.BETA]) >= win.min_amplitude
    mask = fold_mask(tp, valid)
    found = jnp.any(mask)
    i = jnp.argmax(mask)
    xf, located = locate_fold(problem, alg, X[i], br.tangents[i], X[i + 1], br.tangents[i + 1],
                              atol=win.fold_atol, max_steps=win.fold_max_steps)

    # the continuation's stop before a fold is the point's status, except the step budget
    stop = RESULTS.promote(br.result)
    before_fold = ((stop == RESULTS.step_too_small) | (stop == RESULTS.stop_condition)
                   | (stop == RESULTS.p_bound) | (stop == RESULTS.nonfinite))
    code = RESULTS.where(before_fold, stop, RESULTS.switch_failed)
    code = RESULTS.where(stop == RESULTS.max_points, RESULTS.no_fold, code)
    code = RESULTS.where(found, RESULTS.where(located, RESULTS.solved, RESULTS.fold_not_located), code)
    code = RESULTS.where(valid[0] & ~moved, RESULTS.fell_back, code)
    code = RESULTS.where(~valid[0], RESULTS.switch_failed, code)
    code = RESULTS.where(thr_ok, code, RESULTS.threshold_failed)
    solved = code == RESULTS.solved
    uf, pf = split_point(xf)
    fold = jnp.where(solved, pf, jnp.nan)
    return dict(threshold=jnp.where(thr_ok, threshold, jnp.nan), fold=fold,
                width=fold - threshold, status=to_code(code),
                fold_mu=jnp.where(solved, ShootingUnknowns.mu_of(uf), jnp.nan),
                fold_index=jnp.where(found, i, -1), num_valid=jnp.sum(valid),
                newton_steps=jnp.sum(jnp.where(valid, br.newton_steps, 0)))


def _kernel(Kr_bar, beta0, threshold, threshold_status, win):
    return window_point(Kr_bar, beta0, threshold, threshold_status, win)


def window_map(Kr_bar, beta0, win: WindowSettings | None = None, thresholds=None, *,
               tile_size: int = 2, devices=None, store=None, on_tile=None,
               batch: str | None = None):
    """The ridge bistability window `[threshold, fold]` (n = 2) on the grid
    `Kr_bar[K] x beta0[B]` (module docstring), vmapped, sharded over `devices`, tile by
    tile through `store` (as :func:`numeric.numeric_threshold_map`).

    **Arguments:** the grid; `win`: :class:`WindowSettings`; `thresholds`: the
    :class:`numeric.NumericThresholds` settings of step 1; tiles and devices as
    :func:`tiles.run_tiles`.

    **Returns:** dict of NumPy arrays: the grid, `threshold[K,B]`, `fold[K,B]`,
    `width[K,B]` (`NaN` where not solved), `status[K,B]`, `fold_mu`, `fold_index`,
    `num_valid`, `newton_steps`, `threshold_status[K,B]` (of step 1), and `"info"`.

    `batch`: `"vmap"` (every point of a device in one batched program) or `"serial"`
    (vmap over the devices, `lax.map` over each device's points); default `"vmap"`, except
    on the CPU backend, where the batched kernel (two or more points per device) deadlocked
    (jax 0.10.2: jaxlib's batched LAPACK kernels, the SVD of the switch and the LUs of the
    Newton solves, waited on tasks of their own busy thread pool).  With one OpenBLAS
    thread one such run finished (109 s), but the slow 2-device test hung in its batched
    1-device run with `OPENBLAS_NUM_THREADS=1` too (idle in `BlockUntilReady`), so the
    CPU default is `"serial"` (``docs/maps.md``, *CPU batching*).  Both give the same
    numbers (one per-point program).
    """
    if batch is None:
        batch = "vmap" if batched_lapack_safe() else "serial"
    if batch not in ("vmap", "serial"):
        raise ValueError(f"batch must be 'vmap' or 'serial', got {batch!r}.")
    win = WindowSettings() if win is None else win
    num = NumericThresholds() if thresholds is None else thresholds
    Kr, b0, _ = _checked(Kr_bar, beta0, [2])
    thr = numeric_threshold_map(Kr, b0, [2], num, devices=devices, store=store)
    KK, BB = np.meshgrid(Kr, b0, indexing="ij")
    settings = {"map": "ridge_window", "window": win.settings(), "thresholds": num.settings(),
                "tile_size": int(tile_size)}
    key = fingerprint(settings, Kr, b0)
    inputs = (KK.ravel(), BB.ravel(), thr["ridge"][:, :, 0].ravel(),
              thr["ridge_status"][:, :, 0].ravel())
    out, info = run_tiles(_kernel, inputs, win, tile_size=tile_size, devices=devices,
                          store=store, key=key, on_tile=on_tile, serial=batch == "serial")
    shaped = {k: v.reshape(Kr.size, b0.size) for k, v in out.items()}
    return {"Kr_bar": Kr, "beta0": b0, **shaped,
            "threshold_status": thr["ridge_status"][:, :, 0],
            "info": {**info, "key": key, "settings": settings, "batch": batch,
                     "thresholds_info": thr["info"]}}
