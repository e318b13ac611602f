"""``bistrip fit pinch DATA.csv``: the ridge stiffness from pinch-test angles (sec. 6.2);
``bistrip fit onset DATA.csv``: the ridge stiffness from observed ridge buckling onsets of
rings (sec. 5; ``docs/fitting_ring.md``); ``bistrip fit fold DATA.csv --Kr-init K``: the
ridge stiffness from observed snap-back points (the fold of the buckled branch, sec. 7).

CSV format: a header row, then one row per measurement, comma-separated, with columns

- ``theta0``: flap angle to the symmetry plane at the ridge, ``pi/2 - beta``, radians;
- ``phi``: angle between the segments ridge -> tip of the two flaps, radians;
- ``force`` (optional): the dimensionless load ``f w**2 / B``, used only as the initial
  guess of the fitted loads.

Other columns are ignored.  Geometry and definitions: ``docs/pinch.md``.

Onset CSV: a header row, then one row per ring at its ridge buckling onset, with columns

- ``beta_n``: natural half ridge angle of the crease, radians;
- ``beta0`` (circular ridge angle, radians) or ``gamma`` (removed sector, radians,
  ``eq:planar-beta0``): exactly one of the two.

Fold CSV: a header row, then one row per ring, with columns

- ``beta0``: circular ridge angle of the ring, radians, in ``(0, pi/2)``;
- ``beta_n``: the natural half ridge angle at which the buckled ring snapped back to the
  circle (the fold of the ridge branch), radians.
"""

import argparse
import csv
import math
from pathlib import Path

import numpy as np

from .. import fit_folds, fit_onset, fit_pinch, fold_fit_curve, kr_bar_from_kr_hat
from . import _common

CSV_HELP = (
    "CSV with a header row and columns theta0,phi (radians; theta0 = pi/2 - beta is the "
    "flap angle to the symmetry plane at the ridge, phi the angle between the segments "
    "ridge->tip of the two flaps); an optional column 'force' (f w^2/B) is used as the "
    "initial guess of the unknown loads; other columns are ignored (docs/pinch.md)."
)


ONSET_CSV_HELP = (
    "CSV with a header row and columns beta_n and either beta0 or gamma (radians): the "
    "crease's natural half angle and the ring's circular ridge angle, or the removed sector "
    "gamma (beta0 = arccos(1 - gamma/2pi)); other columns are ignored."
)


FOLD_CSV_HELP = (
    "CSV with a header row and columns beta0 (the ring's circular ridge angle, radians, in "
    "(0, pi/2)) and beta_n (the natural half angle at which its buckled shape snapped back to "
    "the circle: the fold of the branch, radians); other columns are ignored."
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``fit`` (with sub-command ``pinch``) to the main parser's `subparsers`."""
    parser = subparsers.add_parser(
        "fit",
        help="fit model parameters to measurements",
        description="Fit model parameters to measurements.",
    )
    sub = parser.add_subparsers(dest="fit_target", metavar="TARGET", required=True)
    pinch = sub.add_parser(
        "pinch",
        help="ridge stiffness Kr_hat = w^2 Kr / B from a pinch test (sec. 6.2)",
        description=(
            "Fit Kr_hat = w^2 Kr / B (and optionally beta_n) to pinch-test angles whose "
            "loads are unknown (sec. 6.2 of Dias & Audoly). Prints the estimate with its "
            "standard error, writes pinch_fit.png and pinch_fit.json into --out."
        ),
        epilog=CSV_HELP,
    )
    pinch.add_argument("data", metavar="DATA.csv", help=CSV_HELP)
    pinch.add_argument(
        "--beta-n", type=float, default=None, metavar="X",
        help="natural half ridge angle beta_n, radians (required unless --fit-beta-n; "
        "with --fit-beta-n, the initial guess)",
    )
    pinch.add_argument(
        "--fit-beta-n", action="store_true", help="also fit beta_n (unknown natural angle)"
    )
    pinch.add_argument(
        "--out", default="out/fit", metavar="DIR",
        help="output folder for pinch_fit.png and pinch_fit.json (default: out/fit)",
    )
    pinch.add_argument(
        "--json", action="store_true", help="print the result as one JSON object on stdout"
    )
    pinch.add_argument("--r0", type=float, default=None, metavar="R",
                       help="ring radius r0, to report Kr_bar = (r0/w)^2 Kr_hat (with --w)")
    pinch.add_argument("--w", type=float, default=None, metavar="W",
                       help="flap width w, same unit as --r0")
    onset = sub.add_parser(
        "onset",
        help="ridge stiffness Kr_bar from rings observed at their ridge buckling onset",
        description=(
            "Fit Kr_bar to rings at their ridge buckling onset of wavenumber n: the natural "
            "angle beta_n of each equals the ridge threshold at its beta0 (thresholds from "
            "the exact Jacobian of the full ODE, docs/fitting_ring.md). Prints the estimate "
            "with its standard error, writes onset_fit.json into --out."
        ),
        epilog=ONSET_CSV_HELP,
    )
    onset.add_argument("data", metavar="DATA.csv", help=ONSET_CSV_HELP)
    onset.add_argument("--n", type=int, default=2, help="wavenumber of the onset (default 2)")
    onset.add_argument("--out", default="out/fit", metavar="DIR",
                       help="output folder for onset_fit.json (default: out/fit)")
    onset.add_argument("--json", action="store_true",
                       help="print the result as one JSON object on stdout")
    fold = sub.add_parser(
        "fold",
        help="ridge stiffness Kr_bar from observed snap-back points (folds of the ridge branch)",
        description=(
            "Fit Kr_bar (and with --fit-beta0 a common offset of beta0) to the natural angles "
            "at which buckled rings snapped back to the circle: the folds of the ridge branch of "
            "wavenumber n, from the shooting BVP plus the fold condition, derivatives by the "
            "implicit function theorem (docs/fitting_ring.md). Prints the estimate with its "
            "standard error, writes fold_fit.json, fold_fit.csv and fold_fit.png into --out."
        ),
        epilog=FOLD_CSV_HELP,
    )
    fold.add_argument("data", metavar="DATA.csv", help=FOLD_CSV_HELP)
    fold.add_argument("--Kr-init", dest="Kr_init", type=float, required=True, metavar="K",
                      help="initial guess of Kr_bar (the fold has no closed form)")
    fold.add_argument("--fit-beta0", action="store_true",
                      help="also fit one offset common to every beta0 (needs two different beta0)")
    fold.add_argument("--n", type=int, default=2, help="wavenumber of the branch (default 2)")
    fold.add_argument("--out", default="out/fit", metavar="DIR",
                      help="output folder for fold_fit.json, .csv and .png (default: out/fit)")
    fold.add_argument("--json", action="store_true",
                      help="print the result as one JSON object on stdout")
    return parser


def read_csv_columns(path, required, optional=()) -> dict:
    """Read the named float columns of a CSV with a header row (names case-insensitive):
    ``{name: array}`` for the `required` and present `optional` columns.

    **Raises:** `ValueError` for a missing or empty file, missing columns, non-numeric
    or non-finite values.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"data file not found: {str(path)!r}.")
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"data file {str(path)!r} is empty; expected a header row "
                         f"{','.join(required)} and one row per measurement.")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(
            f"data file {str(path)!r} lacks column(s) {', '.join(missing)}; the header row "
            f"must name {' and '.join(required)}, got {rows[0]!r}."
        )
    body = rows[1:]
    if not body:
        raise ValueError(f"data file {str(path)!r} has a header but no data rows.")
    cols = {name: header.index(name) for name in (*required, *optional) if name in header}
    out = {}
    for name, j in cols.items():
        values = []
        for k, row in enumerate(body, start=2):
            try:
                v = float(row[j])
            except (IndexError, ValueError):
                raise ValueError(
                    f"{str(path)!r} line {k}: column {name!r} is not a number "
                    f"(got {row[j] if j < len(row) else 'nothing'!r})."
                ) from None
            if not math.isfinite(v):
                raise ValueError(
                    f"{str(path)!r} line {k}: column {name!r} is {v!r}; NaN/inf values are "
                    "not allowed (remove the row)."
                )
            values.append(v)
        out[name] = np.asarray(values)
    return out


def read_onset_csv(path) -> dict:
    """Read an onset CSV: ``{"beta_n", "beta0" or "gamma"}`` as float arrays.

    **Raises:** `ValueError` for a bad file (:func:`read_csv_columns`) or unless exactly one
    of the columns beta0 and gamma is present.
    """
    out = read_csv_columns(path, ("beta_n",), ("beta0", "gamma"))
    if ("beta0" in out) == ("gamma" in out):
        raise ValueError(f"data file {str(path)!r} must have exactly one of the columns "
                         "beta0 and gamma (radians) besides beta_n.")
    return out


def _fields(fit, convert, *names) -> dict:
    """`{name: convert(fit.<name>)}` for each of `names`, in their order."""
    return {k: convert(getattr(fit, k)) for k in names}


def _as_list(x) -> list:
    return np.asarray(x).tolist()


def _fit_status(fit, args) -> dict:
    """The fields every fit summary shares: residual, noise estimate, outcome, data file."""
    return {**_fields(fit, float, "residual_norm", "sigma"), "dof": int(fit.dof),
            "converged": bool(fit.converged), "reason": fit.reason, "num_steps": int(fit.num_steps),
            "data": str(args.data)}


def _onset_summary(fit, args) -> dict:
    return {**_fields(fit, float, "Kr_bar", "Kr_bar_se", "log_Kr_bar", "log_Kr_bar_se"), "n": int(args.n),
            **_fields(fit, _as_list, "beta0", "beta_n_model", "residuals"), **_fit_status(fit, args)}


def _write_summary(out, target: str, summary: dict) -> None:
    """Write `summary` to `out/<target>_fit.json`.

    **Raises:** `ValueError` when the fit did not converge (the file stays, flagged).
    """
    _common.write_json(out / f"{target}_fit.json", summary)
    if not summary["converged"]:
        raise ValueError(
            f"the {target} fit did not converge ({summary['reason']}) after "
            f"{summary['num_steps']} steps; nothing is reported as a result (flagged "
            f"output in {str(out)!r})."
        )


def run_onset(args) -> int:
    """Run ``bistrip fit onset``; return 0 on success.

    **Raises:** `ValueError` (the main CLI prints it and exits 2) for bad data or options, or
    a fit that did not converge (the JSON is still written, flagged).
    """
    data = read_onset_csv(args.data)
    fit = fit_onset(data["beta_n"], beta0=data.get("beta0"), gamma=data.get("gamma"), n=args.n)
    summary = _onset_summary(fit, args)
    out = _common.ensure_out_dir(args.out)
    _write_summary(out, "onset", summary)
    if args.json:
        _common.print_json(summary)
    else:
        print("\n".join([
            f"Kr_bar = {summary['Kr_bar']:.6g} +/- {summary['Kr_bar_se']:.3g}  "
            f"(r0^2 Kr / B, 1 standard error; ridge onsets, n = {args.n})",
            f"residual norm = {summary['residual_norm']:.3g} rad, sigma = "
            f"{summary['sigma']:.3g} rad, {len(summary['beta0'])} rings, "
            f"{summary['num_steps']} steps, converged",
            f"wrote {out / 'onset_fit.json'}",
        ]))
    return 0


def read_fold_csv(path) -> dict:
    """Read a fold CSV: ``{"beta0", "beta_n"}`` as float arrays.

    **Raises:** `ValueError` for a bad file (:func:`read_csv_columns`).
    """
    return read_csv_columns(path, ("beta0", "beta_n"))


def run_fold(args) -> int:
    """Run ``bistrip fit fold``; return 0 on success.

    **Raises:** `ValueError` (the main CLI prints it and exits 2) for bad data or options
    (before any solve: nothing written), or a fit that did not converge (the JSON is still
    written, flagged).
    """
    data = read_fold_csv(args.data)
    n = _common.count("--n", args.n, 2)
    fit = fit_folds(data["beta0"], data["beta_n"], Kr_bar_init=args.Kr_init, fit_beta0=args.fit_beta0, n=n)
    summary = {**fit.to_dict(), "beta_n_data": _as_list(data["beta_n"]), "Kr_init": float(args.Kr_init),
               "data": str(args.data)}
    curve = fold_fit_curve(fit) if summary["converged"] else None
    out = _common.ensure_out_dir(args.out)
    _common.write_csv(out / "fold_fit.csv", {"beta0": data["beta0"], "beta_n": data["beta_n"],
                                              "beta_n_model": fit.beta_n_model, "residual": fit.residuals})
    if curve is not None:
        from ..plotting import close_figure, ensure_backend, plot_fold_fit

        ensure_backend()
        fig = plot_fold_fit(curve, np.asarray(fit.beta0), data["beta_n"], Kr_bar=fit.Kr_bar, Kr_bar_se=fit.Kr_bar_se)
        fig.savefig(out / "fold_fit.png", dpi=120)
        close_figure(fig)
    _write_summary(out, "fold", summary)
    if args.json:
        _common.print_json(summary)
    else:
        lines = [f"Kr_bar = {summary['Kr_bar']:.6g} +/- {summary['Kr_bar_se']:.3g}  "
                 f"(r0^2 Kr / B, 1 standard error; snap-back points, ridge n = {n})"]
        if args.fit_beta0:
            lines.append(f"beta0 offset = {summary['beta0_offset']:.3g} +/- {summary['beta0_offset_se']:.3g} rad")
        lines += [f"residual norm = {summary['residual_norm']:.3g} rad, sigma = {summary['sigma']:.3g} rad, "
                  f"{len(summary['beta0'])} rings, {summary['num_steps']} steps, converged",
                  f"wrote {out / 'fold_fit.json'}, {out / 'fold_fit.csv'} and {out / 'fold_fit.png'}"]
        print("\n".join(lines))
    return 0


def read_pinch_csv(path) -> dict:
    """Read a pinch CSV: ``{"theta0", "phi", "force" (or None)}`` as float arrays.

    **Raises:** `ValueError` for a missing or empty file, missing columns, non-numeric
    or non-finite values.
    """
    out = read_csv_columns(path, ("theta0", "phi"), ("force",))
    out.setdefault("force", None)
    return out


def _summary(fit, args) -> dict:
    d = {**_fields(fit, float, "Kr_hat", "Kr_hat_se", "log_Kr_hat", "log_Kr_hat_se", "beta_n", "beta_n_se"),
         "fit_beta_n": bool(fit.fit_beta_n), **_fields(fit, _as_list, "forces", "forces_se"),
         **_fit_status(fit, args)}
    if args.r0 is not None and args.w is not None:
        scale = (args.r0 / args.w) ** 2
        d["r0"], d["w"] = args.r0, args.w
        d["Kr_bar"] = float(kr_bar_from_kr_hat(fit.Kr_hat, args.r0, args.w))
        d["Kr_bar_se"] = scale * float(fit.Kr_hat_se)
    return d


def run(args) -> int:
    """Run ``bistrip fit pinch``; return 0 on success.

    **Raises:** `ValueError` (the main CLI prints it and exits 2) for bad data, bad options
    or a fit that did not converge (the plot and JSON are still written, flagged).
    """
    target = getattr(args, "fit_target", None)
    if target == "onset":
        return run_onset(args)
    if target == "fold":
        return run_fold(args)
    if target != "pinch":
        raise ValueError(f"unknown fit target {target!r}; expected 'pinch', 'onset' or 'fold'.")
    if (args.r0 is None) != (args.w is None):
        raise ValueError("--r0 and --w go together (Kr_bar = (r0/w)^2 Kr_hat); give both.")
    if not args.fit_beta_n and args.beta_n is None:
        raise ValueError("beta_n is unknown: give --beta-n X (radians) or --fit-beta-n.")
    data = read_pinch_csv(args.data)

    from ..plotting import close_figure, ensure_backend, plot_pinch_fit

    if args.r0 is not None:
        kr_bar_from_kr_hat(1.0, args.r0, args.w)  # checks r0, w > 0 before the fit
    fit = fit_pinch(
        data["theta0"], data["phi"], beta_n=args.beta_n, fit_beta_n=args.fit_beta_n,
        forces_init=data["force"],
    )
    summary = _summary(fit, args)
    out = _common.ensure_out_dir(args.out)
    ensure_backend()
    fig = plot_pinch_fit(fit, data["theta0"], data["phi"])
    fig.savefig(out / "pinch_fit.png", dpi=120)
    close_figure(fig)
    _write_summary(out, "pinch", summary)
    if args.json:
        _common.print_json(summary)
    else:
        lines = [
            f"Kr_hat = {summary['Kr_hat']:.6g} +/- {summary['Kr_hat_se']:.3g}  "
            "(w^2 Kr / B, 1 standard error)",
        ]
        if args.fit_beta_n:
            lines.append(f"beta_n = {summary['beta_n']:.6g} +/- {summary['beta_n_se']:.3g} rad")
        else:
            lines.append(f"beta_n = {summary['beta_n']:.6g} rad (fixed)")
        if "Kr_bar" in summary:
            lines.append(f"Kr_bar = {summary['Kr_bar']:.6g} +/- {summary['Kr_bar_se']:.3g}  "
                         f"((r0/w)^2 Kr_hat, r0 = {args.r0:g}, w = {args.w:g})")
        lines.append(f"residual norm = {summary['residual_norm']:.3g} rad, sigma = "
                     f"{summary['sigma']:.3g} rad, {len(summary['forces'])} points, "
                     f"{summary['num_steps']} steps, converged")
        lines.append(f"wrote {out / 'pinch_fit.png'} and {out / 'pinch_fit.json'}")
        print("\n".join(lines))
    return 0
