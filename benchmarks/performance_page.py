"""Write ``docs/performance.md`` from the benchmark records ``benchmarks/results/*.json``.

The page is generated, never edited by hand: ``tests/test_docs.py`` checks that it equals
what :func:`render` makes of the records in the repository.  Each section names the
benchmark script, the commit and the machine of its record (the ``commit`` and
``machine`` fields, written by ``benchmarks/_provenance.py``).

    python benchmarks/performance_page.py          # writes docs/performance.md
    python benchmarks/performance_page.py --check  # exit 1 when the page is out of date
"""

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
PAGE = ROOT / "docs" / "performance.md"


def load(results=RESULTS) -> dict:
    """name -> record, for every ``*.json`` in `results`."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(Path(results).glob("*.json"))}


def sec(x) -> str:
    """A duration in seconds, to 2-3 significant digits."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.3f} s" if x < 0.1 else f"{x:.2f} s" if x < 10 else f"{x:.1f} s"


def sci(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1e}"


def provenance(rec, script) -> str:
    return f"`benchmarks/{script}`; commit `{rec.get('commit', 'unknown')}`; {rec.get('machine', 'machine unknown')}"


def table(header, rows) -> list:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return out


# ------------------------------------------------------------------------------ sections


def first_solve(rec) -> list:
    s = rec["scene"]
    rows = []
    for i, run in enumerate(rec["runs"], 1):
        for kind in ("cold", "warm"):
            r = run[kind]
            rows.append((f"{i}, {kind}", sec(r["import_s"]), sec(r["first_solve_s"]), sec(r["second_solve_s"])))
    return [
        "## First solve in a new process",
        "",
        f"What a new notebook kernel or script pays for its first `solve_ring` (scene "
        f"`Kr_bar = {s['Kr_bar']}`, `beta0 = {s['beta0']}`, `beta_n = {s['beta_n']}`, {s['seed']} seed "
        f"`n = {s['n']}`, default `Shooting`): each row is a new process; *cold* starts from an "
        "empty persistent compilation cache, *warm* from the cache the cold process filled "
        "(`import bistrip_jax` turns it on: [numerics.md](numerics.md), *Compilation cache*).",
        "",
        *table(("run", "import", "first solve", "second solve"), rows),
        "",
        f"Best of {len(rec['runs'])}: first solve **{sec(rec['cold_first_solve_s'])} cold, "
        f"{sec(rec['warm_first_solve_s'])} warm**; the solve itself {sec(rec['solve_s'])}.",
        "",
        f"Record: {provenance(rec, 'first_solve.py')}.",
        "",
    ]


def diagram(rec) -> list:
    st = rec["settings"]
    phases = [(k, sec(rec["phases_cold_s"].get(k)), sec(v)) for k, v in rec["phases_warm_s"].items()]
    branches = [(f"{b['family']}, n = {b['n']}", f"{b['bifurcation']:.10f}",
                 ", ".join(f"{f:.10f}" for f in b["folds"]) or "none", b["num_points"], b["end_reason"])
                for b in rec["branches"]]
    t = rec["targets"]
    return [
        "## The default diagram",
        "",
        f"`bistrip diagram --no-plots` on the default scene (`Kr_bar = {st['Kr_bar']}`, "
        f"`beta0 = {st['beta0']}`; {st['segments']} segments x {st['steps_per_segment']} {st['solver']} "
        f"steps, refined to {st['refine_steps_per_segment']} steps where `|mu|` passes {st['refine_mu']:g}; "
        f"{rec['workers']} worker threads), each run a separate process: cold with a new "
        "persistent cache, warm with the cache the cold run filled (every branch recomputed).",
        "",
        f"**Cold {sec(rec['cold_s'])}, warm {sec(rec['warm_s'])}** (targets {t['cold_s']:.0f} s and "
        f"{t['warm_s']:.0f} s) for {rec['points']} points ({rec['points_per_s_warm']:.1f} points/s warm).",
        "",
        *table(("phase", "cold", "warm"), phases),
        "",
        *table(("branch", "leaves the circle at", "folds", "points", "end"), branches),
        "",
        f"Record: {provenance(rec, 'diagram.py')}.",
        "",
    ]


def solve(rec) -> list:
    s = rec["scene"]
    rows = []
    for r in rec["bistrip_jax"]:
        m = r.get("scipy_match") or {}
        rows.append((f"{r['solver']} {r['segments']} x {r['steps_per_segment']}", r["resolve_method"],
                     sec(r["compile_s"]) if r["compile_s"] > 0.1 else "shared", sec(r["seed_solve_s"]),
                     sec(r["resolve_s"]) if r.get("all_converged") else "not all converged",
                     sci(r["err_beta_max"]),
                     f"{m['tol']:g}: {m['speedup_resolve']:.1f}x" if m else "-"))
    scipy = [(f"{r['tol']:g}", r["mesh"], sec(r["seed_solve_s"]), sec(r["resolve_s"]), sci(r["err_beta_max"]))
             for r in rec["scipy_solve_bvp"]]
    return [
        "## One ring solve against `scipy.integrate.solve_bvp`",
        "",
        f"Ridge branch `n = {s['n']}` at `beta_n = {s['beta_n']}` (`Kr_bar = {s['Kr_bar']}`, "
        f"`beta0 = {s['beta0']}`): a seeded solve, then re-solves at "
        f"{', '.join(str(b) for b in s['resolve_beta_n'])}, each from the previous solution "
        f"(best of {rec['repeats']}, median over the steps). Errors are max_s `|beta - beta_ref|` "
        f"against {rec['reference']['solver']} {rec['reference']['segments']} x "
        f"{rec['reference']['steps_per_segment']}. *vs solve_bvp*: the `solve_bvp` tolerance whose "
        "error is at least as large, and how many times faster the re-solve is here. "
        "`solve_bvp` solves the same `Phi` (jitted, with its analytic Jacobian) and the "
        "boundary conditions `eq:auto-bcs`.",
        "",
        *table(("shooting", "re-solve", "compile", "seeded solve", "re-solve", "error", "vs solve_bvp"), rows),
        "",
        *table(("solve_bvp tol", "mesh", "seeded solve", "re-solve", "error"), scipy),
        "",
        f"Record: {provenance(rec, 'solve.py')}.",
        "",
    ]


def speed_accuracy(rec) -> list:
    ref = rec["reference"]
    est = rec["reference_error_estimate"]
    rows = []
    order = lambda r: (r["solver"] == "Kvaerno5", r["rtol"] is not None)  # noqa: E731 - fixed steps first
    for r in sorted(rec["rows"], key=order):
        so, th, fo = r["solve"], r["threshold"], r["fold"]
        if "did_not_finish" in fo:
            fold_err, fold_t = "did not finish", "-"
        elif fo.get("fold") is None:
            why = fo["end_reason"].split(":")[0] if fo["end_reason"].startswith("|mu|") else f"{fo['points']} points"
            fold_err, fold_t = f"not reached ({why})", f"{sec(fo['warm_s'])} ({sec(fo['cold_s'])})"
        else:
            fold_err, fold_t = sci(fo.get("err")), f"{sec(fo['warm_s'])} ({sec(fo['cold_s'])})"
        load = r.get("load_avg_1min") or []
        rows.append((r["setting"].replace("x", " x ", 1),
                     sci(so.get("err_I_r")) if so.get("converged") else f"failed: {so.get('reason', '').rstrip('.')}",
                     sec(so.get("warm_s")) if so.get("converged") else "-",
                     sci(th.get("err")), fold_err, fold_t,
                     "-".join(f"{v:.1f}" for v in load) or "-"))
    f32 = rec["float32"]
    return [
        "## Speed against accuracy",
        "",
        f"Default scene, ridge `n = {rec['scene']['n']}`. For each setting (segments x steps per "
        "segment, solver, `rtol` for adaptive steps): the error of one solve in `I_r`, of the "
        "ridge threshold's location and of the ridge fold's location, against "
        f"{ref['setting'].replace('x', ' x ')} (its own change when its steps are halved: "
        f"{sci(est['I_r'])} in `I_r`, {sci(est['threshold'])} in the threshold, {sci(est['fold'])} "
        "in the fold), with warm and cold (compilation included) wall times. Each setting runs "
        "in its own process; *load* is the 1-minute load average before and after it. The "
        "threshold errors are against the reference with the same locator; against the closed "
        f"form ({rec['closed_form_threshold']:.12f}) the locator is limited to ~2e-9.",
        "",
        *table(("setting", "`I_r` error", "solve warm", "threshold error", "fold error",
                "fold warm (cold)", "load"), rows),
        "",
        "![speed against accuracy](figures/speed_accuracy.png)",
        "",
        "The defaults of the package sit on this front: `solve_ring` and the circle use Tsit5 "
        "32 x 8; `bistrip diagram` uses Dopri8 32 x 8 and refines the branch to Dopri8 32 x 32 "
        "(4 pieces of 8 steps) where `|mu|` passes 1e-6, where 8 steps lose the "
        "localising ridge profile past the fold ([numerics.md](numerics.md)). Adaptive steps "
        "and Kvaerno5 are offered, not recommended: the problem is not stiff at these step sizes.",
        "",
        f"Float32 (the solver refuses it: `check_x64`): at a float64-converged solution "
        f"({f32['setting']}), the float32 shooting residual is {sci(f32['residual_max_float32'])} "
        f"against Newton's `residual_tol` {f32['residual_tol']:g}; the correction it asks for "
        f"(condition number {f32['jacobian_cond']:.1e}) is {sci(f32['newton_correction_max'])} in the "
        f"unknowns and {sci(f32['I_r_error_from_residual_floor'])} in `I_r`.",
        "",
        f"Record: {provenance(rec, 'speed_accuracy.py')} (commit: the one that stored the record).",
        "",
    ]


def maps(rec) -> list:
    n, w = rec["numeric"], rec["window"]
    g = rec["grid"]
    rows = [("vmap", n["points"], sec(n["vmap"]["run_s"]), f"{n['vmap']['points_per_s']:.1f}",
             sci(n["vmap"]["max_abs_err_vs_closed_form"])),
            ("Python loop", n["points"], sec(n["python_loop"]["run_s"]), f"{n['python_loop']['points_per_s']:.1f}", "-"),
            ("scipy `brentq` peer", n["scipy_brentq"]["points"], sec(n["scipy_brentq"]["run_s"]),
             f"{n['scipy_brentq']['points_per_s']:.2f}", sci(n["scipy_brentq"]["max_abs_err_vs_closed_form"]))]
    return [
        "## Threshold maps",
        "",
        f"Numeric thresholds (exact Jacobian of the full ODE) on a {g['Kr_bar'][2]} x {g['beta0'][2]} "
        f"grid of `(Kr_bar, beta0)` (`Kr_bar` {g['Kr_bar'][0]:g}-{g['Kr_bar'][1]:g}, `beta0` "
        f"{g['beta0'][0]:g}-{g['beta0'][1]:g}) for `n` in {g['n']}, both families: "
        f"compile and first call {sec(n['vmap']['compile_plus_first_s'])}, then",
        "",
        *table(("route", "points", "run", "points/s", "max error vs closed form"), rows),
        "",
        f"Window map (threshold to fold by a fixed-shape continuation, {w['shooting']}, "
        f"{w['num_points']} points a branch): {w['points']} grid points, cold {sec(w['cold_s'])}, "
        f"warm {sec(w['warm_s'])} ({sec(w['warm_s_per_point'])} a point). See [maps.md](maps.md).",
        "",
        f"Record: {provenance(rec, 'maps.py')}.",
        "",
    ]


def threshold_map(rec) -> list:
    return [
        "## Closed-form threshold map",
        "",
        f"{rec['points']:.1e} evaluations (both families, {len(rec['grid']['n'])} values of `n`): "
        f"JAX {rec['jax_evals_per_s']:.2e} evaluations/s after {sec(rec['compile_s'])} of compilation, "
        f"NumPy {rec['numpy_evals_per_s']:.2e}/s (JAX {rec['speedup_jax_over_numpy']:.2f}x); the two "
        f"agree to {max(rec['max_abs_diff'].values()):.1e}.",
        "",
        f"Record: {provenance(rec, 'threshold_map.py')}.",
        "",
    ]


SECTIONS = {"first_solve": first_solve, "diagram": diagram, "solve": solve,
            "speed_accuracy": speed_accuracy, "maps": maps, "threshold_map": threshold_map}


def render(records: dict) -> str:
    """The page for `records` (name -> record); a record without a section is listed."""
    lines = [
        "# Performance",
        "",
        "<!-- generated by benchmarks/performance_page.py from benchmarks/results/*.json: do not edit -->",
        "",
        "Measured by the scripts in `benchmarks/` (`make bench` runs them all), each writing "
        "`benchmarks/results/<name>.json`; this page is generated from those records by "
        "`python benchmarks/performance_page.py`. Every section names its script, the commit "
        "and the machine. Wall times on a shared machine vary by 10-30 % from run to run.",
        "",
    ]
    for name, section in SECTIONS.items():
        if name in records:
            lines += section(records[name])
    other = sorted(set(records) - set(SECTIONS))
    if other:
        lines += ["## Other records", "", *[f"- `benchmarks/results/{n}.json`" for n in other], ""]
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/performance.md is out of date")
    a = ap.parse_args(argv)
    text = render(load())
    if a.check:
        same = PAGE.is_file() and PAGE.read_text() == text
        print("docs/performance.md is up to date" if same else "docs/performance.md is out of date")
        return 0 if same else 1
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
