r"""``bistrip diagram``: the main job, the bifurcation diagram of the closed ring
(fig. `PhaseDiagram`, sec. 7).

The diagram itself is :func:`bistrip_jax.scenes._ring_diagram.ring_diagram` (the circle's
bifurcation points, every branch with its folds, the stability of every point, the
circle's stable interval, worker threads, resume); this command turns the options into
its :class:`~bistrip_jax.scenes._ring_diagram.DiagramSettings`, gives it a store on disk
and progress bars, draws the pictures (each branch's as soon as that branch is finished,
on a thread of its own, while the others run) and prints the result.

Files in ``--out``: ``branches/<family>_n<n>.npz`` and ``.csv`` (one per finished branch,
written as soon as it is finished, ``.json`` last: an interrupted run keeps them and a
rerun with the same settings resumes from them), ``branches/<name>_stability.npz`` (the
stability of every point, ``--stability-grid`` cells of the discrete energy,
``docs/stability.md``; resumable too) and ``.csv`` (:data:`STABILITY_CSV_COLUMNS`, one row
per point: its count, whether polished and resolved), ``diagram.png`` (stable parts solid,
unstable dashed, unresolved verdicts marked by grey squares), ``beta_profiles_*.png``,
``solution_*.png`` (3-D pictures), ``diagram.json`` (parameters, tolerances, versions,
special points, the phases' seconds: ``timings_s.plots`` is what was left to draw after the
diagram, the branches' pictures being drawn while it runs).

``--json`` prints that summary with, per branch, ``family, n, bifurcation, folds,
covered_circles, end_reason, stability`` (unstable directions per point, whether each is
resolved, where the count changes between resolved points, how many are unresolved), and
the circle's stable interval.
"""

import csv
import functools
import json
import math
import os
import queue
import threading
import time
from pathlib import Path

import numpy as np

from .. import (DIAGRAM_SOLVERS, DiagramSettings, MeshAdaptation, RingParameters, branch_point_states,
                 diagram_shootings, ring_diagram)
from . import _common

#: the columns of ``branches/<name>.csv``
CSV_COLUMNS = ("beta_n", "I_r", "I_c", "energy", "beta_min", "mu", "refined")
#: the columns of ``branches/<name>_stability.csv`` (one row per point of the branch, in its
#: order; `resolved` 0: the verdict is unresolved, ``docs/stability.md``)
STABILITY_CSV_COLUMNS = ("num_unstable", "stable", "polished", "resolved", "abs_mu", "lowest_eigenvalue")
#: zlib level of the pictures (Pillow's default 6): the diagram's picture 0.03 s less to write
#: for a file ~10 % larger (130 dpi, measured on a 2-core AMD EPYC, ``docs/profile.md``)
PNG_COMPRESSION = 1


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
    p.add_argument("--solver", choices=sorted(DIAGRAM_SOLVERS), default="dopri8",
                   help="diffrax solver of the segments (default dopri8)")
    p.add_argument("--steps-per-segment", type=int, default=8,
                   help="fixed steps per segment (default 8)")
    p.add_argument("--refine-solver", choices=sorted(DIAGRAM_SOLVERS), default=None,
                   help="solver of the refined discretisation (default: that of --solver)")
    p.add_argument("--refine-steps", type=int, default=32,
                   help="steps per segment of the refined discretisation, which takes a branch over where "
                        "|mu| passes 1e-6 (scenes.ring.MU_REFINE: the ridge branch as beta localises towards 0 "
                        "after its fold; default 32; 0: no refinement).  With the same solver and a multiple "
                        "of --steps-per-segment, each segment is integrated as pieces of --steps-per-segment "
                        "steps, and both discretisations share their compiled programs")
    p.add_argument("--mesh", choices=("uniform", "adaptive"), default="uniform",
                   help="segment lengths: uniform (default), or adaptive: redistributed from the solution every "
                        "few points (solvers.MeshAdaptation), which follows the ridge branch to the model's edge "
                        "(beta -> BETA_EDGE = 1e-3) instead of stopping at beta < 0.02")
    p.add_argument("--max-points", type=int, default=80, help="most points per branch (default 80)")
    p.add_argument("--beta-n-min", type=float, default=-0.2, help="lower bound of beta_n (default -0.2)")
    p.add_argument("--beta-n-max", type=float, default=math.pi / 2,
                   help="upper bound of beta_n (default pi/2: the flaps interpenetrate beyond)")
    p.add_argument("--amplitude", type=float, default=0.05,
                   help="branch-switching distance (default 0.05); a switch that does not start is tried once more "
                        "at 0.05 min(1, 155 / Kr_bar), the measured basin")
    p.add_argument("--stability-grid", type=int, default=128,
                   help="cells of the discrete energy for the stability of every point (default 128, "
                        "~0.03 s a point; 0: skip)")
    p.add_argument("--workers", type=int, default=0,
                   help="threads for the branches, which are independent (default 0: one per CPU, at most "
                        "one per branch; 1: one after the other; the results do not depend on it)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the pictures")
    p.add_argument("--criticality", action="store_true",
                   help="also record a2 and the criticality of each branch point in diagram.json (compiles "
                        "the Lyapunov-Schmidt reduction once: about 3 min on 2 cores, then 1-2 s a branch)")
    return p


class DirectoryStore:
    """The diagram's store in a folder: ``<name>.npz`` (the arrays), ``<name>.csv`` (a
    branch's table, :data:`CSV_COLUMNS`) and ``<name>.json`` (the metadata with its
    settings, written last: it marks the piece finished)."""

    def __init__(self, folder: Path):
        self.folder = folder

    def load(self, name: str, settings: dict):
        meta_path, npz_path = self.folder / f"{name}.json", self.folder / f"{name}.npz"
        if not meta_path.exists() or not npz_path.exists():
            return None
        meta = json.loads(meta_path.read_text())
        if meta.get("settings") != _common.to_jsonable(settings):
            return None  # other settings: recompute
        with np.load(npz_path) as z:
            return dict(z), meta

    def save(self, name: str, arrays: dict, meta: dict) -> None:
        np.savez(self.folder / f"{name}.npz", **arrays)
        if all(c in arrays for c in CSV_COLUMNS):
            with open(self.folder / f"{name}.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(CSV_COLUMNS)
                for row in zip(*(arrays[c] for c in CSV_COLUMNS)):
                    w.writerow([f"{x:.12g}" for x in row[:-1]] + [int(row[-1])])
        elif all(c in arrays for c in STABILITY_CSV_COLUMNS[:-1]) and "eigenvalues" in arrays:
            with open(self.folder / f"{name}.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(STABILITY_CSV_COLUMNS)
                for row in zip(*(arrays[c] for c in STABILITY_CSV_COLUMNS[:-1]), arrays["eigenvalues"]):
                    w.writerow([int(x) for x in row[:4]] + [f"{row[4]:.6g}", f"{row[5][0]:.12g}"])
        _common.write_json(self.folder / f"{name}.json", meta)  # written last: marks the piece finished


class _Bar:
    """One tqdm bar; without a terminal, a log line every 10 branch points."""

    def __init__(self, name, total, position, t0):
        self.name, self.t0, self.done = name, t0, 0
        self.bar = _common.progress(total=total, desc=name.replace("_stability", " stability"), position=position)

    def update(self, done, beta_n=None):
        self.bar.update(done - self.done)
        self.done = done
        if beta_n is not None:
            self.bar.set_postfix(beta_n=f"{beta_n:.4f}")
            if self.bar.disable and done % 10 == 0:
                _common.info(f"  {self.name}: point {done}, beta_n = {beta_n:.6f}, {time.time() - self.t0:.0f} s")

    def close(self):
        self.bar.close()


class _Bars:
    """`progress(name, total)` for :func:`ring_diagram`: a branch and its stability share
    one line of the terminal."""

    def __init__(self, t0):
        self.t0, self.positions, self.lock = t0, {}, threading.Lock()

    def __call__(self, name, total):
        with self.lock:
            position = self.positions.setdefault(name.removesuffix("_stability"), len(self.positions))
        return _Bar(name, total, position, self.t0)


def settings_from_args(args) -> DiagramSettings:
    """The :class:`DiagramSettings` of the command's options.

    **Raises:** `ValueError` for a bad option (its message names the setting)."""
    shooting, refine = diagram_shootings(args.segments, args.solver, args.steps_per_segment, args.refine_solver,
                                         args.refine_steps)
    return DiagramSettings(families=tuple(f.strip() for f in args.families.split(",") if f.strip()),
                           ns=tuple(args.n), shooting=shooting, refine=refine, max_points=args.max_points,
                           beta_n_bounds=(args.beta_n_min, args.beta_n_max), amplitude=args.amplitude,
                           stability_grid=args.stability_grid, workers=args.workers,
                           mesh=MeshAdaptation() if args.mesh == "adaptive" else None)


def run(args) -> int:
    settings = settings_from_args(args)
    params = RingParameters(args.Kr_bar, args.beta0, args.beta0)
    out = _common.ensure_out_dir(args.out)
    folder = _common.ensure_out_dir(out / "branches")
    t0 = time.time()
    drawer = None if args.no_plots else _Drawer(out, params, settings)
    try:
        diagram = ring_diagram(params, settings, store=DirectoryStore(folder), progress=_Bars(t0),
                               log=_common.info, on_branch=None if drawer is None else drawer.branch)
    except BaseException:  # Ctrl-C or a failure: no picture starts after it
        if drawer is not None:
            drawer.cancel()
        raise
    summary = diagram.summary(criticality=args.criticality)
    files = {"branches": str(folder)}
    if drawer is not None:
        t_plots = time.time()
        files.update(drawer.finish(diagram))
        summary["timings_s"]["plots"] = time.time() - t_plots  # after the diagram: what was left to draw
    summary.update(versions=_common.versions(), files=files, wall_time_s=time.time() - t0)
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


class _Drawer:
    """The pictures, drawn on a thread of their own: each branch's as soon as the diagram
    hands it over (`on_branch`), while the other branches and the stability run (the
    pictures of a branch need only its points), the diagram's once it is finished.  All of
    Matplotlib's work happens on that thread (Matplotlib is not thread-safe), with the Agg
    backend (files only).  The default diagram, warm, ten alternating runs each (2-core AMD
    EPYC): 9.41 s on average (7.91-11.17) against 10.38 s (8.78-11.90) with every picture
    drawn after the diagram; what is left to draw then 0.36-0.43 s against 1.1-1.9 s
    (``docs/profile.md``)."""

    def __init__(self, out: Path, params, settings):
        self.out, self.params, self.settings = out, params, settings
        self.files, self.error, self.cancelled = {}, None, False
        self.tasks = queue.Queue()
        self.thread = threading.Thread(target=self._work, name="pictures", daemon=True)
        self.thread.start()

    def branch(self, branch):
        """`on_branch` of :func:`ring_diagram`: queue the branch's pictures."""
        self.tasks.put(functools.partial(self._branch_pictures, branch))

    def finish(self, diagram) -> dict:
        """Draw the diagram's picture after the queued ones; `{name: path}` of every file.

        **Raises:** the first exception of a drawing."""
        self.tasks.put(functools.partial(self._diagram_picture, diagram))
        self.close()
        self.thread.join()
        if self.error is not None:
            raise self.error
        return self.files

    def close(self):
        """No more pictures: the thread ends after the queued ones."""
        self.tasks.put(None)

    def cancel(self, timeout: float = 10.0):
        """No more pictures: wait (at most `timeout` seconds) for the one being drawn,
        so that the process does not end in the middle of its JAX or Matplotlib calls."""
        self.cancelled = True
        self.close()
        self.thread.join(timeout)

    def _work(self):
        from ..plotting import ensure_backend

        ensure_backend(files_only=True)
        while (task := self.tasks.get()) is not None:
            if self.error is None and not self.cancelled:
                try:
                    task()
                except BaseException as e:  # noqa: BLE001 - raised by finish, on the calling thread
                    self.error = e

    def _save(self, fig, name: str, dpi: int):
        """Write `fig` to ``<name>.png`` whole or not at all (a stopped run leaves no
        truncated picture)."""
        from ..plotting import close_figure

        path = self.out / f"{name}.png"
        partial = path.with_name(f".{name}.partial.png")
        fig.savefig(partial, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESSION})
        close_figure(fig)
        os.replace(partial, path)
        self.files[name] = str(path)

    def _branch_pictures(self, b):
        from ..plotting import plot_beta_profiles, plot_solution_3d

        if len(b.beta_n) == 0:
            return
        if b.family == "ridge":
            self._save(plot_beta_profiles(b.s, b.beta, b.beta_n, title=f"beta(s) along {b.name}"),
                       f"beta_profiles_{b.name}", 130)
        # 3-D picture of the point of largest I_r + I_c, i.e. far along the branch
        k = int(np.argmax(b.I_r + b.I_c))
        _, X = branch_point_states(b, k, self.params, self.settings)
        fig = plot_solution_3d((np.asarray(X), float(self.params.replace(beta_n=float(b.beta_n[k])).kappa_g)))
        fig.suptitle(f"{b.name} at beta_n = {float(b.beta_n[k]):.4f}")
        self._save(fig, f"solution_{b.name}", 120)

    def _diagram_picture(self, diagram):
        from ..plotting import plot_ring_diagram

        self._save(plot_ring_diagram(diagram), "diagram", 130)
