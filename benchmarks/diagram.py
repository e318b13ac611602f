"""Wall time of the full default diagram (`bistrip diagram`), cold and warm, beside the
paper's tool, AUTO-07p, on the same 17-dimensional BVP in the same run.

`bistrip diagram` runs, each a separate process, as a user would run it:

- cold: a fresh persistent-compilation cache and a fresh output folder (everything is
  traced and compiles), with stability and plots;
- warm: the same cache, a fresh output folder (the traced programs of the big functions
  and the compiled code are loaded, every branch is recomputed), with stability and
  plots, and again with `--no-plots`.

AUTO-07p (``../shared/peers/auto``, run when `auto-07p` is on the PATH; the record says
so when it is not): the whole `n = 2` diagram (circle, ridge branch, centerline branch to
the covered circle) in a temporary copy of that folder, once to compile the equations,
then timed at NTST = 50 and NTST = 100 (`OMP_NUM_THREADS=1`; its ``TIMING ... TOTAL``
line, the continuation runs without AUTO's start-up, and the process's wall time).  Its
ridge fold is read from its branch file (``b.diag_<NTST>``, the ``LP`` row of the ridge
branch, 10 digits).  The reference fold is AUTO's at NTST = 100 (accurate to ~4e-11,
``../shared/peers/auto/README.md``); the fold error of each run is its distance to it.
AUTO computes no stability and draws nothing.

    python benchmarks/diagram.py [--segments 32] [--max-points 80] [--workers 0]   (the CLI defaults)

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


def run_bistrip(out, cache, extra, plots=True):
    """`(wall seconds, --json summary)` of one `bistrip diagram` process."""
    env = dict(os.environ, BISTRIP_JAX_CACHE=str(cache), MPLBACKEND="Agg")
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


def run_auto(peer: Path, tmp: Path) -> dict:
    """AUTO-07p's whole diagram at each NTST of :data:`AUTO_NTST`, after one untimed
    compiling run: `{"available", "runs": [{ntst, total_s, wall_s, steps, phases_s, fold}]}`
    or `{"available": False, "why"}`."""
    exe = shutil.which("auto-07p")
    if exe is None:
        return dict(available=False, why="auto-07p is not on the PATH (apt-get install auto-07p gfortran)")
    if not (peer / "diagram.auto").is_file():
        return dict(available=False, why=f"no AUTO peer at {peer}")
    work = tmp / "auto"
    shutil.copytree(peer, work)

    def once(ntst):
        env = dict(os.environ, OMP_NUM_THREADS="1", NT=str(ntst))
        t0 = time.perf_counter()
        r = subprocess.run([exe, "diagram.auto"], cwd=work, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"auto-07p failed (NTST = {ntst}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
        return wall, r.stdout

    once(AUTO_NTST[0])  # compiles bA, bAs, bT16s
    runs = []
    for ntst in AUTO_NTST:
        wall, text = once(ntst)
        phases = {m.group(1): float(m.group(2))
                  for m in re.finditer(rf"TIMING NTST={ntst} (\w+)\s+([\d.]+) s\s+\d+ steps", text)}
        total = re.search(rf"TIMING NTST={ntst} TOTAL ([\d.]+) s\s+(\d+) steps", text)
        runs.append(dict(ntst=ntst, total_s=float(total.group(1)), steps=int(total.group(2)), wall_s=wall,
                         phases_s=phases, fold=ridge_fold_of_auto(work / f"b.diag_{ntst}")))
    return dict(available=True, executable=exe, runs=runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=32)
    ap.add_argument("--max-points", type=int, default=80)
    ap.add_argument("--workers", type=int, default=0, help="threads for the branches (0: one per CPU)")
    ap.add_argument("--no-auto", action="store_true", help="skip AUTO-07p even when it is installed")
    a = ap.parse_args()
    extra = ["--segments", str(a.segments), "--max-points", str(a.max_points), "--workers", str(a.workers)]
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        auto = (dict(available=False, why="--no-auto") if a.no_auto else run_auto(PEER, tmp))
        cold, summary = run_bistrip(tmp / "cold", tmp / "cache", extra)
        warm, summary_w = run_bistrip(tmp / "warm", tmp / "cache", extra)
        warm_np, summary_np = run_bistrip(tmp / "warm_np", tmp / "cache", extra, plots=False)
    load_after = load_average()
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
        cold_s=cold, warm_s=warm, warm_no_plots_s=warm_np,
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
