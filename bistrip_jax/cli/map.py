r"""``bistrip map``: the closed-form threshold map over ``(Kr_bar, beta0)`` (sec. 5).

One jitted call of :func:`bistrip_jax.analysis.threshold_map` evaluates both families
for ``n = 2..n-max`` on the whole grid (``Kr_bar`` log-spaced, ``beta0`` linear); the
figure comes from :mod:`bistrip_jax.plotting.threshold_map`.  Writes, in ``--out``:

* ``threshold_map.png`` -- the figure;
* ``threshold_map.npz`` -- ``Kr_bar[K]``, ``beta0[B]``, ``n[N]``, ``ridge[K,B,N]``,
  ``centerline[K,B,N]``, ``transition[K,B]``, ``ridge_admissible[K,B,N]``,
  ``centerline_admissible[K,B,N]`` (admissible: $|\beta_n| \le \pi/2$, sec. 7);
* ``threshold_map.json`` -- grid, versions, file names.

Room is left for ``--numeric`` (solver thresholds on a coarse sub-grid) and ``--window``
(zoom on a sub-range) flags: :func:`compute_map` and :func:`write_map` take the grid as
arrays, not as arguments.
"""

import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_beta0, check_Kr_bar, check_n
from ..analysis import BETA_N_MAX, threshold_map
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
    p.add_argument("--num-Kr", type=_common.number, default=200,
                   help="Kr_bar grid points, log-spaced (default 200)")
    p.add_argument("--beta0-min", type=float, default=0.02, help="smallest beta0 (default 0.02)")
    p.add_argument("--beta0-max", type=float, default=1.5, help="largest beta0 (default 1.5)")
    p.add_argument("--num-beta0", type=_common.number, default=200,
                   help="beta0 grid points (default 200)")
    p.add_argument("--n-max", type=_common.number, default=6,
                   help="wavenumbers n = 2..N (default 6)")
    p.add_argument("--out", default="out/map", help="output folder (default out/map)")
    p.add_argument("--dpi", type=_common.number, default=150, help="PNG resolution (default 150)")
    p.add_argument("--json", action="store_true", help="print a JSON summary object")
    return p


def _count(name, value, minimum):
    ok = (isinstance(value, (int, np.integer)) or float(value).is_integer()) and \
        math.isfinite(value) and value >= minimum
    if not ok:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return int(value)


def make_grid(Kr_min, Kr_max, num_Kr, beta0_min, beta0_max, num_beta0, n_max):
    """``(Kr_bar[K], beta0[B], n[N])``: log-spaced ``Kr_bar``, linear ``beta0``.

    **Raises:** `ValueError` naming the option for an empty, reversed or out-of-range grid.
    """
    num_Kr = _count("--num-Kr", num_Kr, 2)
    num_beta0 = _count("--num-beta0", num_beta0, 2)
    n_max = _count("--n-max", n_max, 2)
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
    from ..plotting import close_figure, plot_threshold_map

    out_dir = _common.ensure_out_dir(out_dir)
    files = {"png": out_dir / f"{STEM}.png", "npz": out_dir / f"{STEM}.npz",
             "json": out_dir / f"{STEM}.json"}
    np.savez_compressed(files["npz"], **data)
    fig = plot_threshold_map(data)
    try:
        fig.savefig(files["png"], dpi=dpi)
    finally:
        close_figure(fig)
    meta = {**meta, "files": {k: str(v) for k, v in files.items()}}
    _common.write_json(files["json"], meta)
    return meta


def run(args) -> int:
    dpi = _count("--dpi", args.dpi, 1)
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
    meta = write_map(args.out, data, meta, dpi=dpi)
    if args.json:
        _common.print_json({k: meta[k] for k in ("grid", "files", "admissible_fraction",
                                                 "range", "compute_seconds", "dtype")})
    else:
        g = meta["grid"]
        print(f"threshold map: {g['Kr_bar']['num']} Kr_bar in [{g['Kr_bar']['min']:g}, "
              f"{g['Kr_bar']['max']:g}] (log) x {g['beta0']['num']} beta0 in "
              f"[{g['beta0']['min']:g}, {g['beta0']['max']:g}], n = 2..{int(n[-1])}")
        fr, fc = meta["admissible_fraction"]["ridge"][0], meta["admissible_fraction"]["centerline"][0]
        print(f"admissible (|beta_n| <= pi/2) at n = 2: ridge {fr:.2%}, centerline {fc:.2%}")
        for kind, path in meta["files"].items():
            print(f"wrote {kind:4s} {path}")
    return 0
