r"""``bistrip diagram``: the main job, the bifurcation diagram of the closed ring
(fig. `PhaseDiagram`, sec. 7).

1. Bifurcation points of the circular branch from the exact Jacobian (no closed form),
   checked as double points of the shooting discretisation.
2. For each requested family and ``n``: branch switching and pseudo-arclength
   continuation in ``beta_n``, folds located by a bordered solve; on Dopri8 8 steps per
   segment, handed over to Dopri8 32 steps (each segment as 4 pieces of 8 steps: the same
   compiled programs) where ``|mu|`` passes 1e-6 (the ridge branch as ``beta`` localises
   towards 0 after its fold; ``--refine-steps 0`` keeps one discretisation;
   ``docs/numerics.md``).
3. Files in ``--out``: ``branches/<family>_n<n>.npz`` and ``.csv`` (one per finished branch,
   written as soon as it is finished: an interrupted run keeps them and a rerun with the
   same settings resumes from them), ``diagram.png``, ``beta_profiles.png``,
   ``solution_*.png`` (3-D pictures), ``diagram.json`` (parameters, tolerances, versions,
   special points).

4. Stability of every point (``--stability-grid``, default 128 cells; 0 skips it): the
   second variation of the discrete energy (``stability.branch_stability``,
   ``docs/stability.md``), saved as ``branches/<name>_stability.npz`` (resumable too); the
   diagram draws stable parts solid and unstable parts dashed.

The branches are independent: each one, then its stability, runs on a worker thread
(``--workers``, default one per CPU, at most one per branch), the circle's stable interval
meanwhile on the main thread.  JAX runs compiled code outside the GIL, so on 2 cores two
branches take about as long as the longer one; the files are the same bit for bit as
with ``--workers 1`` (tests).

``--json`` prints a summary with, per branch, ``family, n, bifurcation, folds,
covered_circles, end_reason, stability`` (unstable directions per point and where they
change), and the circle's stable interval.
"""

import csv
import math
import time
from pathlib import Path

import diffrax
import numpy as np

from ..base_state import RingParameters, transition_beta_n
from ..solvers import Shooting
from . import _common

FAMILIES = ("ridge", "centerline")
SOLVERS = {"tsit5": diffrax.Tsit5, "dopri8": diffrax.Dopri8}


def add_parser(subparsers):
    p = subparsers.add_parser("diagram", help="bifurcation diagram of the ring (main job, sec. 7)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--Kr", dest="Kr_bar", type=float, default=155.0, help="Kr_bar > 0 (default 155)")
    p.add_argument("--beta0", type=float, default=0.535, help="beta0 in (0, pi/2) (default 0.535)")
    p.add_argument("--n", type=_common.number, nargs="+", default=[2], help="wavenumbers (default 2)")
    p.add_argument("--families", default="ridge,centerline", help="comma list of ridge,centerline")
    p.add_argument("--out", default="out/diagram", help="output folder (default out/diagram)")
    p.add_argument("--segments", type=int, default=32,
                   help="shooting segments (default 32)")
    p.add_argument("--solver", choices=sorted(SOLVERS), default="dopri8",
                   help="diffrax solver of the segments (default dopri8)")
    p.add_argument("--steps-per-segment", type=int, default=8,
                   help="fixed steps per segment (default 8)")
    p.add_argument("--refine-solver", choices=sorted(SOLVERS), default=None,
                   help="solver of the refined discretisation (default: that of --solver)")
    p.add_argument("--refine-steps", type=int, default=32,
                   help="steps per segment of the refined discretisation, which takes a branch over where "
                        "|mu| passes 1e-6 (scenes.ring.MU_REFINE: the ridge branch as beta localises towards 0 "
                        "after its fold; default 32; 0: no refinement).  With the same solver and a multiple "
                        "of --steps-per-segment, each segment is integrated as pieces of --steps-per-segment "
                        "steps, and both discretisations share their compiled programs")
    p.add_argument("--max-points", type=int, default=80, help="most points per branch (default 80)")
    p.add_argument("--beta-n-min", type=float, default=-0.2, help="lower bound of beta_n (default -0.2)")
    p.add_argument("--beta-n-max", type=float, default=math.pi / 2,
                   help="upper bound of beta_n (default pi/2: the flaps interpenetrate beyond)")
    p.add_argument("--amplitude", type=float, default=0.05, help="branch-switching distance (default 0.05)")
    p.add_argument("--stability-grid", type=int, default=128,
                   help="cells of the discrete energy for the stability of every point (default 128, "
                        "~0.03 s a point; 0: skip)")
    p.add_argument("--workers", type=int, default=0,
                   help="threads for the branches, which are independent (default 0: one per CPU, at most "
                        "one per branch; 1: one after the other; the results do not depend on it)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the pictures")
    return p


def _settings(args, params, shooting, refine):
    from ..scenes.ring import MU_REFINE

    return dict(Kr_bar=float(params.Kr_bar), beta0=float(params.beta0), segments=shooting.num_segments,
                steps_per_segment=shooting.steps_per_segment, solver=type(shooting.solver).__name__,
                refine_steps_per_segment=None if refine is None else refine.steps_total,
                refine_solver=None if refine is None else type(refine.solver).__name__,
                refine_mu=None if refine is None else MU_REFINE,
                max_points=args.max_points, beta_n_bounds=[args.beta_n_min, args.beta_n_max],
                amplitude=args.amplitude)


def _shootings(args):
    """The discretisation and the refined one (or `None`), from the options."""
    shooting = Shooting(num_segments=args.segments, steps_per_segment=args.steps_per_segment,
                        solver=SOLVERS[args.solver]())
    if args.refine_steps == 0:
        return shooting, None
    solver = args.refine_solver or args.solver
    if solver == args.solver and args.refine_steps % args.steps_per_segment == 0:
        # the coarse discretisation in pieces: `pieces` is traced, so no new compilation
        return shooting, Shooting(num_segments=args.segments, steps_per_segment=args.steps_per_segment,
                                  solver=SOLVERS[solver](), pieces=args.refine_steps // args.steps_per_segment)
    return shooting, Shooting(num_segments=args.segments, steps_per_segment=args.refine_steps,
                              solver=SOLVERS[solver]())


#: lowest eigenvalues of the second variation kept per point
STABILITY_K = 4

#: per-point stability fields saved in ``branches/<name>_stability.npz``
STABILITY_FIELDS = ("num_unstable", "stable", "polished", "eigenvalues", "kkt_sampled", "kkt",
                    "shift_rayleigh", "beta_n_shift")


def _stability_of(name, b, params, shootings, grid, folder, settings, position=0, check=None):
    """Stability of every point of branch `b` (`stability.branch_stability`, the progress
    bar updated per point, `check()` called after each point (it may raise to stop); each
    point's dense state from the discretisation that computed it, `shootings[refined]`);
    saved as ``<name>_stability.npz`` + ``.json`` (written last) and reloaded on a rerun
    with the same settings."""
    from ..stability import branch_stability

    stem = f"{name}_stability"
    found = _load_finished(folder, stem, settings)
    if found is not None:
        _common.info(f"{name}: stability loaded from {folder} (finished earlier)")
        return found[0]
    bar = _common.progress(total=len(b["beta_n"]), desc=f"{name} stability", position=position)

    def on_chunk(m):
        bar.update(m)
        if check is not None:
            check()

    refined = np.asarray(b["refined"], dtype=bool)
    data = {}
    for flag in (False, True):
        idx = np.flatnonzero(refined == flag)
        if idx.size == 0:
            continue
        r = branch_stability(b["u"][idx], b["beta_n"][idx], params, shootings[flag], grid, k=STABILITY_K,
                             on_chunk=on_chunk)
        for f in STABILITY_FIELDS:
            v = np.asarray(getattr(r, f))
            if f not in data:
                data[f] = np.zeros((len(refined),) + v.shape[1:], v.dtype)
            data[f][idx] = v
    bar.close()
    np.savez(folder / f"{stem}.npz", **data)
    _common.write_json(folder / f"{stem}.json", dict(num_points=len(b["beta_n"]), settings=settings))
    return data


def _stability_summary(b, stab):
    """Where the number of unstable directions changes along a branch (between which
    points), and the points whose polish failed (their verdict is unknown)."""
    num, bn = np.asarray(stab["num_unstable"]), np.asarray(b["beta_n"])
    changes = [dict(between=[float(bn[i]), float(bn[i + 1])], unstable_before=int(num[i]),
                    unstable_after=int(num[i + 1]))
               for i in range(len(num) - 1) if num[i] != num[i + 1]]
    return dict(num_unstable=[int(x) for x in num], changes=changes,
                unpolished_points=[float(x) for x in bn[~np.asarray(stab["polished"], dtype=bool)]])


def _save_branch(folder: Path, name: str, b, settings):
    np.savez(folder / f"{name}.npz", beta_n=b.beta_n, u=b.u, I_r=b.I_r, I_c=b.I_c, energy=b.energy,
             beta_min=b.beta_min, mu=b.mu, s=b.s, beta=b.beta, folds=np.asarray(b.folds, dtype=float),
             newton_steps=b.newton_steps, refined=b.refined)
    with open(folder / f"{name}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["beta_n", "I_r", "I_c", "energy", "beta_min", "mu", "refined"])
        for row in zip(b.beta_n, b.I_r, b.I_c, b.energy, b.beta_min, b.mu, b.refined):
            w.writerow([f"{x:.12g}" for x in row[:-1]] + [int(row[-1])])
    meta = dict(family=b.family, n=b.n, bifurcation=b.bifurcation, folds=b.folds,
                covered_circles=_covered(b.covered_circles), end_reason=b.end_reason,
                num_points=len(b.beta_n), settings=settings)
    _common.write_json(folder / f"{name}.json", meta)  # written last: marks the branch finished


def _load_finished(folder: Path, stem: str, settings):
    """`(arrays, meta)` of a piece finished earlier with the same settings
    (``<stem>.npz`` + ``<stem>.json``, the JSON written last), else `None`."""
    import json

    meta_path, npz_path = folder / f"{stem}.json", folder / f"{stem}.npz"
    if not meta_path.exists() or not npz_path.exists():
        return None
    meta = json.loads(meta_path.read_text())
    if meta.get("settings") != _common.to_jsonable(settings):
        return None  # other settings: recompute
    with np.load(npz_path) as z:
        return dict(z), meta


def _load_branch(folder: Path, name: str, settings):
    found = _load_finished(folder, name, settings)
    if found is None:
        return None
    data, meta = found
    data.update(family=meta["family"], n=meta["n"], bifurcation=meta["bifurcation"],
                folds=meta["folds"], covered_circles=meta.get("covered_circles", []),
                end_reason=meta["end_reason"])
    return data


def _as_dict(b):
    return dict(beta_n=b.beta_n, u=b.u, I_r=b.I_r, I_c=b.I_c, energy=b.energy, beta_min=b.beta_min,
                mu=b.mu, s=b.s, beta=b.beta, folds=b.folds, family=b.family, n=b.n, refined=b.refined,
                bifurcation=b.bifurcation, covered_circles=_covered(b.covered_circles),
                end_reason=b.end_reason)


def _covered(points):
    """`[(beta_n, m)]` -> JSON-friendly `[{"beta_n", "m"}]`."""
    return [dict(beta_n=float(bn), m=int(m)) for bn, m in points]


def _workers(requested, num_jobs) -> int:
    """Threads for the branches: `requested`, or (0) one per CPU this process may use,
    at most one per branch."""
    if requested:
        return max(1, min(requested, num_jobs))
    import os

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cpus, num_jobs))


class _Cancelled(Exception):
    """Raised inside a worker at its next point once the run is interrupted."""


class _BranchJob:
    """One branch of the diagram, start to finish, in a worker thread: loaded from disk or
    switched onto and continued, saved, then the stability of its points (loaded or
    computed, saved).  Branches are independent, so the workers share nothing but the
    compiled code: JAX runs the computations outside the GIL, and on 2 cores two branches
    take about the time of the longer one (``docs/numerics.md``)."""

    def __init__(self, args, params, shootings, algorithm, bounds, folder, settings, grid, timings, t0):
        import threading

        self.args, self.params, self.shootings, self.algorithm = args, params, shootings, algorithm
        self.bounds, self.folder, self.settings, self.grid = bounds, folder, settings, grid
        self.timings, self.t0 = timings, t0
        #: set once the first branch has its first point (the continuation step is then
        #: compiled) or is done: the other workers wait for it instead of compiling the
        #: same step a second time in parallel
        self.warmed = threading.Event()
        self.cancel = threading.Event()

    @property
    def stability_settings(self):
        return dict(self.settings, stability_grid=self.args.stability_grid)

    def stability_on_disk(self, bps) -> bool:
        """Whether every branch's stability was finished earlier with these settings (a
        resumed run: nothing to compile the polish for)."""
        return all(_load_finished(self.folder, f"{bp.family}_n{bp.n}_stability", self.stability_settings)
                   is not None for bp in bps)

    def _check(self):
        if self.cancel.is_set():
            raise _Cancelled

    def _branch(self, position, bp, name):
        """The branch `name` as a dict: loaded from disk, or followed and saved."""
        from ..scenes import ring

        b = _load_branch(self.folder, name, self.settings)
        if b is not None:
            _common.info(f"{name}: loaded from {self.folder} (finished earlier)")
            return b
        bar = _common.progress(total=self.args.max_points, desc=name, position=position)

        def tick(i, u, p):
            self._check()
            if position == 0:
                self.warmed.set()
            bar.update(1)
            bar.set_postfix(beta_n=f"{p:.4f}")
            if bar.disable and i % 10 == 0:  # no terminal: a log line every 10 points
                _common.info(f"  {name}: point {i}, beta_n = {p:.6f}, {time.time() - self.t0:.0f} s")

        t_branch = time.time()
        try:
            rb = ring.follow_branch(bp, self.params, self.shootings[0], self.algorithm,
                                    amplitude=self.args.amplitude, beta_n_bounds=self.bounds,
                                    callback=tick, refine=self.shootings[1])
        finally:
            bar.close()
        self.timings[name] = time.time() - t_branch
        _save_branch(self.folder, name, rb, self.settings)
        _common.info(f"{name}: {len(rb.beta_n)} points, folds {['%.6f' % f for f in rb.folds]}, "
                     f"covered circles {rb.covered_circles}, end: {rb.end_reason}")
        return _as_dict(rb)

    def __call__(self, position, bp):
        if position > 0:
            self.warmed.wait()
        self._check()
        name = f"{bp.family}_n{bp.n}"
        try:
            b = self._branch(position, bp, name)
        finally:  # loaded, finished or failed: the others need not wait any longer
            if position == 0:
                self.warmed.set()
        stab = None
        if self.grid is not None:
            t_stab = time.time()
            stab = _stability_of(name, b, self.params, self.shootings, self.grid, self.folder,
                                 self.stability_settings, position=position, check=self._check)
            self.timings[f"{name}_stability"] = time.time() - t_stab
        return name, b, stab


def _circle_interval(params, grid):
    """The circle's stable interval on `grid` (`stability.circle_stable_interval`), or
    `None` without a grid or when the circle is unstable at `beta0` on it."""
    if grid is None:
        return None
    from ..stability import circle_stable_interval

    try:
        return list(circle_stable_interval(params.Kr_bar, params.beta0, grid))
    except ValueError as e:
        _common.info(f"circle: no stable interval around beta0 ({e})")
        return None


def _warm_up_stability(job, params, grid):
    """Compile the stability polish on the main thread while the workers follow their
    branches, once the first has its first point (its continuation step compiled): one
    polish of the circle at `beta0` through the route of the branches' stability, so that
    they find the program compiled when they finish (measured, two workers: the polish's
    tracing and compilation, ~11 s, otherwise waited for the first finished branch; cold
    53-54 s with it against 55-56 s, warm 17.1-17.4 s against 16.9 s, ``docs/numerics.md``)."""
    from ..stability.energy import circle_unknowns
    from ..stability.equilibrium import branch_points_stability

    job.warmed.wait()
    if job.cancel.is_set():
        return
    x0 = np.asarray(circle_unknowns(params, grid))[None]
    branch_points_stability(x0, params, np.asarray([float(params.beta_n)]), grid, k=STABILITY_K, mode="beta_n")


def _run_jobs(job, bps, workers, meanwhile=None):
    """`([(name, branch, stability)], meanwhile())`: every branch point's job, in the order
    of `bps`, on `workers` threads, while this thread runs `meanwhile`.  Ctrl-C stops
    every worker at its next point; the branches finished by then are on disk."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="branch") as pool:
        futures = [pool.submit(job, i, bp) for i, bp in enumerate(bps)]
        try:
            extra = None if meanwhile is None else meanwhile()
            return [f.result() for f in futures], extra
        except BaseException:
            job.cancel.set()
            job.warmed.set()
            for f in futures:
                f.cancel()
            raise


def run(args) -> int:
    from ..scenes import ring

    families = tuple(f.strip() for f in args.families.split(",") if f.strip())
    for f in families:
        if f not in FAMILIES:
            raise ValueError(f"--families takes a comma list of {FAMILIES}, got {f!r}.")
    from .._validation import check_n

    for n in args.n:
        check_n(n)
    if not args.beta_n_min < args.beta_n_max:
        raise ValueError(f"--beta-n-min must be below --beta-n-max, got {args.beta_n_min} and {args.beta_n_max}.")
    if args.stability_grid != 0 and args.stability_grid < 8:
        raise ValueError(f"--stability-grid must be 0 (off) or an integer >= 8, got {args.stability_grid}.")
    if args.workers < 0:
        raise ValueError(f"--workers must be 0 (one per CPU) or an integer >= 1, got {args.workers}.")
    if args.refine_steps < 0:
        raise ValueError(f"--refine-steps must be 0 (off) or an integer >= 1, got {args.refine_steps}.")
    params = RingParameters(args.Kr_bar, args.beta0, args.beta0)
    shooting, refine = _shootings(args)
    out = _common.ensure_out_dir(args.out)
    folder = _common.ensure_out_dir(out / "branches")
    settings = _settings(args, params, shooting, refine)
    t0 = time.time()
    bounds = (args.beta_n_min, args.beta_n_max)

    _common.info(f"circle: bifurcation points for n = {list(args.n)} in beta_n {bounds}")
    bps = ring.circle_bifurcations(params, shooting, bounds, ns=tuple(int(n) for n in args.n), families=families)
    timings = {"circle": time.time() - t0}
    for bp in bps:
        _common.info(f"  {bp.family} n={bp.n} at beta_n = {bp.beta_n:.10f} (null dim {bp.null_dim})")
    algorithm = ring.default_algorithm(shooting, detection=dict(branch_points=False), max_points=args.max_points)
    grid = None
    if args.stability_grid:
        from ..stability.energy import EnergyGrid

        grid = EnergyGrid(num_cells=args.stability_grid)
    job = _BranchJob(args, params, (shooting, refine), algorithm, bounds, folder, settings, grid, timings, t0)
    t_branches = time.time()
    workers = _workers(args.workers, len(bps))

    def meanwhile():
        if bps and grid is not None and not job.stability_on_disk(bps):
            _warm_up_stability(job, params, grid)
        return _circle_interval(params, grid)

    results, circle_interval = _run_jobs(job, bps, workers, meanwhile=meanwhile)
    timings["branches_wall"] = time.time() - t_branches
    branches = {name: b for name, b, _ in results}
    stability = {name: st for name, _, st in results if st is not None}
    files = {"branches": str(folder)}
    if not args.no_plots:
        t_plots = time.time()
        files.update(_plots(out, branches, bps, params, (shooting, refine), bounds, stability, circle_interval))
        timings["plots"] = time.time() - t_plots
    summary = dict(
        Kr_bar=float(params.Kr_bar), beta0=float(params.beta0),
        transition=float(transition_beta_n(params.Kr_bar, params.beta0)),
        circle_bifurcations=[dict(family=b.family, n=b.n, beta_n=b.beta_n, null_dim=b.null_dim) for b in bps],
        branches=[dict(family=b["family"], n=b["n"], bifurcation=b["bifurcation"], folds=b["folds"],
                       covered_circles=b["covered_circles"],
                       end_reason=b["end_reason"], num_points=len(b["beta_n"]),
                       beta_n_range=[float(np.min(b["beta_n"])), float(np.max(b["beta_n"]))] if len(b["beta_n"]) else None,
                       max_abs_mu=float(np.max(np.abs(b["mu"]))) if len(b["mu"]) else None,
                       stability=_stability_summary(b, stability[name]) if name in stability else None)
                  for name, b in branches.items()],
        circle_stable_interval=circle_interval, stability_grid=args.stability_grid or None,
        settings=settings, workers=workers, newton=dict(rtol=algorithm.newton.rtol, atol=algorithm.newton.atol,
                                       residual_tol=algorithm.newton.residual_tol),
        versions=_common.versions(), files=files, wall_time_s=time.time() - t0,
        timings_s=timings,
    )
    _common.write_json(out / "diagram.json", summary)
    if args.json:
        _common.print_json(summary)
    else:
        for b in summary["branches"]:
            crossings = "".join(f"  through the {c['m']}-covered circle at {c['beta_n']:.6f}"
                                for c in b["covered_circles"])
            print(f"{b['family']:10s} n={b['n']}  bifurcation {b['bifurcation']:.6f}  folds "
                  f"{[round(f, 6) for f in b['folds']]}{crossings}  end: {b['end_reason']}")
        print(f"wrote {out}")
    return 0


def _plots(out, branches, bps, params, shootings, bounds, stability, circle_interval):
    from ..plotting import close_figure
    from ..plotting.diagram import plot_beta_profiles, plot_diagram
    from ..plotting.surfaces import plot_solution_3d
    from ..scenes import ring

    files = {}
    lo = min([bounds[0]] + [float(np.min(b["beta_n"])) for b in branches.values() if len(b["beta_n"])])
    hi_data = [float(np.max(b["beta_n"])) for b in branches.values() if len(b["beta_n"])]
    hi = min(bounds[1], max(hi_data + [bp.beta_n for bp in bps] + [float(params.beta0)]) + 0.05)
    stable = {name: np.asarray(st["stable"], dtype=bool) for name, st in stability.items()}
    if circle_interval is not None:
        stable["circle"] = tuple(circle_interval)
    fig = plot_diagram(branches, [(b.beta_n, b.family, b.n) for b in bps], (max(lo, bounds[0]), hi),
                       transition=float(transition_beta_n(params.Kr_bar, params.beta0)),
                       title=rf"$\bar K_r = {float(params.Kr_bar):g}$, $\beta_0 = {float(params.beta0):g}$",
                       stability=stable or None)
    fig.savefig(out / "diagram.png", dpi=130)
    close_figure(fig)
    files["diagram"] = str(out / "diagram.png")
    for name, b in branches.items():
        if len(b["beta_n"]) == 0:
            continue
        if b["family"] == "ridge":
            fig = plot_beta_profiles(b["s"], b["beta"], b["beta_n"], title=f"beta(s) along {name}")
            fig.savefig(out / f"beta_profiles_{name}.png", dpi=130)
            close_figure(fig)
            files[f"beta_profiles_{name}"] = str(out / f"beta_profiles_{name}.png")
        # 3-D picture of the point of largest I_r + I_c, i.e. far along the branch
        k = int(np.argmax(np.asarray(b["I_r"]) + np.asarray(b["I_c"])))
        p = params.replace(beta_n=float(b["beta_n"][k]))
        sh = shootings[bool(np.asarray(b["refined"])[k])]
        _, X = ring.solution_states(b["u"][k], float(b["beta_n"][k]), params, sh)
        fig = plot_solution_3d((np.asarray(X), float(p.kappa_g)))
        fig.suptitle(f"{name} at beta_n = {float(b['beta_n'][k]):.4f}")
        fig.savefig(out / f"solution_{name}.png", dpi=120)
        close_figure(fig)
        files[f"solution_{name}"] = str(out / f"solution_{name}.png")
    return files
