"""Benchmark: the closed-form threshold map (sec. 5) on a (Kr_bar, beta0) grid.

Both families (`eq:RidgeModeCriterion`, `eq:centerlineModeCriterion`) for n = 2..6 on a
SIZE x SIZE grid (default 1000 x 1000: Kr_bar log-spaced in [1, 1e4], beta0 in
[0.02, 1.5]), through one jitted call of `bistrip_jax.analysis.threshold_map`.

Reports, in one run:

* compile time: `jax.jit(f).lower(...).compile()` wall time, and first call minus the
  steady-state call (the first call of a fresh `jax.jit` wrapper, persistent cache off);
* steady-state throughput: evaluations per second, best of `--repeats`, each call
  `block_until_ready`; one evaluation = one (Kr_bar, beta0, n) point, both families;
* the same formulas in plain NumPy (float64, broadcasting), best of `--repeats`;
* the max abs difference between the JAX and NumPy arrays.

Usage: `python benchmarks/threshold_map.py [--size 1000] [--repeats 5] [--out FILE]`.
Writes `benchmarks/results/threshold_map.json` by default.
"""

import argparse
import platform
import sys
import time
from pathlib import Path

from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)

import os

import jax

os.environ["BISTRIP_JAX_CACHE"] = "off"  # time real compilations (read by `import bistrip_jax`)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.analysis import BETA_N_MAX, threshold_map  # noqa: E402

HERE = Path(__file__).resolve().parent


def kernel(Kr_bar, beta0, n):
    ridge, ctl, trans = threshold_map(Kr_bar[:, None, None], beta0[None, :, None],
                                      n[None, None, :])
    return ridge, ctl, trans[:, :, 0], jnp.abs(ridge) <= BETA_N_MAX, jnp.abs(ctl) <= BETA_N_MAX


def numpy_map(Kr_bar, beta0, n):
    """The same closed forms in NumPy (transcribed from the paper, not from the package)."""
    K = Kr_bar[:, None, None]
    b0 = beta0[None, :, None]
    nf = n[None, None, :].astype(float)
    t = np.tan(b0)
    ridge = b0 - 0.5 * t * (K + nf**2 + 0.5 * t**2) / ((0.5 + t**2) * K)
    ctl = b0 + (2.0 * nf**2 - 1.0) * t / (2.0 * K)
    trans = (b0 + t / (2.0 * K))[:, :, 0]
    return ridge, ctl, trans, np.abs(ridge) <= BETA_N_MAX, np.abs(ctl) <= BETA_N_MAX


def best_of(f, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times), times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1000, help="grid points per axis (1000)")
    ap.add_argument("--n-max", type=int, default=6, help="n = 2..N (6)")
    ap.add_argument("--repeats", type=int, default=5, help="best of R timed calls (5)")
    ap.add_argument("--out", default=str(HERE / "results" / "threshold_map.json"))
    a = ap.parse_args(argv)

    Kr = np.geomspace(1.0, 1e4, a.size)
    b0 = np.linspace(0.02, 1.5, a.size)
    n = np.arange(2, a.n_max + 1)
    points = Kr.size * b0.size * n.size
    args = (jnp.asarray(Kr), jnp.asarray(b0), jnp.asarray(n))

    # first call of a fresh jit wrapper (trace + compile + run) vs steady state
    jax.clear_caches()
    fresh = jax.jit(kernel)
    t0 = time.perf_counter()
    jax.block_until_ready(fresh(*args))
    t_first = time.perf_counter() - t0
    t_jax, jax_times = best_of(lambda: jax.block_until_ready(fresh(*args)), a.repeats)

    # compile time, ahead of time (caches cleared, so this compiles again)
    jax.clear_caches()
    t0 = time.perf_counter()
    lowered = jax.jit(kernel).lower(*args)
    t_lower = time.perf_counter() - t0
    t0 = time.perf_counter()
    compiled = lowered.compile()
    t_compile = time.perf_counter() - t0
    t_aot, _ = best_of(lambda: jax.block_until_ready(compiled(*args)), a.repeats)

    out_np = numpy_map(Kr, b0, n)  # warm-up (page-in)
    t_np, np_times = best_of(lambda: numpy_map(Kr, b0, n), a.repeats)

    out_jax = [np.asarray(x) for x in fresh(*args)]
    err = {
        "ridge": float(np.max(np.abs(out_jax[0] - out_np[0]))),
        "centerline": float(np.max(np.abs(out_jax[1] - out_np[1]))),
        "transition": float(np.max(np.abs(out_jax[2] - out_np[2]))),
    }
    masks_equal = bool(np.array_equal(out_jax[3], out_np[3]) and
                       np.array_equal(out_jax[4], out_np[4]))
    dev = jax.devices()[0]
    rec = {
        "benchmark": "threshold_map",
        "grid": {"Kr_bar": [1.0, 1e4, a.size, "log"], "beta0": [0.02, 1.5, a.size, "linear"],
                 "n": n.tolist()},
        "points": points,
        "families": ["ridge", "centerline"],
        "dtype": str(out_jax[0].dtype),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "backend": jax.default_backend(),
        "lower_s": t_lower,
        "compile_s": t_compile,
        "first_call_s": t_first,
        "steady_s": t_jax,
        "first_minus_steady_s": t_first - t_jax,
        "steady_aot_s": t_aot,
        "jax_evals_per_s": points / t_jax,
        "numpy_s": t_np,
        "numpy_evals_per_s": points / t_np,
        "speedup_jax_over_numpy": t_np / t_jax,
        "max_abs_diff": err,
        "masks_equal": masks_equal,
        "repeats": a.repeats,
        "jax_times_s": jax_times,
        "numpy_times_s": np_times,
    }

    rows = [
        ("grid", f"{a.size} x {a.size} x n=2..{a.n_max} ({points:.3g} points, both families)"),
        ("device / dtype", f"{rec['device']} / {rec['dtype']}  (jax {jax.__version__})"),
        ("lower (trace) [s]", f"{t_lower:.4f}"),
        ("compile (AOT) [s]", f"{t_compile:.4f}"),
        ("first call [s]", f"{t_first:.4f}"),
        ("first - steady [s]", f"{t_first - t_jax:.4f}"),
        ("JAX steady [s]", f"{t_jax:.4f}  (AOT executable {t_aot:.4f})"),
        ("JAX evals/s", f"{points / t_jax:.3e}"),
        ("NumPy [s]", f"{t_np:.4f}"),
        ("NumPy evals/s", f"{points / t_np:.3e}"),
        ("JAX / NumPy speed", f"{t_np / t_jax:.2f}x"),
        ("max |JAX - NumPy|", f"ridge {err['ridge']:.2e}, centerline {err['centerline']:.2e},"
                              f" transition {err['transition']:.2e}"),
        ("admissible masks equal", str(masks_equal)),
    ]
    w = max(len(k) for k, _ in rows)
    print(f"threshold_map benchmark (best of {a.repeats})")
    for k, v in rows:
        print(f"  {k:<{w}s}  {v}")

    print(f"wrote {write_record(a.out, rec)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
