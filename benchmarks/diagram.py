"""Wall time of the full default diagram (`bistrip diagram`), cold and warm, and points
per second along the branches.

cold: a fresh persistent-compilation cache and a fresh output folder (everything is
traced and compiles); warm: the same cache, a fresh output folder (the traced programs of
the big functions and the compiled code are loaded, every branch is recomputed).  Each
run is a separate process, as a user would run it.

    python benchmarks/diagram.py [--segments 32] [--max-points 80] [--workers 0]   (the CLI defaults)

Prints a table and writes benchmarks/results/diagram.json.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _provenance import provenance  # noqa: E402  (benchmarks/ is on sys.path)

RESULTS = Path(__file__).parent / "results"


def run_once(out, cache, extra):
    env = dict(os.environ, BISTRIP_JAX_CACHE=str(cache), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "bistrip_jax.cli.main", "diagram", "--json", "--no-plots", "--out", str(out), *extra]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    return wall, json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=32)
    ap.add_argument("--max-points", type=int, default=80)
    ap.add_argument("--workers", type=int, default=0, help="threads for the branches (0: one per CPU)")
    a = ap.parse_args()
    extra = ["--segments", str(a.segments), "--max-points", str(a.max_points), "--workers", str(a.workers)]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cold, summary = run_once(tmp / "cold", tmp / "cache", extra)
        warm, summary_w = run_once(tmp / "warm", tmp / "cache", extra)
    points = sum(b["num_points"] for b in summary_w["branches"])
    import jax

    record = dict(
        benchmark="diagram", settings=summary["settings"], workers=summary.get("workers"),
        cold_s=cold, warm_s=warm,
        points=points, points_per_s_warm=points / warm,
        phases_cold_s=summary.get("timings_s"), phases_warm_s=summary_w.get("timings_s"),
        branches=[{k: b[k] for k in ("family", "n", "bifurcation", "folds", "end_reason", "num_points")}
                  for b in summary_w["branches"]],
        jax=jax.__version__, device=str(jax.devices()[0]), dtype="float64", python=platform.python_version(),
        targets=dict(warm_s=20.0, cold_s=60.0),
    )
    RESULTS.mkdir(exist_ok=True)
    record.update(provenance())
    (RESULTS / "diagram.json").write_text(json.dumps(record, indent=2))
    print(f"bistrip diagram, default scene, {a.segments} segments, max {a.max_points} points/branch, "
          f"{record['workers']} worker thread(s) ({record['device']}, float64, jax {record['jax']}, "
          f"{os.cpu_count()} CPUs)")
    print(f"{'run':8s} {'wall [s]':>10s} {'target [s]':>11s}")
    print(f"{'cold':8s} {cold:10.1f} {60.0:11.1f}")
    print(f"{'warm':8s} {warm:10.1f} {20.0:11.1f}")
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
