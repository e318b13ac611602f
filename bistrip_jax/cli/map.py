r"""``bistrip map``: the closed-form threshold map over ``(Kr_bar, beta0)`` (sec. 5).

One jitted call of :func:`bistrip_jax.analysis.threshold_map` evaluates both families
for ``n = 2..n-max`` on the whole grid (``Kr_bar`` log-spaced, ``beta0`` linear); the
figure comes from :mod:`bistrip_jax.plotting._threshold_map`.  Writes, in ``--out``:

* ``threshold_map.png`` -- the figure;
* ``threshold_map.npz`` -- ``Kr_bar[K]``, ``beta0[B]``, ``n[N]``, ``ridge[K,B,N]``,
  ``centerline[K,B,N]``, ``transition[K,B]``, ``ridge_admissible[K,B,N]``,
  ``centerline_admissible[K,B,N]`` (admissible: $|\beta_n| \le \pi/2$, sec. 7);
* ``threshold_map.json`` -- grid, versions, file names.

``--numeric`` adds the same thresholds found without the closed forms, from the exact
Jacobian of the full ODE (:func:`bistrip_jax.maps.numeric_threshold_map`: vmapped over
its own, coarser grid ``--numeric-num-Kr x --numeric-num-beta0`` on the same ranges),
with a status per point, family and ``n``: ``numeric_map.{png,npz,json}``.

``--window`` adds the ridge branch's bistability window (threshold ``n = 2`` to the
branch's first fold) on ``--window-num`` points over ``--window-Kr`` x ``--window-beta0``:
``window_map.{png,npz,json}``, from fold curves continued along the grid
(:func:`bistrip_jax.maps.fold_window_map`, ``--window-route folds``, the default: points
past the degenerate point have the status ``supercritical``, and the degenerate curve is
drawn) or by one branch continuation per point (:func:`bistrip_jax.maps.window_map`,
``--window-route per-point``).

Both run tile by tile over every JAX device; each finished tile is written at once by
:class:`TileStore` (``<out>/tiles/<settings hash>/tile_00000.npz``), and a rerun with
the same settings loads the finished tiles and computes only the rest.  Failed points
are ``NaN`` with a status code (``bistrip_jax.maps.status``), drawn grey and hatched.
"""

import json
import math
import os
import sys
import threading
import time
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import (
    BETA_N_MAX,
    Shooting,
    FoldWindowSettings,
    WindowSettings,
    check_beta0,
    check_Kr_bar,
    check_n,
    map_status as status,
    numeric_threshold_map,
    fold_window_map,
    threshold_map,
    window_map,
)
from . import _common

STEM = "threshold_map"


def add_parser(subparsers):
    p = subparsers.add_parser(
        "map",
        help="closed-form threshold map over (Kr_bar, beta0): PNG + NPZ + JSON",
        description="Ridge and centerline thresholds beta_n (sec. 5) on a (Kr_bar, beta0) "
        "grid, Kr_bar log-spaced, one jitted evaluation.",
    )
    p.add_argument("--Kr-min", type=float, default=1.0, help="smallest Kr_bar (default 1)")
    p.add_argument("--Kr-max", type=float, default=1e4, help="largest Kr_bar (default 1e4)")
    _common.add_count(p, "--num-Kr", 200, "Kr_bar grid points, log-spaced")
    p.add_argument("--beta0-min", type=float, default=0.02, help="smallest beta0 (default 0.02)")
    p.add_argument("--beta0-max", type=float, default=1.5, help="largest beta0 (default 1.5)")
    _common.add_count(p, "--num-beta0", 200, "beta0 grid points")
    _common.add_count(p, "--n-max", 6, "wavenumbers n = 2..N")
    p.add_argument("--out", default="out/map", help="output folder (default out/map)")
    _common.add_count(p, "--dpi", 150, "PNG resolution")
    p.add_argument("--json", action="store_true", help="print a JSON summary object")
    g = p.add_argument_group("numeric thresholds (--numeric)")
    g.add_argument("--numeric", action="store_true",
                   help="also find the thresholds from the exact Jacobian (no closed form)")
    _common.add_count(g, "--numeric-num-Kr", 16, "Kr_bar points of the numeric map, same range")
    _common.add_count(g, "--numeric-num-beta0", 16, "beta0 points of the numeric map, same range")
    g = p.add_argument_group("ridge bistability window (--window)")
    g.add_argument("--window", action="store_true",
                   help="also map the ridge window n = 2: threshold to fold (continuation)")
    g.add_argument("--window-Kr", type=float, nargs=2, default=(80.0, 240.0),
                   metavar=("MIN", "MAX"), help="Kr_bar range, log-spaced (default 80 240)")
    g.add_argument("--window-beta0", type=float, nargs=2, default=(0.3, 0.6),
                   metavar=("MIN", "MAX"), help="beta0 range (default 0.3 0.6)")
    g.add_argument("--window-num", type=_common.number, nargs=2, default=(4, 4),
                   metavar=("K", "B"), help="grid points in Kr_bar and beta0 (default 4 4)")
    _common.add_count(g, "--segments", 32, "shooting segments of the window map")
    _common.add_count(g, "--steps", 8, "Tsit5 steps per segment")
    _common.add_count(g, "--window-points", 16, "continuation rows per point, the step budget (per-point route)")
    g.add_argument("--window-route", choices=("folds", "per-point"), default="folds",
                   help="folds: the fold continued along the grid's rows (maps.fold_window_map, default); "
                        "per-point: one branch continuation per grid point (maps.window_map)")
    g.add_argument("--workers", type=_common.number, default=2,
                   help="folds route: the rows in this many chunks swept on as many threads at once (default 2)")
    g = p.add_argument_group("tiles")
    g.add_argument("--tile-size", type=_common.number, default=None,
                   help="grid points per tile (default 256 numeric, 4 window)")
    g.add_argument("--no-resume", action="store_true",
                   help="recompute every tile (finished tiles are still written)")
    return p


def make_grid(Kr_min, Kr_max, num_Kr, beta0_min, beta0_max, num_beta0, n_max):
    """``(Kr_bar[K], beta0[B], n[N])``: log-spaced ``Kr_bar``, linear ``beta0``.

    **Raises:** `ValueError` naming the option for an empty, reversed or out-of-range grid.
    """
    num_Kr = _common.count("--num-Kr", num_Kr, 2)
    num_beta0 = _common.count("--num-beta0", num_beta0, 2)
    n_max = _common.count("--n-max", n_max, 2)
    for name, v in (("--Kr-min", Kr_min), ("--Kr-max", Kr_max)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0 (Kr_bar > 0), got {v!r}.")
    if not Kr_max > Kr_min:
        raise ValueError(f"--Kr-max must exceed --Kr-min, got {Kr_min!r} and {Kr_max!r}.")
    for name, v in (("--beta0-min", beta0_min), ("--beta0-max", beta0_max)):
        if not (math.isfinite(v) and 0 < v < math.pi / 2):
            raise ValueError(
                f"{name} must lie in (0, pi/2) = (0, {math.pi / 2:.6f}), got {v!r}.")
    if not beta0_max > beta0_min:
        raise ValueError(
            f"--beta0-max must exceed --beta0-min, got {beta0_min!r} and {beta0_max!r}.")
    Kr = np.geomspace(Kr_min, Kr_max, num_Kr)
    b0 = np.linspace(beta0_min, beta0_max, num_beta0)
    return Kr, b0, np.arange(2, n_max + 1)


@jax.jit
def _map_kernel(Kr_bar, beta0, n):
    ridge, ctl, trans = threshold_map(Kr_bar[:, None, None], beta0[None, :, None],
                                      n[None, None, :])
    return {
        "ridge": ridge,
        "centerline": ctl,
        "transition": trans[:, :, 0],
        "ridge_admissible": jnp.abs(ridge) <= BETA_N_MAX,
        "centerline_admissible": jnp.abs(ctl) <= BETA_N_MAX,
    }


def compute_map(Kr_bar, beta0, n) -> dict:
    """Both families on the grid in one jitted call (no Python loop).

    **Arguments:** 1-D `Kr_bar[K] > 0`, `beta0[B]` in `(0, pi/2)`, integer `n[N] >= 2`.

    **Returns:** NumPy arrays ``ridge[K,B,N]``, ``centerline[K,B,N]``,
    ``transition[K,B]``, ``ridge_admissible``, ``centerline_admissible`` (bool, like
    ``ridge``) plus the grid.
    """
    check_Kr_bar(Kr_bar)  # the checks inside threshold_map do not run on tracers
    check_beta0(beta0)
    check_n(n)
    out = _map_kernel(jnp.asarray(Kr_bar, dtype=float), jnp.asarray(beta0, dtype=float),
                      jnp.asarray(n))
    out = {k: np.asarray(v) for k, v in jax.block_until_ready(out).items()}
    return {"Kr_bar": np.asarray(Kr_bar), "beta0": np.asarray(beta0), "n": np.asarray(n), **out}


def write_map(out_dir, data: dict, meta: dict, dpi=150) -> dict:
    """Write PNG, NPZ and JSON metadata; return the file paths by kind."""
    from ..plotting import plot_threshold_map

    return _write_arrays(_common.ensure_out_dir(out_dir), STEM, data, meta, plot_threshold_map, dpi)


class TileStore:
    """The tile store of :func:`bistrip_jax.maps.run_tiles`: one NPZ per finished tile,
    ``<root>/<key[:16]>/tile_<index>.npz`` (written to a temporary name, then renamed:
    an interrupted write never leaves a half tile), holding the full key; a tile is
    returned only for the same key, so changed settings never reuse old tiles.
    ``resume=False`` ignores finished tiles (they are overwritten)."""

    def __init__(self, root, resume=True):
        self.root = Path(root)
        self.resume = resume
        self.saved = []

    def path(self, key, index) -> Path:
        return self.root / key[:16] / f"tile_{int(index):05d}.npz"

    def load(self, key, index):
        path = self.path(key, index)
        if not self.resume or not path.exists():
            return None
        try:
            with np.load(path) as z:
                if str(z["__key__"]) != key:
                    return None
                return {k: z[k] for k in z.files if not k.startswith("__")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            return None  # unreadable: computed again

    def save(self, key, index, arrays, meta):
        path = self.path(key, index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez(tmp, __key__=np.asarray(key), __meta__=np.asarray(json.dumps(meta)), **arrays)
        os.replace(tmp, path)
        self.saved.append(path)


def _grid_meta(Kr, b0, n=None):
    g = {"Kr_bar": {"min": float(Kr[0]), "max": float(Kr[-1]), "num": int(Kr.size),
                    "spacing": "log"},
         "beta0": {"min": float(b0[0]), "max": float(b0[-1]), "num": int(b0.size),
                   "spacing": "linear"}}
    if n is not None:
        g["n"] = [int(v) for v in n]
    return g


def _write_arrays(out_dir, stem, data, meta, plot, dpi):
    from ..plotting import close_figure

    files = {"png": out_dir / f"{stem}.png", "npz": out_dir / f"{stem}.npz",
             "json": out_dir / f"{stem}.json"}
    np.savez_compressed(files["npz"], **data)
    fig = plot(data)
    try:
        fig.savefig(files["png"], dpi=dpi)
    finally:
        close_figure(fig)
    meta = {**meta, "files": {k: str(v) for k, v in files.items()}}
    _common.write_json(files["json"], meta)
    return meta


def _tile_progress(desc):
    bar, lock = {"done": 0}, threading.Lock()

    def on_tile(i, total, loaded):
        # tiles may finish out of order, on several threads (the fold route's row chunks)
        with lock:
            if "bar" not in bar:
                bar["bar"] = _common.progress(total=total, desc=desc)
            bar["bar"].update(1)
            bar["done"] += 1
            if bar["done"] == total:
                bar["bar"].close()

    return on_tile


def _status_meta():
    return {str(code): {"name": name, "message": status.status_message(code)}
            for code, name in enumerate(status.NAMES)}


def _tiled(compute, Kr, b0, arg, args, default_tile, store, desc):
    """`compute(Kr, b0, arg, ...)`, a tiled map, with the tile size of `--tile-size`
    (default `default_tile`), the tile `store` and a progress bar `desc`: the result
    without its `"info"`, the info and the seconds it took."""
    tile = default_tile if args.tile_size is None else _common.count("--tile-size", args.tile_size, 1)
    t0 = time.perf_counter()
    res = compute(Kr, b0, arg, tile_size=tile, store=store, on_tile=_tile_progress(desc))
    seconds = time.perf_counter() - t0
    return res, res.pop("info"), seconds


def _tile_meta(info, store, seconds, **extra) -> dict:
    """The record's keys shared by the tiled maps: statuses, tiles, tile folder, settings,
    compute time, the `extra` keys and the versions."""
    return {
        "statuses": _status_meta(),
        "tiles": {k: info[k] for k in ("num_tiles", "computed", "loaded", "tile_size",
                                       "num_devices", "devices")},
        "tile_dir": str(store.path(info["store_key"], 0).parent),
        "settings": info["settings"], "compute_seconds": seconds, **extra,
        "versions": _common.versions(),
    }


def run_numeric(args, out_dir, Kr_range, b0_range, n, dpi, store):
    from ..plotting import plot_numeric_map

    Kr, b0, _ = make_grid(*Kr_range, args.numeric_num_Kr, *b0_range, args.numeric_num_beta0,
                          int(n[-1]))
    res, info, seconds = _tiled(numeric_threshold_map, Kr, b0, n, args, 256, store, "numeric map tiles")
    closed = compute_map(Kr, b0, n)
    data = {**res, "closed_ridge": closed["ridge"], "closed_centerline": closed["centerline"],
            "status_names": np.asarray(status.NAMES)}
    diff = {}
    for fam in ("ridge", "centerline"):
        ok = res[f"{fam}_status"] == status.to_code(status.RESULTS.solved)
        d = np.abs(res[fam] - closed[fam])[ok]
        diff[fam] = float(d.max()) if d.size else None
    meta = {
        "command": "bistrip map --numeric", "argv": sys.argv[1:],
        "method": "exact co-rotating Jacobian of the full ODE, det(A - i n I) scanned, "
                  "bracketed and bisected (optimistix), family from the null vector; "
                  "bistrip_jax.maps._numeric",
        "grid": _grid_meta(Kr, b0, n),
        "counts": {fam: status.count_statuses(res[f"{fam}_status"]) for fam in ("ridge", "centerline")},
        "max_abs_diff_closed_form": diff,
        **_tile_meta(info, store, seconds),
    }
    return _write_arrays(out_dir, "numeric_map", data, meta, plot_numeric_map, dpi)


def run_window(args, out_dir, dpi, store):
    from ..plotting import plot_window_map

    nK = _common.count("--window-num K", args.window_num[0], 1)
    nB = _common.count("--window-num B", args.window_num[1], 1)
    (k0, k1), (b_lo, b_hi) = args.window_Kr, args.window_beta0
    for name, v in (("--window-Kr", k0), ("--window-Kr", k1)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} values must be finite and > 0 (Kr_bar > 0), got {v!r}.")
    for v in (b_lo, b_hi):
        if not (math.isfinite(v) and 0 < v < math.pi / 2):
            raise ValueError(f"--window-beta0 values must lie in (0, pi/2), got {v!r}.")
    if (nK > 1 and not k1 > k0) or (nB > 1 and not b_hi > b_lo):
        raise ValueError("--window-Kr and --window-beta0 need MAX > MIN for more than one point.")
    Kr = np.geomspace(k0, k1, nK) if nK > 1 else np.array([k0])
    b0 = np.linspace(b_lo, b_hi, nB) if nB > 1 else np.array([b_lo])
    sh = Shooting(num_segments=_common.count("--segments", args.segments, 2),
                  steps_per_segment=_common.count("--steps", args.steps, 1))
    if args.window_route == "folds":
        t0 = time.perf_counter()
        res = fold_window_map(Kr, b0, FoldWindowSettings(shooting=sh), store=store,
                              on_row=_tile_progress("window map rows (fold curves)"),
                              workers=_common.count("--workers", args.workers, 1))
        seconds = time.perf_counter() - t0
        info = res.pop("info")
        method = ("the fold of the ridge branch n = 2 continued along the grid (the minimally "
                  "augmented fold system, Newton with exact derivatives): one branch continuation "
                  "for the seed at (min Kr_bar, max beta0), then the seed column in Kr_bar and each "
                  "row in beta0 from the previous one; threshold n = 2 in closed form; "
                  "bistrip_jax.maps._fold_window")
        extra = {"degenerate": [{"Kr_bar": float(k), "beta0": float(b), "beta_n": float(n)}
                                for k, b, n in zip(Kr, res["degenerate_beta0"], res["degenerate_beta_n"])
                                if np.isfinite(b)]}
    else:
        win = WindowSettings(shooting=sh, num_points=_common.count("--window-points", args.window_points, 2))
        res, info, seconds = _tiled(window_map, Kr, b0, win, args, 4, store, "window map tiles")
        method = ("ridge threshold n = 2 (exact Jacobian), branch switch along the null "
                  "vector, fixed-shape pseudo-arclength continuation under vmap, fold as the "
                  "zero of dp/ds by bordered solves (bisection); bistrip_jax.maps._window")
        extra = {"threshold_counts": status.count_statuses(res["threshold_status"])}
    data = {**res, "status_names": np.asarray(status.NAMES)}
    solved = res["status"] == status.to_code(status.RESULTS.solved)
    meta = {
        "command": "bistrip map --window", "argv": sys.argv[1:], "route": args.window_route,
        "method": method,
        "grid": _grid_meta(Kr, b0),
        "counts": status.count_statuses(res["status"]), **extra,
        "range": {"fold": [float(np.nanmin(res["fold"])), float(np.nanmax(res["fold"]))]
                  if solved.any() else None,
                  "width": [float(np.nanmin(res["width"])), float(np.nanmax(res["width"]))]
                  if solved.any() else None},
        **_tile_meta(info, store, seconds, seconds_per_point=seconds / (Kr.size * b0.size)),
    }
    return _write_arrays(out_dir, "window_map", data, meta, plot_window_map, dpi)


def _summary(meta):
    keys = ("grid", "counts", "files", "tiles", "compute_seconds")
    return {k: meta[k] for k in keys if k in meta} | {
        k: meta[k] for k in ("max_abs_diff_closed_form", "threshold_counts", "range",
                             "tile_dir", "route", "degenerate") if k in meta}


def run(args) -> int:
    dpi = _common.count("--dpi", args.dpi, 1)
    Kr, b0, n = make_grid(args.Kr_min, args.Kr_max, args.num_Kr, args.beta0_min,
                          args.beta0_max, args.num_beta0, args.n_max)
    t0 = time.perf_counter()
    data = compute_map(Kr, b0, n)
    t_compute = time.perf_counter() - t0
    ridge, ctl = data["ridge"], data["centerline"]
    meta = {
        "command": "bistrip map",
        "argv": sys.argv[1:],
        "method": "closed form (sec. 5): eq:RidgeModeCriterion, eq:centerlineModeCriterion",
        "grid": {
            "Kr_bar": {"min": float(Kr[0]), "max": float(Kr[-1]), "num": int(Kr.size),
                       "spacing": "log"},
            "beta0": {"min": float(b0[0]), "max": float(b0[-1]), "num": int(b0.size),
                      "spacing": "linear"},
            "n": n.tolist(),
        },
        "arrays": {k: list(np.shape(v)) for k, v in data.items()},
        "admissible_fraction": {
            "ridge": [float(x) for x in data["ridge_admissible"].mean(axis=(0, 1))],
            "centerline": [float(x) for x in data["centerline_admissible"].mean(axis=(0, 1))],
        },
        "range": {"ridge": [float(ridge.min()), float(ridge.max())],
                  "centerline": [float(ctl.min()), float(ctl.max())]},
        "beta_n_max": BETA_N_MAX,
        "compute_seconds": t_compute,
        "versions": _common.versions(),
        "dtype": str(ridge.dtype),
    }
    if args.window:  # validate the window options before anything is written
        for name, v in (("--segments", args.segments), ("--steps", args.steps),
                        ("--window-points", args.window_points), ("--workers", args.workers)):
            _common.count(name, v, {"--steps": 1, "--workers": 1}.get(name, 2))
    if args.tile_size is not None:
        _common.count("--tile-size", args.tile_size, 1)
    if args.numeric:
        make_grid(args.Kr_min, args.Kr_max, args.numeric_num_Kr, args.beta0_min,
                  args.beta0_max, args.numeric_num_beta0, args.n_max)
    meta = write_map(args.out, data, meta, dpi=dpi)
    out_dir = _common.ensure_out_dir(args.out)
    store = TileStore(out_dir / "tiles", resume=not args.no_resume)
    extra = {}
    if args.numeric:
        extra["numeric"] = run_numeric(args, out_dir, (args.Kr_min, args.Kr_max),
                                       (args.beta0_min, args.beta0_max), n, dpi, store)
    if args.window:
        extra["window"] = run_window(args, out_dir, dpi, store)
    if args.json:
        summary = {k: meta[k] for k in ("grid", "files", "admissible_fraction",
                                        "range", "compute_seconds", "dtype")}
        summary.update({k: _summary(v) for k, v in extra.items()})
        _common.print_json(summary)
    else:
        g = meta["grid"]
        print(f"threshold map: {g['Kr_bar']['num']} Kr_bar in [{g['Kr_bar']['min']:g}, "
              f"{g['Kr_bar']['max']:g}] (log) x {g['beta0']['num']} beta0 in "
              f"[{g['beta0']['min']:g}, {g['beta0']['max']:g}], n = 2..{int(n[-1])}")
        fr, fc = meta["admissible_fraction"]["ridge"][0], meta["admissible_fraction"]["centerline"][0]
        print(f"admissible (|beta_n| <= pi/2) at n = 2: ridge {fr:.2%}, centerline {fc:.2%}")
        for kind, path in meta["files"].items():
            print(f"wrote {kind:4s} {path}")
        for name, m in extra.items():
            t = m["tiles"]
            print(f"{name} map: {m['grid']['Kr_bar']['num']} x {m['grid']['beta0']['num']} points, "
                  f"{t['num_tiles']} tiles ({len(t['loaded'])} loaded, {len(t['computed'])} "
                  f"computed) on {t['num_devices']} device(s), counts {m['counts']}")
            for kind, path in m["files"].items():
                print(f"wrote {kind:4s} {path}")
    return 0
