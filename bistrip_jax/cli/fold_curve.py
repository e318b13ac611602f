r"""``bistrip fold-curve``: the fold of a buckled branch of the ring followed in a second
parameter (``--vary Kr_bar`` or ``beta0``), with the circle's threshold beside it: the
bistability window over that parameter, and where it closes (the degenerate point).

``--json`` prints one object: ``family``, ``n``, ``vary``, ``points`` (objects with
``Kr_bar``, ``beta0``, ``beta_n``, ``I_r``), ``at`` (the fold solved exactly at each
``--at`` value, same keys), ``degenerate`` (``{Kr_bar, beta0, beta_n}`` or ``null``) and
``end_reason``.  ``--out DIR`` writes ``fold_curve.json`` (that object), ``fold_curve.npz``
and ``fold_curve.csv`` (the points with the threshold and the window's width) and
``fold_curve.png``.

Bad input (exit 2, nothing written): ``--vary`` other than ``Kr_bar``/``beta0``, ``--to``
equal to the start or outside the model's domain, a scene or family without a fold (a
supercritical bifurcation).
"""

import numpy as np

from .. import RingParameters, fold_curve
from . import _common

VARY = ("Kr_bar", "beta0")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "fold-curve",
        help="follow a branch's fold in Kr_bar or beta0 (the bistability window and where it closes)",
        description="The fold of the ring's buckled branch continued in a second parameter "
        "(fold system: shooting BVP plus a bordered fold condition, pseudo-arclength).",
    )
    _common.add_ring_parameters(p)
    _common.add_count(p, "--n", 2, "wavenumber, an integer >= 2")
    p.add_argument("--family", default="ridge", help="branch family: ridge or centerline (default ridge)")
    p.add_argument("--vary", required=True, help="the parameter to vary: Kr_bar or beta0")
    p.add_argument("--to", type=float, required=True, help="end value of the varied parameter")
    p.add_argument("--at", type=float, nargs="*", default=[], metavar="V",
                   help="values of the varied parameter at which the fold is solved exactly")
    p.add_argument("--max-points", type=int, default=200, help="most continuation points (default 200)")
    p.add_argument("--out", default=None, metavar="DIR", help="write JSON, NPZ, CSV and a plot here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def record(curve) -> dict:
    """The JSON object of a fold curve (module docstring)."""
    return dict(family=curve.family, n=int(curve.n), vary=curve.vary, points=curve.points(), at=curve.at(),
                degenerate=curve.degenerate, end_reason=curve.end_reason)


def _write(out, curve, rec):
    out = _common.ensure_out_dir(out)
    _common.write_json(out / "fold_curve.json", rec)
    arrays = dict(Kr_bar=curve.Kr_bar, beta0=curve.beta0, beta_n=curve.beta_n, I_r=curve.I_r,
                  threshold=curve.threshold, width=curve.beta_n - curve.threshold, at_Kr_bar=curve.at_Kr_bar,
                  at_beta0=curve.at_beta0, at_beta_n=curve.at_beta_n, at_I_r=curve.at_I_r)
    np.savez(out / "fold_curve.npz", **arrays)
    _common.write_csv(out / "fold_curve.csv",
                      {c: arrays[c] for c in ("Kr_bar", "beta0", "beta_n", "I_r", "threshold", "width")})
    from ..plotting import close_figure, plot_fold_curve

    fig = plot_fold_curve(curve)
    fig.savefig(out / "fold_curve.png", dpi=130)
    close_figure(fig)


def run(args) -> int:
    if args.vary not in VARY:
        raise ValueError(f"--vary must be one of {VARY}, got {args.vary!r}.")
    if args.family not in ("ridge", "centerline"):
        raise ValueError(f"--family must be ridge or centerline, got {args.family!r}.")
    n = _common.count("--n", args.n, 2)
    params = RingParameters(float(args.Kr_bar), float(args.beta0), 0.0)
    curve = fold_curve(params, family=args.family, n=n, vary=args.vary, to=args.to, at=args.at,
                       max_points=int(args.max_points))
    rec = record(curve)
    if args.out is not None:
        _write(args.out, curve, rec)
    if args.json:
        _common.print_json(rec)
    else:
        _common.info(f"{len(curve.beta_n)} points, {curve.end_reason}")
        for p in rec["points"]:
            print(f"{p['Kr_bar']:.6g}  {p['beta0']:.8f}  {p['beta_n']:.10f}  {p['I_r']:.6f}")
        if curve.degenerate is not None:
            print("degenerate point:", curve.degenerate)
    return 0
