r"""The bifurcation diagram of the closed ring as one call (fig. `PhaseDiagram`, sec. 7):
:func:`ring_diagram`.

1. Bifurcation points of the circular branch from the exact Jacobian (no closed form),
   checked as double points of the shooting discretisation
   (:func:`scenes.ring.circle_bifurcations`).
2. For each requested family and `n`: branch switching and pseudo-arclength continuation
   in `beta_n`, folds located by a bordered solve (:func:`scenes.ring.follow_branch`); on
   the coarse discretisation, handed over to the refined one where `|mu|` passes
   :data:`scenes.ring.MU_REFINE` (``docs/numerics.md``).
3. The stability of every point: the second variation of the discrete energy
   (:func:`stability.branch_stability`, ``docs/stability.md``), each point with the
   discretisation that computed it, and the circle's stable interval
   (:func:`stability.circle_stable_interval`).

The branches are independent: each one, then its stability, runs on a worker thread
(`workers`, 0: one per CPU, at most one per branch); a worker done with its own branch
takes part of another branch's stability (its points on the other discretisation).  A
side thread compiles (or loads) the continuation step while the calling thread finds the
circle's bifurcation points in step 1, then finds the circle's stable interval with the
stability's polish program (the circle's spectrum is that program without a step); the
calling thread, once the first branch has its first point, compiles that program or waits
for it.  JAX runs compiled code outside the GIL, so on 2 cores two branches take about as
long as the longer one, and the results are the same bit for bit as with one worker.  A
`KeyboardInterrupt` (Ctrl-C) stops every worker at its next point.

This module touches no file and prints nothing.  Finished pieces (a branch, a branch's
stability) go to an optional `store` as soon as they are finished, and a rerun with the
same settings takes them back instead of computing them again:

- ``store.load(name, settings) -> (arrays, meta) | None``: the piece saved under `name`
  (``"ridge_n2"``, ``"ridge_n2_stability"``, the circle's stable interval
  ``"circle_stability"``) if its ``meta["settings"]`` equals
  `settings` (a JSON-able dict), else `None`;
- ``store.save(name, arrays, meta)``: `arrays` a dict of NumPy arrays, `meta` a JSON-able
  dict that holds ``"settings"``.

:class:`MemoryStore` keeps them in a dict; the CLI's store writes ``<name>.npz``,
``.csv`` and ``.json`` (the JSON last: it marks the piece finished).  Progress comes out
through ``progress(name, total) -> handle`` (``handle.update(done, beta_n)`` after each
point, ``beta_n`` `None` for stability points, ``handle.close()``) and log lines through
``log(message)``.
"""

import copy
import functools
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from types import MappingProxyType
from typing import Protocol

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._arrays import to_device
from .._validation import check_n
from ..base_state import RingParameters, transition_beta_n
from ..solvers import MeshAdaptation, Shooting
from ..stability import branch_stability, circle_stable_interval
from ..stability._energy import EnergyGrid
from ..stability._equilibrium import _circle_state, branch_points_stability, dense_point_states
from ._criticality import circle_criticality
from ._ring import (
    MU_REFINE,
    BranchPointInfo,
    RingBranch,
    _branch_name,
    _frozen,
    circle_branch_points,
    circle_thresholds,
    default_algorithm,
    follow_branch,
    prepare_continuation,
)

FAMILIES = ("ridge", "centerline")

#: the ODE solvers of the segments, by name
DIAGRAM_SOLVERS = {"tsit5": diffrax.Tsit5, "dopri8": diffrax.Dopri8}

#: the store's name of the circle's stable interval (array `interval`: `(lo, hi)`)
CIRCLE_PIECE = "circle_stability"

#: lowest eigenvalues of the second variation kept per point
STABILITY_K = 4


def diagram_shootings(segments: int = 32, solver: str = "dopri8", steps_per_segment: int = 8,
                      refine_solver: str | None = None, refine_steps: int = 32):
    """The diagram's discretisation and its refined one (or `None`).

    With the same solver (`refine_solver` `None` or equal to `solver`) and `refine_steps` a
    multiple of `steps_per_segment`, the refined one integrates each segment as
    `refine_steps // steps_per_segment` pieces of `steps_per_segment` steps: `pieces` is
    traced, so both share their compiled programs (``docs/numerics.md``).

    **Arguments:** `segments`: shooting segments; `solver`, `refine_solver`: names in
    :data:`DIAGRAM_SOLVERS`; `steps_per_segment`: fixed steps of the coarse discretisation;
    `refine_steps`: steps per segment of the refined one (0: no refinement).

    **Returns:** `(shooting, refine)`: a :class:`solvers.Shooting` and one or `None`.

    **Raises:** `ValueError` for an unknown solver or a negative `refine_steps`.
    """
    for label, name in (("solver", solver), ("refine_solver", refine_solver)):
        if name is not None and name not in DIAGRAM_SOLVERS:
            raise ValueError(f"{label} must be one of {sorted(DIAGRAM_SOLVERS)}, got {name!r}.")
    if not (isinstance(refine_steps, (int, np.integer)) and refine_steps >= 0):
        raise ValueError(f"refine_steps must be 0 (off) or an integer >= 1, got {refine_steps!r}.")
    shooting = Shooting(num_segments=segments, steps_per_segment=steps_per_segment, solver=DIAGRAM_SOLVERS[solver]())
    if refine_steps == 0:
        return shooting, None
    refine_solver = refine_solver or solver
    if refine_solver == solver and refine_steps % steps_per_segment == 0:
        return shooting, Shooting(num_segments=segments, steps_per_segment=steps_per_segment,
                                  solver=DIAGRAM_SOLVERS[solver](), pieces=refine_steps // steps_per_segment)
    return shooting, Shooting(num_segments=segments, steps_per_segment=refine_steps,
                              solver=DIAGRAM_SOLVERS[refine_solver]())


def _names(x) -> tuple:
    return (x,) if isinstance(x, str) else tuple(x)


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


class DiagramSettings(eqx.Module):
    """What the diagram computes and how (the defaults are ``bistrip diagram``'s).

    - `families`: a subset of :data:`FAMILIES`; `ns`: wavenumbers, each an integer >= 2.
    - `shooting`, `refine`: the discretisation and the refined one or `None`, same
      segments (:func:`diagram_shootings`).
    - `max_points`: most points per branch; `beta_n_bounds`: `(lo, hi)`, `lo < hi` (default
      `hi = pi/2`: the flaps interpenetrate beyond); `amplitude`: branch-switching
      distance (its sign is chosen by :func:`scenes.ring.switch_amplitude`).
    - `stability_grid`: cells of the discrete energy for the stability of every point
      (0: skip it, else >= 8); `workers`: threads for the branches (0: one per CPU).
    - `mesh`: `None` (uniform segments) or a :class:`solvers.MeshAdaptation` (the mesh
      follows each branch, :func:`scenes.ring.follow_branch`).

    **Raises:** `ValueError` for any value outside those ranges.
    """

    families: tuple[str, ...] = eqx.field(default=FAMILIES, converter=_names)
    ns: tuple[int, ...] = eqx.field(default=(2,), converter=_names)
    shooting: Shooting = eqx.field(default_factory=lambda: diagram_shootings()[0])
    refine: Shooting | None = eqx.field(default_factory=lambda: diagram_shootings()[1])
    max_points: int = 80
    beta_n_bounds: tuple[float, float] = eqx.field(default=(-0.2, math.pi / 2), converter=tuple)
    amplitude: float = 0.05
    stability_grid: int = 128
    workers: int = 0
    mesh: MeshAdaptation | None = None

    def __check_init__(self):
        bad = [f for f in self.families if f not in FAMILIES]
        if bad:
            raise ValueError(f"families must be a subset of {FAMILIES}, got {self.families!r}.")
        for n in self.ns:
            check_n(n)
        if not isinstance(self.shooting, Shooting):
            raise ValueError(f"shooting must be a Shooting, got {self.shooting!r}.")
        if self.refine is not None and not isinstance(self.refine, Shooting):
            raise ValueError(f"refine must be a Shooting or None, got {self.refine!r}.")
        if self.refine is not None and self.refine.num_segments != self.shooting.num_segments:
            raise ValueError(f"refine must have the num_segments of shooting ({self.shooting.num_segments}), "
                             f"got {self.refine.num_segments}.")
        if not (_is_int(self.max_points) and self.max_points >= 1):
            raise ValueError(f"max_points must be an integer >= 1, got {self.max_points!r}.")
        if len(self.beta_n_bounds) != 2 or not all(math.isfinite(float(b)) for b in self.beta_n_bounds):
            raise ValueError(f"beta_n_bounds must be two finite numbers (lo, hi), got {self.beta_n_bounds!r}.")
        lo, hi = self.beta_n_bounds
        if not lo < hi:
            raise ValueError(f"beta_n_bounds must have lo < hi, got lo = {lo} and hi = {hi}.")
        if not (math.isfinite(float(self.amplitude)) and self.amplitude != 0):
            raise ValueError(f"amplitude must be a finite, nonzero distance, got {self.amplitude!r}.")
        if not (_is_int(self.stability_grid) and (self.stability_grid == 0 or self.stability_grid >= 8)):
            raise ValueError(f"stability_grid must be 0 (off) or an integer >= 8, got {self.stability_grid!r}.")
        if self.mesh is not None and not isinstance(self.mesh, MeshAdaptation):
            raise ValueError(f"mesh must be None or a MeshAdaptation, got {self.mesh!r}.")
        if not (_is_int(self.workers) and self.workers >= 0):
            raise ValueError(f"workers must be 0 (one per CPU) or an integer >= 1, got {self.workers!r}.")

    @property
    def grid(self) -> EnergyGrid | None:
        """The energy grid of the stability, or `None` (`stability_grid = 0`)."""
        return EnergyGrid(num_cells=self.stability_grid) if self.stability_grid else None

    def record(self, params: RingParameters) -> dict:
        """The JSON-able settings that a stored branch must match to be reused (the
        parameters and discretisations, the continuation's bounds; not `workers`, which
        changes nothing, nor the families and wavenumbers, which name the pieces)."""
        sh, fine = self.shooting, self.refine
        return dict(Kr_bar=float(params.Kr_bar), beta0=float(params.beta0), segments=int(sh.num_segments),
                    steps_per_segment=int(sh.steps_per_segment), solver=type(sh.solver).__name__,
                    refine_steps_per_segment=None if fine is None else fine.steps_total,
                    refine_solver=None if fine is None else type(fine.solver).__name__,
                    refine_mu=None if fine is None else MU_REFINE,
                    max_points=int(self.max_points), beta_n_bounds=[float(b) for b in self.beta_n_bounds],
                    amplitude=float(self.amplitude),
                    **({} if self.mesh is None else dict(mesh=dict(kind=self.mesh.kind, points=self.mesh.points,
                                                                   floor=self.mesh.floor, every=self.mesh.every,
                                                                   min_change=self.mesh.min_change))))

    def stability_record(self, params: RingParameters) -> dict:
        """:meth:`record` with the `stability_grid` and the `|mu|` bound of a resolved
        verdict (:data:`STABILITY_MU_TOL`): the settings of a stored stability."""
        return dict(self.record(params), stability_grid=int(self.stability_grid), resolved_mu=STABILITY_MU_TOL)


#: a point's stability verdict is **unresolved** (reported, never counted as a change of
#: stability) where its polish failed or where the branch's `|mu|` exceeds this: the
#: shooting discretisation that computed the point does not resolve it to the level at
#: which the continuation hands a branch over to the refined one (:data:`MU_REFINE`;
#: ``docs/stability.md``, *Unresolved verdicts*)
STABILITY_MU_TOL = MU_REFINE


def resolved_points(polished, mu, mu_tol: float = STABILITY_MU_TOL) -> np.ndarray:
    """Which points' stability verdicts the numerics support: `polished & (|mu| <= mu_tol)`
    (:data:`STABILITY_MU_TOL`), a boolean array.

    **Raises:** `ValueError` when the lengths differ or `mu_tol` is not a number > 0.
    """
    polished, mu = np.asarray(polished, dtype=bool), np.asarray(mu, dtype=float)
    if polished.shape != mu.shape:
        raise ValueError(f"polished and mu must have the same shape, got {polished.shape} and {mu.shape}.")
    if not (math.isfinite(float(mu_tol)) and mu_tol > 0):
        raise ValueError(f"mu_tol must be a finite number > 0, got {mu_tol!r}.")
    return polished & (np.abs(mu) <= mu_tol)


class RingBranchStability(eqx.Module):
    """The stability of every point of one branch (read-only NumPy arrays, first axis the
    branch's points; :class:`stability.BranchStability` has their meaning):
    `num_unstable`, `stable`, `polished`, `eigenvalues` `(P, STABILITY_K)`, `kkt_sampled`,
    `kkt`, `shift_rayleigh`, `beta_n_shift`; `abs_mu` (the branch's `|mu|` at each point)
    and `resolved` (:func:`resolved_points`: the verdicts the numerics support; the
    others are *unresolved*, and their counts are not stability changes)."""

    num_unstable: np.ndarray = eqx.field(converter=_frozen)
    stable: np.ndarray = eqx.field(converter=_frozen)
    polished: np.ndarray = eqx.field(converter=_frozen)
    eigenvalues: np.ndarray = eqx.field(converter=_frozen)
    kkt_sampled: np.ndarray = eqx.field(converter=_frozen)
    kkt: np.ndarray = eqx.field(converter=_frozen)
    shift_rayleigh: np.ndarray = eqx.field(converter=_frozen)
    beta_n_shift: np.ndarray = eqx.field(converter=_frozen)
    abs_mu: np.ndarray = eqx.field(converter=_frozen)
    resolved: np.ndarray = eqx.field(converter=_frozen)

    #: the arrays of :meth:`to_record`
    ARRAYS = ("num_unstable", "stable", "polished", "eigenvalues", "kkt_sampled", "kkt", "shift_rayleigh",
              "beta_n_shift", "abs_mu", "resolved")

    def to_record(self):
        """`(arrays, meta)`: the :data:`ARRAYS` and `{"num_points", "num_unresolved"}`."""
        return ({k: getattr(self, k) for k in self.ARRAYS},
                dict(num_points=len(self.num_unstable), num_unresolved=int(np.sum(~self.resolved))))

    @classmethod
    def from_record(cls, arrays, meta=None) -> "RingBranchStability":
        """The stability of :meth:`to_record`'s `arrays` (`meta` is not needed).

        **Raises:** `ValueError` when an array is missing.
        """
        missing = [k for k in cls.ARRAYS if k not in arrays]
        if missing:
            raise ValueError(f"a RingBranchStability record needs {missing}, got {sorted(arrays)}.")
        return cls(**{k: arrays[k] for k in cls.ARRAYS})

    def summary(self, beta_n) -> dict:
        """JSON-able: the number of unstable directions per point (`num_unstable`) and
        whether it is `resolved`; where it changes along the branch of points `beta_n`,
        between consecutive *resolved* points (an unresolved point between them is
        skipped: its count is not a verdict); the unresolved and the unpolished points
        (their `beta_n`) and how many are unresolved."""
        num, bn = self.num_unstable, np.asarray(beta_n)
        ok = np.flatnonzero(self.resolved)
        changes = [dict(between=[float(bn[i]), float(bn[j])], unstable_before=int(num[i]),
                        unstable_after=int(num[j]))
                   for i, j in zip(ok[:-1], ok[1:]) if num[i] != num[j]]
        return dict(num_unstable=[int(x) for x in num], resolved=[bool(x) for x in self.resolved],
                    changes=changes, num_unresolved=int(np.sum(~self.resolved)),
                    unresolved_points=[float(x) for x in bn[~self.resolved]],
                    unpolished_points=[float(x) for x in bn[~np.asarray(self.polished, dtype=bool)]])


def _run_in_order(tasks):
    return [task() for task in tasks]


def _stability_of_points(branch: RingBranch, params, settings: DiagramSettings, on_chunk,
                         run_all=_run_in_order) -> RingBranchStability:
    """:func:`stability.branch_stability` of every point of `branch`, each with the
    discretisation that computed it (`branch.refined`, and its mesh `branch.lengths`): one
    call per discretisation, the calls run by `run_all(tasks) -> results` (in order, or
    :meth:`_Job.share`; the points are independent, so the results do not depend on it)."""
    refined = np.asarray(branch.refined, dtype=bool)
    groups = [(flag, None) for flag in (False, True)] if branch.lengths is None else sorted(
        {(bool(f), ell.tobytes()) for f, ell in zip(refined, branch.lengths)})
    pieces = []
    for flag, key in groups:
        idx = np.flatnonzero(refined == flag) if key is None else np.flatnonzero(
            [(bool(f), ell.tobytes()) == (flag, key) for f, ell in zip(refined, branch.lengths)])
        if idx.size:
            pieces.append((idx, branch.shooting_of(int(idx[0]), settings.shooting, settings.refine)))

    def piece_stability(idx, shooting):
        return idx, branch_stability(branch.u[idx], branch.beta_n[idx], params, shooting, settings.grid,
                                     k=STABILITY_K, on_chunk=on_chunk)

    pieces.sort(key=lambda piece: -piece[0].size)  # the largest first
    data = {}
    for idx, r in run_all([functools.partial(piece_stability, *piece) for piece in pieces]):
        for f in RingBranchStability.ARRAYS[:-2]:  # abs_mu and resolved: from the branch, below
            v = np.asarray(getattr(r, f))
            if f not in data:
                data[f] = np.zeros((len(refined),) + v.shape[1:], v.dtype)
            data[f][idx] = v
    if not data:  # a branch without points
        r = branch_stability(branch.u, branch.beta_n, params, settings.shooting, settings.grid, k=STABILITY_K)
        data = {f: np.asarray(getattr(r, f)) for f in RingBranchStability.ARRAYS if hasattr(r, f)}
    data["abs_mu"] = np.abs(np.asarray(branch.mu, dtype=float))
    data["resolved"] = resolved_points(data["polished"], branch.mu)
    return RingBranchStability(**data)


#: :func:`base_state.transition_beta_n` as one program (op by op, four small ones)
_transition_beta_n = jax.jit(transition_beta_n)


def _newton_record(algorithm) -> dict:
    """The Newton tolerances of the continuation, as the summary reports them."""
    return dict(rtol=algorithm.newton.rtol, atol=algorithm.newton.atol, residual_tol=algorithm.newton.residual_tol)


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def branch_point_states(branch: RingBranch, k: int, params: RingParameters, settings: DiagramSettings,
                        points_per_segment: int = 16):
    """`(s, X)` of point `k` of a diagram's `branch` on a fine grid (`points_per_segment`
    per segment), with the discretisation of `settings` that computed it (the coarse or
    the refined one: :meth:`scenes.ring.RingBranch.shooting_of`), as one program
    (:func:`stability.equilibrium.dense_point_states`; :func:`scenes.ring.solution_states`
    computes the same op by op).  For a branch as soon as it is finished (`on_branch` of
    :func:`ring_diagram`), before the diagram is; :meth:`RingDiagram.point_states` after."""
    shooting = branch.shooting_of(k, settings.shooting, settings.refine)
    return dense_point_states(branch.u[k], float(branch.beta_n[k]), params, shooting, points_per_segment)


class RingDiagram(eqx.Module):
    """The result of :func:`ring_diagram`.

    - `params`, `settings`: what was computed.
    - `bifurcations`: the circle's branch points (:class:`scenes.ring.BranchPointInfo`),
      sorted by `beta_n`.
    - `branches`: one :class:`scenes.ring.RingBranch` per branch point, same order;
      `stability`: its :class:`RingBranchStability` each (`None` without a grid).
    - `circle_stable_interval`: `(lo, hi)` or `None` (no grid, or the circle unstable at
      `beta0` on it).
    - `workers`: threads used; `newton`: the continuation's Newton tolerances;
      `timings`: seconds per phase (`circle`, each computed branch and stability,
      `branches_wall`); `wall_time_s`; `loaded`: the names of the pieces taken from the
      store, sorted.
    """

    params: RingParameters
    settings: DiagramSettings
    bifurcations: tuple[BranchPointInfo, ...] = eqx.field(converter=tuple)
    branches: tuple[RingBranch, ...] = eqx.field(converter=tuple)
    stability: tuple[RingBranchStability | None, ...] = eqx.field(converter=tuple)
    circle_stable_interval: tuple[float, float] | None
    workers: int
    newton: MappingProxyType = eqx.field(converter=lambda d: MappingProxyType(dict(d)))
    timings: MappingProxyType = eqx.field(converter=lambda d: MappingProxyType(dict(d)))
    wall_time_s: float
    loaded: tuple[str, ...] = eqx.field(converter=tuple)

    @property
    def transition(self) -> float:
        """The over/undercurved transition `beta_n` (:func:`base_state.transition_beta_n`)."""
        return float(_transition_beta_n(self.params.Kr_bar, self.params.beta0))

    def branch(self, name: str) -> RingBranch:
        """The branch `name` (e.g. `"ridge_n2"`).

        **Raises:** `KeyError` when there is none of that name.
        """
        for b in self.branches:
            if b.name == name:
                return b
        raise KeyError(f"no branch {name!r}; the branches are {[b.name for b in self.branches]}.")

    def point_states(self, branch: RingBranch, k: int, points_per_segment: int = 16):
        """:func:`branch_point_states` of point `k` of `branch` with this diagram's
        parameters and settings."""
        return branch_point_states(branch, k, self.params, self.settings, points_per_segment)

    def summary(self, criticality: bool = False) -> dict:
        """A JSON-able summary: the parameters, the circle's branch points, per branch its
        `family, n, bifurcation, folds, covered_circles, end_reason, num_points,
        beta_n_range, max_abs_mu` and `stability` (:meth:`RingBranchStability.summary`),
        the circle's stable interval, the settings (:meth:`DiagramSettings.record`), the
        workers, the Newton tolerances, the wall time and the timings.  With
        `criticality`, per branch also `a2` and `criticality` of its branch point
        (:func:`scenes.criticality.circle_criticality` on `settings.shooting`; the branches
        are not touched)."""
        branches = []
        for b, stab in zip(self.branches, self.stability):
            meta = b.to_record()[1]
            empty = len(b.beta_n) == 0
            crit = circle_criticality(self.params, b.family, b.n, self.settings.shooting) if criticality else None
            crit = {} if crit is None else dict(a2=float(crit.a2), criticality=crit.criticality)
            branches.append(dict(
                {k: meta[k] for k in ("family", "n", "bifurcation", "folds", "covered_circles", "end_reason",
                                      "num_points")},
                beta_n_range=None if empty else [float(np.min(b.beta_n)), float(np.max(b.beta_n))],
                max_abs_mu=None if empty else float(np.max(np.abs(b.mu))),
                stability=None if stab is None else stab.summary(b.beta_n), **crit))
        interval = self.circle_stable_interval
        return dict(
            Kr_bar=float(self.params.Kr_bar), beta0=float(self.params.beta0), transition=self.transition,
            circle_bifurcations=[dict(family=bp.family, n=int(bp.n), beta_n=float(bp.beta_n),
                                      null_dim=int(bp.null_dim)) for bp in self.bifurcations],
            branches=branches,
            circle_stable_interval=None if interval is None else [_finite_or_none(x) for x in interval],
            stability_grid=self.settings.stability_grid or None, settings=self.settings.record(self.params),
            workers=self.workers, newton=dict(self.newton), wall_time_s=self.wall_time_s,
            timings_s=dict(self.timings))


class DiagramStore(Protocol):
    """Where finished pieces of a diagram are kept (module docstring)."""

    def load(self, name: str, settings: dict):
        """`(arrays, meta)` saved under `name` with ``meta["settings"] == settings``, else `None`."""

    def save(self, name: str, arrays: dict, meta: dict) -> None:
        """Keep `arrays` (NumPy) and `meta` (JSON-able, with ``"settings"``) under `name`."""


class MemoryStore:
    """A :class:`DiagramStore` in a dict (notebooks, tests): `pieces[name] = (arrays, meta)`,
    copies in and out."""

    def __init__(self):
        self.pieces = {}
        self._lock = threading.Lock()

    def load(self, name: str, settings: dict):
        with self._lock:
            found = self.pieces.get(name)
        if found is None or found[1].get("settings") != settings:
            return None
        arrays, meta = found
        return {k: np.array(v) for k, v in arrays.items()}, copy.deepcopy(meta)

    def save(self, name: str, arrays: dict, meta: dict) -> None:
        with self._lock:
            self.pieces[name] = ({k: np.array(v) for k, v in arrays.items()}, copy.deepcopy(meta))


class _NoBar:
    def update(self, done, beta_n=None):
        pass

    def close(self):
        pass


def _no_progress(name, total):
    return _NoBar()


def _quiet(message):
    pass


def _workers(requested: int, num_jobs: int) -> int:
    """Threads for the branches: `requested`, or (0) one per CPU this process may use,
    at most one per branch."""
    if requested:
        return max(1, min(requested, num_jobs))
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cpus, num_jobs))


class _Cancelled(Exception):
    """Raised inside a worker at its next point once the run is interrupted."""


class _Shared:
    """A task that whichever thread starts it first runs (the others' calls return at
    once); `wait()` gives its result or raises its exception."""

    def __init__(self, fn):
        self.fn, self.result, self.error = fn, None, None
        self.claimed, self.lock, self.finished = False, threading.Lock(), threading.Event()

    def __call__(self):
        with self.lock:
            if self.claimed:
                return
            self.claimed = True
        try:
            self.result = self.fn()
        except BaseException as e:  # handed to the thread that waits for it
            self.error = e
        finally:
            self.finished.set()

    def wait(self):
        self.finished.wait()
        if self.error is not None:
            raise self.error
        return self.result


def share_tasks(pool, tasks):
    """The results of `tasks` (callables), in order, computed by the calling thread and
    any worker of `pool` (a `concurrent.futures` executor, or `None`) that is free: all
    but the first are queued on the pool, the calling thread runs the first and then every
    one that no worker has started, then waits for the others (so it never waits for a
    task that nobody runs).  An exception of a task is raised here."""
    shared = [_Shared(task) for task in tasks]
    if pool is not None:
        for task in shared[1:]:
            pool.submit(task)
    for task in shared:
        task()
    return [task.wait() for task in shared]


class _Job:
    """One branch of the diagram, start to finish, in a worker thread: taken from the
    store or switched onto and continued, saved, then the stability of its points (taken
    or computed, saved).  Branches are independent, so the workers share nothing but the
    compiled code (``docs/numerics.md``), and the stability of a branch computed on two
    discretisations (the ridge's coarse and refined points): a worker that has finished its
    own jobs takes one of the two (:meth:`share`).
    """

    def __init__(self, params, settings: DiagramSettings, algorithm, store, progress, log, timings,
                 on_branch=None):
        self.params, self.settings, self.algorithm = params, settings, algorithm
        self.store, self.progress, self.log, self.timings = store, progress, log, timings
        self.on_branch = on_branch
        self.record = settings.record(params)
        self.stability_record = settings.stability_record(params)
        self.loaded = []
        #: set once the first branch has its first point (the continuation step is then
        #: compiled) or is done: where the side thread does not have the step, the other
        #: workers wait for it instead of compiling the same step a second time in parallel
        self.warmed = threading.Event()
        #: set once the side thread has compiled the continuation step (or will not): the
        #: first worker waits for it, so that no route compiles the step twice at once
        self.prepared = threading.Event()
        #: the side thread has the continuation step: every worker starts once `prepared`
        #: is set (their switches' null spaces, one SVD each, then run side by side)
        self.step_ready = False
        self.cancel = threading.Event()
        self.pool = None

    def share(self, tasks):
        """:func:`share_tasks` on the pool of the running diagram."""
        return share_tasks(self.pool, tasks)

    def _load(self, name, record):
        found = None if self.store is None else self.store.load(name, record)
        if found is not None:
            self.loaded.append(name)
            self.log(f"{name}: loaded (finished earlier)")
        return found

    def _save(self, name, arrays, meta, record):
        if self.store is not None:
            self.store.save(name, arrays, dict(meta, settings=record))

    def stability_stored(self, bps) -> bool:
        """Whether every branch's stability is in the store with these settings (a resumed
        run: nothing to compile the polish for)."""
        return self.store is not None and all(
            self.store.load(f"{_branch_name(bp.family, bp.n)}_stability", self.stability_record) is not None for bp in bps)

    def _check(self):
        if self.cancel.is_set():
            raise _Cancelled

    def _branch(self, position, bp, name) -> RingBranch:
        found = self._load(name, self.record)
        if found is not None:
            return RingBranch.from_record(*found)
        bar = self.progress(name, self.settings.max_points)
        done = 0

        def tick(i, u, p):
            nonlocal done
            self._check()
            if position == 0:
                self.warmed.set()
            done += 1
            bar.update(done, float(p))

        t = time.time()
        try:
            rb = follow_branch(bp, self.params, self.settings.shooting, self.algorithm,
                               amplitude=self.settings.amplitude, beta_n_bounds=self.settings.beta_n_bounds,
                               callback=tick, refine=self.settings.refine, mesh=self.settings.mesh)
        finally:
            bar.close()
        self.timings[name] = time.time() - t
        self._save(name, *rb.to_record(), self.record)
        self.log(f"{name}: {len(rb.beta_n)} points, folds {['%.6f' % f for f in rb.folds]}, covered circles "
                 f"{[(c.beta_n, c.m) for c in rb.covered_circles]}, end: {rb.end_reason}")
        return rb

    def _stability(self, name, branch) -> RingBranchStability:
        stem = f"{name}_stability"
        found = self._load(stem, self.stability_record)
        if found is not None:
            return RingBranchStability.from_record(*found)
        bar = self.progress(stem, len(branch.beta_n))
        done = 0
        lock = threading.Lock()  # two threads may share the branch's points (share)

        def on_chunk(m):
            nonlocal done
            with lock:
                done += m
                bar.update(done, None)
            self._check()

        t = time.time()
        try:
            stab = _stability_of_points(branch, self.params, self.settings, on_chunk, self.share)
        finally:
            bar.close()
        self.timings[stem] = time.time() - t
        self._save(stem, *stab.to_record(), self.stability_record)
        return stab

    def __call__(self, position, bp):
        self.prepared.wait()
        if position > 0 and not self.step_ready:
            self.warmed.wait()
        self._check()
        name = _branch_name(bp.family, bp.n)
        try:
            branch = self._branch(position, bp, name)
        finally:  # loaded, finished or failed: the others need not wait any longer
            if position == 0:
                self.warmed.set()
        if self.on_branch is not None:
            self.on_branch(branch)
        stab = None if self.settings.grid is None else self._stability(name, branch)
        return branch, stab

    def warm_up_stability(self):
        """Compile the stability polish on the calling thread while the workers follow
        their branches, once the first has its first point (its continuation step
        compiled): one polish of the circle at `beta0` through the route of the branches'
        stability, so that they find the program compiled when they finish (the polish's
        tracing and compilation take ~11 s, which two workers would wait for after their
        first branch; ``docs/numerics.md``).  Where the side thread finds the circle's
        interval it usually compiles the program first (the same program): this thread
        then waits for it, and the warm-up is one polish."""
        self.warmed.wait()
        if self.cancel.is_set():
            return
        grid = self.settings.grid
        # the circle as one program, that of the circle's spectrum (op by op it would load
        # ~25 small programs in a new process)
        x0 = np.asarray(_circle_state(self.params, grid, to_device(1.0)))[None]
        branch_points_stability(x0, self.params, np.asarray([float(self.params.beta_n)]), grid, k=STABILITY_K,
                                mode="beta_n")

    def circle_interval(self):
        """The circle's stable interval on the grid (taken from the store, or found and
        saved there as :data:`CIRCLE_PIECE`), or `None` without a grid or when the circle is
        unstable at `beta0` on it."""
        if self.settings.grid is None:
            return None
        found = self._load(CIRCLE_PIECE, self.stability_record)
        if found is not None:
            return tuple(float(x) for x in found[0]["interval"])
        try:
            interval = tuple(float(x) for x in circle_stable_interval(self.params.Kr_bar, self.params.beta0,
                                                                      self.settings.grid, k=STABILITY_K))
        except ValueError as e:
            self.log(f"circle: no stable interval around beta0 ({e})")
            return None
        self._save(CIRCLE_PIECE, {"interval": np.asarray(interval)}, {}, self.stability_record)
        return interval

    def run(self, bps, workers, interval):
        """`([(branch, stability)], circle_interval)`: every branch point's job, in the order
        of `bps`, on `workers` threads, while this thread warms up the stability, then
        takes the circle's stable interval from `interval()` (:func:`_side_work`, which
        waits for the thread that finds it).  An exception here (Ctrl-C) or in a worker
        stops every worker at its next point; the pieces finished by then are in the store."""
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="branch") as pool:
            self.pool = pool
            futures = [pool.submit(self, i, bp) for i, bp in enumerate(bps)]
            try:
                if bps and self.settings.grid is not None and not self.stability_stored(bps):
                    self.warm_up_stability()
                found = interval()
                return [f.result() for f in futures], found
            except BaseException:
                self.cancel.set()
                self.prepared.set()
                self.warmed.set()
                for f in futures:
                    f.cancel()
                raise
            finally:
                self.pool = None  # a worker still running shares with nobody


def _continues(job: "_Job") -> bool:
    """Whether the diagram continues a branch on the uniform mesh (not every branch is in
    the store, no adaptive mesh, whose steps run on meshes of their own): then it runs the
    continuation step."""
    names = [_branch_name(family, n) for n in job.settings.ns for family in job.settings.families]
    return job.settings.mesh is None and not (job.store is not None and all(
        job.store.load(name, job.record) is not None for name in names))


def _side_work(job: "_Job", continued: bool):
    """A thread that, while the calling thread finds the circle's bifurcation points (on
    one core), compiles (or loads) the branches' continuation step
    (:func:`prepare_continuation`, where `continued`, :func:`_continues`; a failure there
    is left to the branches, which then compile the step themselves), then finds the
    circle's stable interval (:meth:`_Job.circle_interval`), which the diagram reports at its end."""
    params, settings = job.params, job.settings
    out = {}

    def run():
        try:
            if continued:
                prepare_continuation(params, settings.shooting, job.algorithm, refine=settings.refine)
                job.step_ready = True
        except Exception:  # noqa: BLE001 - the branches compile the step themselves
            pass
        finally:
            job.prepared.set()
        try:
            out["interval"] = job.circle_interval()
        except BaseException as e:  # noqa: BLE001 - handed to the thread that waits for it
            out["error"] = e

    thread = threading.Thread(target=run, name="side-work", daemon=True)
    thread.start()

    def interval():
        thread.join()
        if "error" in out:
            raise out["error"]
        return out["interval"]

    return interval


def ring_diagram(params: RingParameters, settings: DiagramSettings, *, store: DiagramStore | None = None,
                 progress=None, log=None, on_branch=None) -> RingDiagram:
    r"""The bifurcation diagram of the ring (fig. `PhaseDiagram`, sec. 7; module docstring):
    the circle's branch points in `settings.beta_n_bounds`, every requested branch with its
    folds and covered-circle crossings, the stability of every point and the circle's
    stable interval.

    **Arguments:**

    - `params`: the ring (`Kr_bar`, `beta0`; `beta_n` is where the stability warm-up
      polishes the circle, e.g. `beta0`).
    - `settings`: a :class:`DiagramSettings`.
    - `store`: an optional :class:`DiagramStore` (e.g. :class:`MemoryStore`): finished
      pieces are saved there, and pieces saved with the same settings are taken back.
    - `progress`: optional `progress(name, total) -> handle` (module docstring), called
      from the worker threads; `log`: optional `log(message)` for status lines.
    - `on_branch`: optional `on_branch(branch)`, called from the worker thread with each
      :class:`scenes.ring.RingBranch` once it is finished or taken from the store, before
      its stability (the CLI draws a branch's pictures meanwhile, on a thread of its own:
      :func:`branch_point_states` gives its points' states).  It should return at once;
      an exception there stops the diagram as a worker's does.

    **Returns:** a :class:`RingDiagram`.

    **Raises:** `KeyboardInterrupt` and any worker's exception, after every worker stopped
    at its next point.
    """
    if not isinstance(settings, DiagramSettings):
        raise ValueError(f"settings must be a DiagramSettings, got {type(settings).__name__}.")
    progress, log = progress or _no_progress, log or _quiet
    t0 = time.time()
    bounds = tuple(float(b) for b in settings.beta_n_bounds)
    ns = tuple(int(n) for n in settings.ns)
    algorithm = default_algorithm(settings.shooting, detection=dict(branch_points=False), max_points=settings.max_points)
    timings = {}
    job = _Job(params, settings, algorithm, store, progress, log, timings, on_branch)
    continued = _continues(job)
    interval = _side_work(job, continued)
    log(f"circle: bifurcation points for n = {list(ns)} in beta_n {bounds}")
    thresholds = circle_thresholds(params, bounds, ns=ns, families=settings.families)
    if continued:  # the null spaces from the branches' step, once the side thread has it
        job.prepared.wait()
    bps = circle_branch_points(thresholds, params, settings.shooting, algorithm=algorithm if continued else None)
    timings["circle"] = time.time() - t0
    for bp in bps:
        log(f"  {bp.family} n={bp.n} at beta_n = {bp.beta_n:.10f} (null dim {bp.null_dim})")
    workers = _workers(settings.workers, len(bps))
    t = time.time()
    results, interval = job.run(bps, workers, interval)
    timings["branches_wall"] = time.time() - t
    return RingDiagram(params=params, settings=settings, bifurcations=bps, branches=[b for b, _ in results],
                       stability=[s for _, s in results], circle_stable_interval=interval, workers=workers,
                       newton=_newton_record(algorithm), timings=timings, wall_time_s=time.time() - t0,
                       loaded=sorted(job.loaded))
