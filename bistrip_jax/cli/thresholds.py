r"""``bistrip thresholds``: closed-form buckling thresholds of the circular ring (sec. 5).

For one ``(Kr_bar, beta0)`` it reports the ridge threshold (`eq:RidgeModeCriterion`) and
the centerline threshold (`eq:centerlineModeCriterion`) for the chosen ``n`` and for
``n = 2..n-max``, the over/undercurved transition ($M_{II}^0 = 0$, sec. 4/7), the
curvature class of the circular state at each threshold, admissibility
($|\beta_n| \le \pi/2$, sec. 7) and which family and ``n`` are met first as ``beta_n``
decreases from ``beta0`` and as it increases.

The centerline threshold follows the paper's equation, not its quoted 2.612 (which is
what the same equation gives with ``Kr_bar = 1``); see ``docs/discrepancies.md``.

Room is left for a ``--numeric`` flag (thresholds from the nonlinear solver, to be set
beside the closed forms): :func:`closed_form_report` builds the record both outputs use.
"""

import math

from .. import (
    RingParameters,
    centerline_threshold,
    circle_criticality,
    curvature_class,
    is_admissible,
    numeric_threshold,
    prestress_moment,
    ridge_threshold,
    threshold_table,
    transition_beta_n,
)
from . import _common

DEFAULT_N_MAX = 6


def add_parser(subparsers):
    p = subparsers.add_parser(
        "thresholds",
        help="closed-form ridge/centerline thresholds of the ring (sec. 5)",
        description="Closed-form buckling thresholds beta_n of the circular ring, "
        "eq:RidgeModeCriterion and eq:centerlineModeCriterion (sec. 5).",
    )
    _common.add_ring_parameters(p)
    _common.add_count(p, "--n", 2, "wavenumber, an integer >= 2")
    p.add_argument("--n-max", type=_common.number, default=None,
                   help=f"table for n = 2..N (default max({DEFAULT_N_MAX}, n))")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--numeric", action="store_true",
                   help="also find the thresholds from the exact Jacobian of the full ODE about the "
                        "circle, without the closed forms (keys ridge_numeric, centerline_numeric), and "
                        "the criticality of each (ridge_a2, ridge_criticality, centerline_a2, "
                        "centerline_criticality)")
    return p


def closed_form_report(Kr_bar, beta0, n, n_max=None) -> dict:
    """Everything ``bistrip thresholds`` prints, as plain Python values.

    **Raises:** `ValueError` (from the library checks) for ``Kr_bar <= 0`` or non-finite,
    ``beta0`` outside ``(0, pi/2)``, ``n`` not an integer ``>= 2``, bad ``n_max``.
    """
    ridge = float(ridge_threshold(Kr_bar, beta0, n))  # checks Kr_bar, beta0, n
    ctl = float(centerline_threshold(Kr_bar, beta0, n))
    n = int(n)
    n_max = _common.count("--n-max", max(DEFAULT_N_MAX, n) if n_max is None else n_max, 2)
    trans = float(transition_beta_n(Kr_bar, beta0))
    tab = threshold_table(Kr_bar, beta0, n_max)

    def point(beta_n):
        return {
            "beta_n": float(beta_n),
            "admissible": bool(is_admissible(beta_n)),
            "curvature_class": curvature_class(Kr_bar, beta0, beta_n),
            "M_II0": float(prestress_moment(Kr_bar, beta0, beta_n)),
        }

    return {
        "Kr_bar": float(Kr_bar),
        "beta0": float(beta0),
        "n": n,
        "ridge": ridge,
        "centerline": ctl,
        "transition": trans,
        "admissible": {"ridge": bool(is_admissible(ridge)),
                       "centerline": bool(is_admissible(ctl))},
        "at_threshold": {"ridge": point(ridge), "centerline": point(ctl)},
        "beta_n_max": math.pi / 2,
        "first_instability": {f.direction: f._asdict() for f in tab.first},
        "table": {
            "n_max": n_max,
            "n": tab.n.tolist(),
            "ridge": tab.ridge.tolist(),
            "centerline": tab.centerline.tolist(),
            "ridge_admissible": tab.ridge_admissible.tolist(),
            "centerline_admissible": tab.centerline_admissible.tolist(),
            "ridge_class": [curvature_class(Kr_bar, beta0, b) for b in tab.ridge],
            "centerline_class": [curvature_class(Kr_bar, beta0, b) for b in tab.centerline],
        },
        "method": "closed form (sec. 5)",
    }


def _yn(flag):
    return "yes" if flag else "NO"


def format_report(r: dict) -> str:
    """The readable table of :func:`closed_form_report`."""
    lines = [
        f"Closed-form thresholds (sec. 5) at Kr_bar = {r['Kr_bar']:g}, beta0 = {r['beta0']:g}",
        f"  over/undercurved transition (M_II^0 = 0): beta_n = {r['transition']:.6f}",
        f"  admissible: |beta_n| <= pi/2 = {r['beta_n_max']:.6f}",
        "",
        f"  n = {r['n']}:",
    ]
    for fam in ("ridge", "centerline"):
        p = r["at_threshold"][fam]
        lines.append(
            f"    {fam:<10s} beta_n = {p['beta_n']:10.6f}   {p['curvature_class']:<11s}"
            f"  M_II^0 = {p['M_II0']:+10.4f}   admissible: {_yn(p['admissible'])}"
        )
    t = r["table"]
    lines += ["", f"  {'n':>3s}  {'ridge':>10s}  {'class':<11s} {'adm':<3s}   "
              f"{'centerline':>10s}  {'class':<11s} {'adm':<3s}"]
    for i, n in enumerate(t["n"]):
        lines.append(
            f"  {n:3d}  {t['ridge'][i]:10.6f}  {t['ridge_class'][i]:<11s} "
            f"{_yn(t['ridge_admissible'][i]):<3s}   {t['centerline'][i]:10.6f}  "
            f"{t['centerline_class'][i]:<11s} {_yn(t['centerline_admissible'][i]):<3s}"
        )
    lines.append("")
    for direction, f in r["first_instability"].items():
        head = f"  first as beta_n {direction:<10s} from beta0 (n <= {t['n_max']}): "
        if f["family"] == "none":
            lines.append(head + "none")
        else:
            lines.append(head + f"{f['family']} n = {f['n']} at beta_n = {f['beta_n']:.6f}"
                         f" (admissible: {_yn(f['admissible'])})")
    return "\n".join(lines)


def numeric_report(Kr_bar, beta0, n) -> dict:
    """Thresholds of wavenumber `n` from the co-rotating Jacobian of the full ODE
    (:func:`bistrip_jax.stability.numeric_thresholds`), scanned over the admissible
    range `|beta_n| <= pi/2`; `None` where a family has no threshold there.  With each
    threshold, its criticality (:func:`bistrip_jax.circle_criticality`, ``docs/criticality.md``):
    `<family>_a2` and `<family>_criticality` (`"subcritical"` / `"supercritical"`), `None`
    without a threshold or where the shooting discretisation is too large for a dense
    Jacobian (`criticality_note` says why)."""
    out = {}
    for fam in ("ridge", "centerline"):
        v = numeric_threshold(Kr_bar, beta0, int(n), fam)
        out[f"{fam}_numeric"] = None if not math.isfinite(v) else v
        out[f"{fam}_a2"] = out[f"{fam}_criticality"] = None
        if out[f"{fam}_numeric"] is None:
            continue
        try:
            c = circle_criticality(RingParameters(Kr_bar, beta0, beta0), fam, int(n))
        except ValueError as e:  # a discretisation too large for a dense Jacobian (stiff ridges)
            out["criticality_note"] = str(e)
            continue
        out[f"{fam}_a2"], out[f"{fam}_criticality"] = float(c.a2), c.criticality
    return out


def run(args) -> int:
    report = closed_form_report(args.Kr_bar, args.beta0, args.n, args.n_max)
    if args.numeric:
        report.update(numeric_report(args.Kr_bar, args.beta0, args.n))
    if args.json:
        _common.print_json(report)
    else:
        print(format_report(report))
        if args.numeric:
            print(f"\n  from the exact Jacobian of the full ODE (no closed form), n = {int(args.n)}:")
            for fam in ("ridge", "centerline"):
                v = report[f"{fam}_numeric"]
                a2 = report[f"{fam}_a2"]
                crit = "" if a2 is None else f"   a2 = {a2:+.6g} ({report[f'{fam}_criticality']})"
                print(f"    {fam:10s} beta_n = " + ("none in |beta_n| <= pi/2" if v is None else f"{v:.10f}") + crit)
    return 0
