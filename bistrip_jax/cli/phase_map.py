r"""``bistrip phase-map``: the stable-state map of an experiment (sec. 6, fig.
`OverUnderCurv`) at one ridge stiffness: over ``beta0`` (or, with ``--gamma``, the removed
sector ``gamma``, ``eq:planar-beta0``) and ``beta_n``, where the circle, the ridge ``n = 2``
branch and the centerline ``n = 2`` branch are stable, and where two are (bistable), from
the closed-form thresholds, the fold curves, the criticality and the branches' stability
(``docs/phase_map.md``).

``--json`` prints one object (:meth:`PhaseMap.record`): ``Kr_bar``, ``n``, ``axis``, the
ranges, ``grid``, ``columns`` (per ``beta0``: the thresholds, the edges where each branch
turns stable, the centerline branch's end, the transition), ``ridge`` and ``centerline``
(fold curve, where determined, degenerate points, end reasons), ``degenerate``,
``criticality`` (the sampled ``a2``), ``regions`` (fraction of the grid and ``beta0`` span
per region), ``unknown_fraction``, ``region_bits``, ``assumptions`` and ``timings_s``.
``--out DIR`` writes ``phase_map.json`` (that object), ``phase_map.npz`` (the grid's
``labels`` and every column array), ``phase_map.csv`` (the columns) and ``phase_map.png``.

Bad input (exit 2, nothing written, before any solve): ``Kr <= 0``, a range not
``A < B`` inside ``(0, pi/2)`` (``beta0``), ``(0, 2 pi)`` (``gamma``) or ``[-pi/2, pi/2]``
(``beta_n``), grid sizes below 2.
"""

import math
from pathlib import Path

import numpy as np

from .. import BETA_N_MAX, check_phase_map_input, phase_map
from . import _common

#: the default range of beta0 (and its image in gamma)
BETA0_RANGE = (0.1, 1.2)

COLUMNS = ("beta0", "gamma", "ridge_threshold", "ridge_edge", "centerline_threshold", "centerline_edge",
           "centerline_end", "transition")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "phase-map",
        help="stable states (circle, ridge n = 2, centerline n = 2) over (beta0 or gamma, beta_n) at one Kr_bar",
        description="The stable-state map of an experiment: regions of stability and bistability from the "
        "closed-form thresholds, the fold curves of the branches and their criticality.",
    )
    p.add_argument("--Kr", dest="Kr_bar", type=float, default=155.0,
                   help="dimensionless ridge stiffness Kr_bar > 0 (default 155)")
    p.add_argument("--gamma", action="store_true",
                   help="abscissa: the removed sector gamma = 2 pi (1 - cos beta0) instead of beta0")
    p.add_argument("--beta0-range", type=float, nargs=2, default=None, metavar=("A", "B"),
                   help=f"range of beta0 in (0, pi/2) (default {BETA0_RANGE[0]:g} {BETA0_RANGE[1]:g})")
    p.add_argument("--gamma-range", type=float, nargs=2, default=None, metavar=("A", "B"),
                   help="range of gamma in (0, 2 pi) (implies --gamma; default: the image of the beta0 range)")
    p.add_argument("--beta-n-range", type=float, nargs=2, default=(0.0, BETA_N_MAX), metavar=("A", "B"),
                   help="range of beta_n in [-pi/2, pi/2] (default 0 pi/2)")
    _common.add_count(p, "--num-beta0", 121, "grid columns")
    _common.add_count(p, "--num-beta-n", 401, "grid rows")
    _common.add_count(p, "--criticality-samples", 3,
                      "beta0 values at which a2 of both families is computed (0: none)")
    p.add_argument("--max-points", type=int, default=200, help="most points per fold-curve half (default 200)")
    p.add_argument("--out", default=None, metavar="DIR", help="write JSON, NPZ, CSV and a plot here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _ranges(args):
    """`(beta0_range, gamma_range)` of the command line (one of them `None`)."""
    if args.gamma_range is not None and args.beta0_range is not None:
        raise ValueError("give --beta0-range or --gamma-range, not both.")
    if args.gamma_range is not None:
        return None, tuple(args.gamma_range)
    b = tuple(args.beta0_range) if args.beta0_range is not None else BETA0_RANGE
    if args.gamma:
        if not all(math.isfinite(x) and 0 < x < math.pi / 2 for x in b) or not b[0] < b[1]:
            raise ValueError(f"beta0 range must be A < B inside (0, pi/2), got {b!r}.")
        return None, tuple(2 * math.pi * (1 - math.cos(x)) for x in b)
    return b, None


def _write(out, pm, rec):
    out = _common.ensure_out_dir(out)
    _common.write_json(out / "phase_map.json", rec)
    arrays = {c: getattr(pm, c) for c in COLUMNS}
    np.savez(out / "phase_map.npz", labels=pm.labels, beta_n=pm.beta_n, **arrays)
    _common.write_csv(out / "phase_map.csv", {c: arrays[c] for c in COLUMNS})
    from ..plotting import close_figure, plot_phase_map

    fig = plot_phase_map(pm)
    fig.savefig(out / "phase_map.png", dpi=140)
    close_figure(fig)


def run(args) -> int:
    beta0_range, gamma_range = _ranges(args)
    kw = dict(beta0_range=beta0_range, gamma_range=gamma_range, beta_n_range=tuple(args.beta_n_range),
              num_beta0=_common.count("--num-beta0", args.num_beta0, 2),
              num_beta_n=_common.count("--num-beta-n", args.num_beta_n, 2),
              criticality_samples=_common.count("--criticality-samples", args.criticality_samples, 0))
    check_phase_map_input(args.Kr_bar, **kw)  # bad input fails here, before any solve
    if args.out is not None and Path(args.out).expanduser().exists() and not Path(args.out).expanduser().is_dir():
        raise ValueError(f"--out must be a folder, got the existing file {args.out!r}.")
    pm = phase_map(args.Kr_bar, max_points=_common.count("--max-points", args.max_points, 2), **kw)
    rec = pm.record()
    if args.out is not None:
        _write(args.out, pm, rec)
    if args.json:
        _common.print_json(rec)
    else:
        for name, r in rec["regions"].items():
            b = r["beta0"]
            print(f"{name:24s} beta0 {b[0]:.4f} .. {b[1]:.4f}  ({100 * r['fraction']:.1f} % of the grid)")
        for d in rec["degenerate"]:
            print(f"degenerate point ({d['family']}): beta0 = {d['beta0']:.8f}, beta_n = {d['beta_n']:.8f}")
        if rec["unknown_fraction"]:
            print(f"not determined: {100 * rec['unknown_fraction']:.1f} % of the grid")
    return 0
