"""Benchmark: the batched maps of `bistrip_jax.maps` (same run, same machine).

* **numeric threshold map** (both families, `n = 2..N`, exact co-rotating Jacobian):
  points per second (one point = one `(Kr_bar, beta0)` with all `n`) for
  - `vmap`: `maps.numeric_threshold_map`, one tile, after a warm-up call (compile timed
    apart);
  - a Python loop over the same single-point solver (`maps.point_thresholds_loop`:
    one jitted call per point, warm);
  - the scipy peer: `stability.numeric_thresholds`, `scipy.optimize.brentq` in a host
    loop on the same determinant test function (each evaluation one jitted JAX call,
    a 4001-point vectorised scan first: 2001 uniform, 2000 clustered at beta0), per point and `n`, on the first `--scipy-points`
    points only;
  and the max difference of each route from the closed form (all solved points).
* **window map** (ridge threshold to fold, `n = 2`): cost per point, cold (compile
  included) and warm, for `--window-points` grid points at 32 x 8 (default), by one
  branch continuation per point (`maps.window_map`);
* **window map from fold curves** (`maps.fold_window_map`) on a `--fold-grid` grid
  (default 16 x 16, `Kr_bar` 80..240 log, `beta0` 0.3..0.6) with the same discretisation:
  points per second cold and warm (target: >= 4 warm), the speed-up over the per-point
  route, and the difference of the folds at the per-point route's points (which lie on
  this grid).

Usage: `python benchmarks/maps.py [--size 4] [--n-max 3] [--scipy-points 4]
[--window-points 2] [--segments 32] [--fold-grid 16 16] [--no-window] [--out FILE]`.
Writes `benchmarks/results/maps.json` by default.
"""

import argparse
import faulthandler
import signal
import platform
import sys
import time
from pathlib import Path

from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)

import os

import jax

os.environ["BISTRIP_JAX_CACHE"] = "off"  # time real compilations (read by `import bistrip_jax`)

import numpy as np  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.analysis import threshold_map  # noqa: E402
from bistrip_jax.maps import (  # noqa: E402
    FoldWindowSettings,
    WindowSettings,
    fold_window_map,
    numeric_threshold_map,
    point_thresholds_loop,
    status,
    window_map,
)
from bistrip_jax.solvers import Shooting  # noqa: E402
from bistrip_jax.stability import numeric_thresholds  # noqa: E402

HERE = Path(__file__).resolve().parent
faulthandler.register(signal.SIGUSR1)  # kill -USR1 <pid> prints where a run is


def _timed(f):
    t0 = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t0


def _closed_err(m, Kr, b0, n):
    r, c, _ = threshold_map(Kr[:, None, None], b0[None, :, None], n[None, None, :])
    errs = []
    for fam, closed in (("ridge", np.asarray(r)), ("centerline", np.asarray(c))):
        ok = m[f"{fam}_status"] == status.to_code(status.RESULTS.solved)
        errs.append(np.abs(m[fam] - closed)[ok])
    e = np.concatenate(errs)
    return float(e.max()) if e.size else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=4, help="grid is SIZE x SIZE (default 4)")
    ap.add_argument("--n-max", type=int, default=3)
    ap.add_argument("--scipy-points", type=int, default=4)
    ap.add_argument("--window-points", type=int, default=2)
    ap.add_argument("--segments", type=int, default=32)
    ap.add_argument("--no-window", action="store_true")
    ap.add_argument("--fold-grid", type=int, nargs=2, default=(16, 16), metavar=("K", "B"),
                    help="grid of the window map from fold curves (default 16 16)")
    ap.add_argument("--out", default=str(HERE / "results" / "maps.json"))
    a = ap.parse_args(argv)

    Kr = np.geomspace(10.0, 1e4, a.size)
    b0 = np.linspace(0.2, 1.2, a.size)
    n = np.arange(2, a.n_max + 1)
    P = Kr.size * b0.size
    tile = P

    print(f"numeric map: {P} points, n = {n.tolist()}", flush=True)
    _, t_cold = _timed(lambda: numeric_threshold_map(Kr, b0, n, tile_size=tile))
    m, t_vmap = _timed(lambda: numeric_threshold_map(Kr, b0, n, tile_size=tile))
    point_thresholds_loop(Kr[:1], b0[:1], n)  # compile the single-point solver
    loop, t_loop = _timed(lambda: point_thresholds_loop(Kr, b0, n))
    same = all(np.array_equal(loop[k], m[k], equal_nan=True) for k in ("ridge", "centerline"))

    print(f"vmap {t_vmap:.2f} s, loop {t_loop:.2f} s", flush=True)
    pts = [(K, b) for K in Kr for b in b0][: a.scipy_points]
    numeric_thresholds(pts[0][0], pts[0][1], 2)  # compile the jitted determinants
    t0 = time.perf_counter()
    sp_err = []
    for K, b in pts:
        for nn in n:
            roots = numeric_thresholds(K, b, int(nn))
            r, c, _ = threshold_map(K, b, nn)
            for beta, fam in roots:
                ref = float(r) if fam == "ridge" else float(c)
                sp_err.append(abs(beta - ref))
    t_scipy = time.perf_counter() - t0

    rec = {
        "benchmark": "maps",
        "grid": {"Kr_bar": [float(Kr[0]), float(Kr[-1]), int(Kr.size)],
                 "beta0": [float(b0[0]), float(b0[-1]), int(b0.size)], "n": n.tolist()},
        "numeric": {
            "points": P,
            "vmap": {"compile_plus_first_s": t_cold, "run_s": t_vmap, "points_per_s": P / t_vmap,
                     "max_abs_err_vs_closed_form": _closed_err(m, Kr, b0, n)},
            "python_loop": {"run_s": t_loop, "points_per_s": P / t_loop,
                            "identical_to_vmap": bool(same)},
            "scipy_brentq": {"points": len(pts), "run_s": t_scipy,
                             "points_per_s": len(pts) / t_scipy,
                             "max_abs_err_vs_closed_form": max(sp_err) if sp_err else None,
                             "what": "stability.numeric_thresholds: 4001-point scan of the "
                                     "same det(A - i n I) (one vectorised JAX call), then "
                                     "scipy.optimize.brentq per sign change, each "
                                     "evaluation a jitted JAX call; family by SVD"},
            "counts": {fam: status.count_statuses(m[f"{fam}_status"]) for fam in ("ridge", "centerline")},
        },
        "jax": jax.__version__, "device": str(jax.devices()[0]), "num_devices": len(jax.devices()),
        "dtype": "float64", "python": platform.python_version(),
    }
    rows = [("numeric map, vmap", P, t_vmap, P / t_vmap),
            ("numeric map, Python loop", P, t_loop, P / t_loop),
            ("numeric, scipy brentq peer", len(pts), t_scipy, len(pts) / t_scipy)]

    if not a.no_window:
        sh = Shooting(num_segments=a.segments, steps_per_segment=8)
        win = WindowSettings(shooting=sh, num_points=16)
        # the fold-curve route on its grid, cold then warm (each call includes its seed's
        # branch continuation); the per-point route at points of the same grid
        fK, fb = np.geomspace(80.0, 240.0, a.fold_grid[0]), np.linspace(0.3, 0.6, a.fold_grid[1])
        fs = FoldWindowSettings(shooting=sh)
        print(f"window map from fold curves: {fK.size} x {fb.size}", flush=True)
        _, f_cold = _timed(lambda: fold_window_map(fK, fb, fs))
        print(f"fold route cold {f_cold:.1f} s", flush=True)
        load_before = os.getloadavg()
        fm, f_warm = _timed(lambda: fold_window_map(fK, fb, fs))
        print(f"fold route warm {f_warm:.1f} s", flush=True)
        # the same map on one thread (one chain of rows): what the row chunks buy
        fm1, f_warm1 = _timed(lambda: fold_window_map(fK, fb, fs, workers=1))
        load_after = os.getloadavg()
        print(f"fold route warm, one thread {f_warm1:.1f} s", flush=True)
        ki = np.unique(np.linspace(0, fK.size - 1, a.window_points + 2).round().astype(int)[1:-1])
        bj = int(round(0.6 * (fb.size - 1)))
        wK, wb = fK[ki], fb[bj:bj + 1]
        # thresholds first (their compile is not the window's)
        numeric_threshold_map(wK, wb, [2])
        print(f"scipy {t_scipy:.2f} s; window map: {wK.size} points", flush=True)
        wm, w_cold = _timed(lambda: window_map(wK, wb, win, tile_size=wK.size))
        print(f"window cold {w_cold:.1f} s", flush=True)
        wm2, w_warm = _timed(lambda: window_map(wK, wb, win, tile_size=wK.size))
        rec["window"] = {
            "points": int(wK.size), "Kr_bar": wK.tolist(), "beta0": wb.tolist(),
            "shooting": f"{a.segments} x 8 Tsit5", "num_points": 16,
            "cold_s": w_cold, "warm_s": w_warm, "warm_s_per_point": w_warm / wK.size,
            "threshold": wm["threshold"].ravel().tolist(), "fold": wm["fold"].ravel().tolist(),
            "status": [status.status_name(c) for c in wm["status"].ravel()],
            "newton_steps": wm["newton_steps"].ravel().tolist(),
        }
        rows.append((f"window map {a.segments}x8 (warm)", int(wK.size), w_warm, wK.size / w_warm))
        P_f = fK.size * fb.size
        common = fm["fold"][ki, bj]
        diff = np.abs(common - wm["fold"].ravel())
        solved = fm["status"] == status.to_code(status.RESULTS.solved)
        rec["fold_window"] = {
            "grid": {"Kr_bar": [float(fK[0]), float(fK[-1]), int(fK.size), "log"],
                     "beta0": [float(fb[0]), float(fb[-1]), int(fb.size)]},
            "shooting": f"{a.segments} x 8 Tsit5", "settings": fs.settings(),
            "cold_s": f_cold, "warm_s": f_warm, "warm_points_per_s": P_f / f_warm,
            "workers": fm["info"]["workers"], "one_thread_warm_s": f_warm1,
            "one_thread_points_per_s": P_f / f_warm1,
            "one_thread_max_abs_diff": float(np.nanmax(np.abs(fm1["fold"] - fm["fold"]))),
            "one_thread_same_statuses": bool(np.array_equal(fm1["status"], fm["status"])),
            "load_average_before_after": [list(load_before), list(load_after)],
            "speedup_vs_per_point_warm": (P_f / f_warm) / (wK.size / w_warm),
            "target_points_per_s": 4.0,
            "counts": status.count_statuses(fm["status"]),
            "newton_steps_per_point": float(fm["newton_steps"].sum() / P_f),
            "seed_newton_steps": int(fm["seed_newton_steps"].sum()),
            "common_points": [{"Kr_bar": float(fK[i]), "beta0": float(fb[bj]), "fold_curves": float(c),
                               "per_point": float(w)} for i, c, w in zip(ki, common, wm["fold"].ravel())],
            "max_abs_diff_vs_per_point": float(np.nanmax(diff)) if np.isfinite(diff).any() else None,
            "fold_range": [float(np.nanmin(fm["fold"])), float(np.nanmax(fm["fold"]))] if solved.any() else None,
            "degenerate_beta0": [None if not np.isfinite(x) else float(x) for x in fm["degenerate_beta0"]],
        }
        rows.append((f"window map, fold curves, {fm['info']['workers']} threads (warm)", int(P_f), f_warm,
                     P_f / f_warm))
        rows.append(("window map, fold curves, 1 thread (warm)", int(P_f), f_warm1, P_f / f_warm1))

    print(f"{'route':34s} {'points':>6s} {'time (s)':>10s} {'points/s':>10s}")
    for name, p, t, r in rows:
        print(f"{name:34s} {p:6d} {t:10.3f} {r:10.3f}")
    print(f"numeric vmap compile + first call: {t_cold:.1f} s; vmap == loop: {same}; "
          f"max |numeric - closed| = {rec['numeric']['vmap']['max_abs_err_vs_closed_form']:.1e}")
    if "window" in rec:
        w = rec["window"]
        print(f"window: cold {w['cold_s']:.1f} s, warm {w['warm_s_per_point']:.1f} s/point; "
              f"folds {w['fold']} ({w['status']})")
        f = rec["fold_window"]
        print(f"window from fold curves: {f['warm_points_per_s']:.2f} points/s warm (target >= 4), "
              f"{f['speedup_vs_per_point_warm']:.0f}x the per-point route; cold {f['cold_s']:.1f} s; "
              f"max |fold - per-point fold| = {f['max_abs_diff_vs_per_point']}; counts {f['counts']}")
    print(f"wrote {write_record(a.out, rec)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
