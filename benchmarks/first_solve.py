"""Time of the first `solve_ring` in a new process, with an empty persistent compilation
cache (cold) and with the cache that run filled (warm): what a new notebook kernel pays.

Scene: Kr_bar = 155, beta0 = 0.535, beta_n = 0.18, the n = 2 ridge seed (amplitude 0.05),
default `Shooting` (as ``benchmarks/solve.py``).  Each run is a separate process with
``BISTRIP_JAX_CACHE`` naming the same temporary folder (``bistrip_jax._config``); it
reports the import time, the first solve (trace, compile or cache load, solve) and a
second solve of the same problem (the solve alone).

    python benchmarks/first_solve.py [--repeats 1]

Prints a table and writes benchmarks/results/first_solve.json (with the commit and the
machine).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from _provenance import provenance  # noqa: E402  (benchmarks/ is on sys.path)

RESULTS = Path(__file__).parent / "results"

CHILD = r"""
import json, time
t0 = time.perf_counter()
import jax
import bistrip_jax
from bistrip_jax.base_state import RingParameters
from bistrip_jax.solvers import solve_ring
t1 = time.perf_counter()
p = RingParameters(155.0, 0.535, 0.18)
sol = jax.block_until_ready(solve_ring(p, seed="ridge", n=2, amplitude=0.05))
t2 = time.perf_counter()
jax.block_until_ready(solve_ring(p, seed="ridge", n=2, amplitude=0.05))
t3 = time.perf_counter()
print(json.dumps(dict(import_s=t1 - t0, first_solve_s=t2 - t1, second_solve_s=t3 - t2,
                      converged=bool(sol.converged), I_r=float(sol.I_r),
                      cache=jax.config.jax_compilation_cache_dir)))
"""


def run_child(cache: Path) -> dict:
    env = dict(os.environ, BISTRIP_JAX_CACHE=str(cache))
    r = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=1, help="cold/warm pairs (each with a new cache)")
    a = ap.parse_args()
    runs = []
    for _ in range(a.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cache = Path(tmp) / "cache"
            cold = run_child(cache)
            entries = sum(1 for _ in cache.rglob("*") if _.is_file())
            warm = run_child(cache)
        runs.append(dict(cold=cold, warm=warm, cache_files=entries))
    import jax

    best = lambda key, field: min(r[key][field] for r in runs)  # noqa: E731
    record = dict(
        benchmark="first_solve",
        scene=dict(Kr_bar=155.0, beta0=0.535, beta_n=0.18, seed="ridge", n=2, amplitude=0.05),
        cold_first_solve_s=best("cold", "first_solve_s"), warm_first_solve_s=best("warm", "first_solve_s"),
        cold_import_s=best("cold", "import_s"), warm_import_s=best("warm", "import_s"),
        solve_s=best("warm", "second_solve_s"), runs=runs,
        **provenance(), jax=jax.__version__, device=str(jax.devices()[0]), python=platform.python_version(),
    )
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "first_solve.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"{'':6} {'import s':>9} {'first solve s':>14} {'second solve s':>15}")
    for r in runs:
        for k in ("cold", "warm"):
            print(f"{k:6} {r[k]['import_s']:9.2f} {r[k]['first_solve_s']:14.2f} {r[k]['second_solve_s']:15.3f}")
    print(f"commit {record['commit']}, {record['machine']}")


if __name__ == "__main__":
    main()
