"""Wall time of the full default diagram (`bistrip diagram`), cold and warm, beside the
paper's tool, AUTO-07p, on the same 17-dimensional BVP in the same run.

`bistrip diagram` runs, each a separate process, as a user would run it:

- cold: a fresh persistent-compilation cache, no compiled bytecode of the package and a
  fresh output folder (everything is traced and compiles), with stability and plots;
- warm: the same cache, a fresh output folder (the traced programs of the big functions
  and the compiled code are loaded, every branch is recomputed), with stability and
  plots, and again with `--no-plots`.

AUTO-07p (``../shared/peers/auto``, run when `auto-07p` is on the PATH; the record says
so when it is not): the whole `n = 2` diagram (circle, ridge branch, centerline branch to
the covered circle) in a temporary copy of that folder, once to compile the equations,
then timed at NTST = 50 and NTST = 100 (`OMP_NUM_THREADS=1`; its ``TIMING ... TOTAL``
line, the continuation runs without AUTO's start-up, and the process's wall time).

After the cold run, `--repeats` rounds (default 3) of AUTO NTST = 50, `bistrip diagram`
warm and warm `--no-plots`, one after the other, so that the load of the shared machine
falls on both tools alike; each time is the best of its rounds (noise only adds time),
every round's is in the record, and the ratios are those of the best times.  Its
ridge fold is read from its branch file (``b.diag_<NTST>``, the ``LP`` row of the ridge
branch, 10 digits).  The reference fold is AUTO's at NTST = 100 (accurate to ~4e-11,
``../shared/peers/auto/README.md``); the fold error of each run is its distance to it.
AUTO computes no stability and draws nothing.

    python benchmarks/diagram.py [--segments 32] [--max-points 80] [--workers 0] [--repeats 3]

Prints a table and writes benchmarks/results/diagram.json.
"""

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _provenance import ROOT, provenance  # noqa: E402  (benchmarks/ is on sys.path)

RESULTS = Path(__file__).parent / "results"
#: the AUTO-07p peer, relative to the repository root
PEER = ROOT.parent / "shared" / "peers" / "auto"
#: the mesh sizes NTST of the AUTO runs; the last one gives the reference fold
AUTO_NTST = (50, 100)
#: the issue's targets, as ratios to AUTO NTST = 50 (warm with stability and plots, cold)
TARGETS = dict(warm_ratio=1.0, cold_ratio=3.5)


def load_average() -> list:
    """The 1, 5 and 15 minute load averages (the machine is shared), or `[]`."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def drop_bytecode():
    """Remove the package's compiled bytecode (``__pycache__``), which the cold run then
    writes again, as a first run on a user's machine does."""
    for folder in (ROOT / "bistrip_jax").rglob("__pycache__"):
        shutil.rmtree(folder, ignore_errors=True)


def run_bistrip(out, cache, extra, plots=True):
    """`(wall seconds, --json summary)` of one `bistrip diagram` process, with Python's
    default bytecode cache (``PYTHONDONTWRITEBYTECODE`` dropped from the environment: an
    editable install's modules are otherwise compiled from source in every process)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(BISTRIP_JAX_CACHE=str(cache), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "bistrip_jax.cli.main", "diagram", "--json", "--out", str(out), *extra]
    if not plots:
        cmd.append("--no-plots")
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    return wall, json.loads(r.stdout)


def ridge_fold_of_auto(bfile: Path) -> float | None:
    """The ridge fold `beta_n` of an AUTO branch file: the row of type 5 (``LP`` of a BVP)
    with `Ir > 1e-3` (the other LP rows are AUTO's detections on the circle, `Ir ~ 0`)."""
    for line in bfile.read_text().splitlines():
        f = line.split()
        if len(f) > 8 and f[0] != "0" and f[2] == "5" and abs(float(f[7])) > 1e-3:
            return float(f[4])
    return None


class Auto:
    """AUTO-07p's whole diagram in a temporary copy of the peer's folder: :meth:`run` at one
    NTST, timed; :meth:`record` the best run of each NTST."""

    def __init__(self, peer: Path, tmp: Path):
        self.exe = shutil.which("auto-07p")
        self.why = None
        if self.exe is None:
            self.why = "auto-07p is not on the PATH (apt-get install auto-07p gfortran)"
        elif not (peer / "diagram.auto").is_file():
            self.why = f"no AUTO peer at {peer}"
        else:
            self.work = tmp / "auto"
            shutil.copytree(peer, self.work)
            self._once(AUTO_NTST[0])  # compiles bA, bAs, bT16s
        self.runs = {}

    @property
    def available(self) -> bool:
        return self.why is None

    def _once(self, ntst):
        env = dict(os.environ, OMP_NUM_THREADS="1", NT=str(ntst))
        t0 = time.perf_counter()
        r = subprocess.run([self.exe, "diagram.auto"], cwd=self.work, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"auto-07p failed (NTST = {ntst}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
        return wall, r.stdout

    def run(self, ntst):
        """One timed run at `ntst` (nothing without AUTO)."""
        if not self.available:
            return
        wall, text = self._once(ntst)
        phases = {m.group(1): float(m.group(2))
                  for m in re.finditer(rf"TIMING NTST={ntst} (\w+)\s+([\d.]+) s\s+\d+ steps", text)}
        total = re.search(rf"TIMING NTST={ntst} TOTAL ([\d.]+) s\s+(\d+) steps", text)
        self.runs.setdefault(ntst, []).append(dict(
            ntst=ntst, total_s=float(total.group(1)), steps=int(total.group(2)), wall_s=wall, phases_s=phases,
            fold=ridge_fold_of_auto(self.work / f"b.diag_{ntst}")))

    def record(self) -> dict:
        """`{"available", "executable", "runs": [the best run of each NTST, with every run's
        `total_runs_s`]}` or `{"available": False, "why"}`."""
        if not self.available:
            return dict(available=False, why=self.why)
        best = []
        for ntst in AUTO_NTST:
            runs = self.runs[ntst]
            best.append(dict(min(runs, key=lambda r: r["total_s"]), total_runs_s=[r["total_s"] for r in runs]))
        return dict(available=True, executable=self.exe, runs=best)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=32)
    ap.add_argument("--max-points", type=int, default=80)
    ap.add_argument("--workers", type=int, default=0, help="threads for the branches (0: one per CPU)")
    ap.add_argument("--no-auto", action="store_true", help="skip AUTO-07p even when it is installed")
    ap.add_argument("--repeats", type=int, default=3, help="rounds of AUTO NTST = 50, warm, warm --no-plots")
    a = ap.parse_args()
    if a.repeats < 1:
        ap.error("--repeats must be >= 1")
    extra = ["--segments", str(a.segments), "--max-points", str(a.max_points), "--workers", str(a.workers)]
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runner = None if a.no_auto else Auto(PEER, tmp)
        drop_bytecode()
        cold, summary = run_bistrip(tmp / "cold", tmp / "cache", extra)
        warms, warms_np = [], []
        for k in range(a.repeats):
            if runner is not None:
                runner.run(AUTO_NTST[0])
            warms.append(run_bistrip(tmp / f"warm{k}", tmp / "cache", extra))
            warms_np.append(run_bistrip(tmp / f"warm_np{k}", tmp / "cache", extra, plots=False))
        if runner is not None:
            for ntst in AUTO_NTST[1:]:
                runner.run(ntst)
        auto = dict(available=False, why="--no-auto") if runner is None else runner.record()
    load_after = load_average()
    warm, summary_w = min(warms, key=lambda r: r[0])
    warm_np, summary_np = min(warms_np, key=lambda r: r[0])
    points = sum(b["num_points"] for b in summary_w["branches"])
    import jax

    ridge = [b for b in summary_w["branches"] if b["family"] == "ridge" and b["n"] == 2]
    ours_fold = ridge[0]["folds"][0] if ridge and ridge[0]["folds"] else None
    ref = None
    if auto["available"] and auto["runs"][-1]["fold"] is not None:
        ref = dict(fold=auto["runs"][-1]["fold"], source=f"AUTO-07p NTST = {auto['runs'][-1]['ntst']}")
    err = (lambda f: None if ref is None or f is None else abs(f - ref["fold"]))
    base = auto["runs"][0]["total_s"] if auto["available"] else None
    ratio = (lambda t: None if base is None else t / base)
    if auto["available"]:
        for r in auto["runs"]:
            r["fold_error"] = err(r["fold"])
    record = dict(
        benchmark="diagram", settings=summary["settings"], workers=summary.get("workers"),
        cold_s=cold, warm_s=warm, warm_no_plots_s=warm_np, repeats=a.repeats,
        warm_runs_s=[t for t, _ in warms], warm_no_plots_runs_s=[t for t, _ in warms_np],
        points=points, points_per_s_warm=points / warm,
        phases_cold_s=summary.get("timings_s"), phases_warm_s=summary_w.get("timings_s"),
        phases_warm_no_plots_s=summary_np.get("timings_s"),
        branches=[{k: b[k] for k in ("family", "n", "bifurcation", "folds", "end_reason", "num_points")}
                  for b in summary_w["branches"]],
        fold=ours_fold, fold_error=err(ours_fold), reference_fold=ref,
        auto=auto,
        ratios_to_auto_ntst50=None if base is None else dict(cold=ratio(cold), warm=ratio(warm),
                                                             warm_no_plots=ratio(warm_np)),
        load_average=dict(before=load_before, after=load_after),
        jax=jax.__version__, device=str(jax.devices()[0]), dtype="float64", python=platform.python_version(),
        targets=TARGETS,
    )
    RESULTS.mkdir(exist_ok=True)
    record.update(provenance())
    (RESULTS / "diagram.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"the default n = 2 diagram, {a.segments} segments, max {a.max_points} points/branch, "
          f"{record['workers']} worker thread(s) ({record['device']}, float64, jax {record['jax']}, "
          f"{os.cpu_count()} CPUs; load average {load_before} before, {load_after} after)")
    fmt = (lambda x, f: "-" if x is None else f % x)
    print(f"best of {a.repeats} rounds (AUTO NTST = 50, warm, warm --no-plots, one after the other); the cold run once")
    print(f"{'run':34s} {'wall [s]':>9s} {'/ AUTO 50':>10s} {'fold':>14s} {'fold error':>11s}")
    if auto["available"]:
        for r in auto["runs"]:
            print(f"{'AUTO-07p NTST = %d (TIMING TOTAL)' % r['ntst']:34s} {r['total_s']:9.1f} "
                  f"{fmt(ratio(r['total_s']), '%10.2f')} {fmt(r['fold'], '%14.10f')} {fmt(r['fold_error'], '%11.1e')}")
    else:
        print(f"AUTO-07p not run: {auto['why']}")
    for label, t in (("bistrip diagram cold", cold), ("bistrip diagram warm", warm),
                     ("bistrip diagram warm --no-plots", warm_np)):
        print(f"{label:34s} {t:9.1f} {fmt(ratio(t), '%10.2f')} {fmt(ours_fold, '%14.10f')} "
              f"{fmt(err(ours_fold), '%11.1e')}")
    if auto["available"]:
        print(f"rounds: AUTO NTST = 50 {auto['runs'][0]['total_runs_s']} s")
    print(f"rounds: warm {[round(t, 1) for t in record['warm_runs_s']]} s, "
          f"warm --no-plots {[round(t, 1) for t in record['warm_no_plots_runs_s']]} s")
    if ref is not None:
        print(f"reference fold: {ref['source']}, {ref['fold']:.10f}")
    print(f"points computed (warm run): {points}, {points / warm:.2f} points/s")
    print("phases inside the job (cold / warm, s; branches_wall: all branches and their stability,\n"
          "on the worker threads, whose phases overlap; the rest is start-up and imports):")
    for k, v in (record["phases_warm_s"] or {}).items():
        print(f"  {k:28s} {record['phases_cold_s'].get(k, float('nan')):7.1f} {v:7.1f}")
    for b in record["branches"]:
        print(f"  {b['family']:10s} n={b['n']} bifurcation {b['bifurcation']:.6f} folds {b['folds']} "
              f"({b['num_points']} points; {b['end_reason']})")


if __name__ == "__main__":
    main()
