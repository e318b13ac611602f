"""Benchmark: the price of each accuracy knob of the ring solver, in one run.

Default scene (Kr_bar = 155, beta0 = 0.535, n = 2), three quantities per setting:

* **solve**: `I_r` of the ridge solution at beta_n = 0.18 (seeded Newton); cold = the
  first call (compilation included), warm = a re-solve at beta_n = 0.181 from that solution
  (best of `--repeats`);
* **threshold**: the ridge threshold located as the minimum of the smallest singular value
  of the plain BVP's Jacobian on the circle (no closed form inside the bracket); cold = the
  first location (the Jacobian compiles), warm = the same location again;
* **fold**: the ridge fold located by continuation from the branch point and the bordered
  fold solve (`ring.follow_branch`, up to 9 points); cold = first run, warm = second.

Errors are against the tightest setting (Dopri8, 32 segments x 32 steps), whose own error
is estimated by halving its steps (Dopri8 32 x 16) and printed; the threshold is also
compared with the closed form `eq:RidgeModeCriterion`.  Knobs: the diffrax solver (Tsit5,
Dopri8, Kvaerno5), fixed steps per segment, segments, adaptive `rtol` (PID controller).
Precision: float64 only; the solver has no float32 path (the package runs in float64 and
checks it), which the JSON records.

Usage: ``python benchmarks/speed_accuracy.py [--quick] [--repeats 3]``; prints a table,
writes ``benchmarks/results/speed_accuracy.json`` and a Pareto plot
``benchmarks/results/speed_accuracy.png``.
"""

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax

jax.config.update("jax_compilation_cache_dir", None)  # time real compilations

import diffrax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import minimize_scalar  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.analysis import ridge_threshold  # noqa: E402
from bistrip_jax.base_state import RingParameters  # noqa: E402
from bistrip_jax.scenes import ring  # noqa: E402
from bistrip_jax.solvers import Shooting, shooting_jacobian, solve_ring  # noqa: E402
from bistrip_jax.solvers.shooting import (  # noqa: E402
    circle_nodes,
    family_code,
    state_scale,
    unknowns_from_nodes,
)

RESULTS = Path(__file__).resolve().parent / "results"
KR, BETA0 = 155.0, 0.535
SOLVERS = {"Tsit5": diffrax.Tsit5, "Dopri8": diffrax.Dopri8, "Kvaerno5": diffrax.Kvaerno5}

#: (solver, segments, steps per segment, rtol or None)
SETTINGS = [
    ("Tsit5", 32, 4, None), ("Tsit5", 32, 8, None), ("Tsit5", 32, 16, None),
    ("Tsit5", 32, 64, None), ("Tsit5", 64, 8, None), ("Dopri8", 32, 8, None),
    ("Tsit5", 32, 8, 1e-6), ("Tsit5", 32, 8, 1e-9), ("Kvaerno5", 32, 8, None),
]
QUICK = [("Tsit5", 32, 8, None), ("Dopri8", 32, 8, None)]
REFERENCE = ("Dopri8", 32, 32, None)
REFERENCE_CHECK = ("Dopri8", 32, 16, None)


def shooting_of(solver, segments, steps, rtol):
    kw = dict(num_segments=segments, steps_per_segment=steps, solver=SOLVERS[solver]())
    if rtol is not None:
        kw.update(rtol=rtol, atol=rtol * 1e-2)
    return Shooting(**kw)


def label(setting):
    solver, segments, steps, rtol = setting
    return f"{solver} {segments}x{steps}" + ("" if rtol is None else f" rtol={rtol:g}")


def timed(f):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f())
    return out, time.perf_counter() - t0


def measure_solve(sh, repeats):
    p = RingParameters(KR, BETA0, 0.18)
    sol, cold = timed(lambda: solve_ring(p, seed="ridge", amplitude=0.05, shooting=sh, throw=False))
    out = dict(converged=sol.converged, reason=sol.reason, I_r=float(sol.I_r), cold_s=cold)
    if not sol.converged:
        return out
    p2 = p.replace(beta_n=0.181)
    warm = min(timed(lambda: solve_ring(p2, sol, throw=False))[1] for _ in range(repeats))
    out.update(warm_s=warm)
    return out


def measure_threshold(sh):
    jac = jax.jit(shooting_jacobian, static_argnums=(2,))
    guess = float(ridge_threshold(KR, BETA0, 2))  # only to centre the bracket

    def sigma_min(b):
        p = RingParameters(KR, BETA0, b)
        z = unknowns_from_nodes(circle_nodes(p, sh), state_scale(p))
        J = np.asarray(jac(z, p, sh, family_code("none")))
        return np.linalg.svd(J, compute_uv=False)[-1] if np.all(np.isfinite(J)) else np.inf

    def locate():
        return minimize_scalar(sigma_min, bounds=(guess - 5e-3, guess + 5e-3), method="bounded",
                               options=dict(xatol=1e-11)).x

    b, cold = timed(locate)
    _, warm = timed(locate)
    return dict(threshold=float(b), cold_s=cold, warm_s=warm)


def measure_fold(sh):
    p = RingParameters(KR, BETA0, BETA0)
    alg = ring.default_algorithm(sh, detect_branch_points=False, max_points=9)

    def run():
        bp = next(b for b in ring.circle_bifurcations(p, sh, (0.1, 0.3), ns=(2,), families=("ridge",)))
        return ring.follow_branch(bp, p, sh, alg)

    br, cold = timed(run)
    _, warm = timed(run)
    return dict(fold=br.folds[0] if br.folds else None, end_reason=br.end_reason, points=len(br.beta_n),
                cold_s=cold, warm_s=warm)


def measure(setting, repeats):
    sh = shooting_of(*setting)
    rec = dict(setting=label(setting), solver=setting[0], segments=setting[1], steps_per_segment=setting[2],
               rtol=setting[3])
    rec["solve"] = measure_solve(sh, repeats)
    if setting[0] == "Kvaerno5":  # fixed-step implicit stages: compiles for minutes, see README
        return rec
    rec["threshold"] = measure_threshold(sh)
    rec["fold"] = measure_fold(sh)
    return rec


def add_errors(rec, ref, closed_form):
    s = rec["solve"]
    if s["converged"]:
        s["err_I_r"] = abs(s["I_r"] - ref["solve"]["I_r"])
    if "threshold" in rec:
        t = rec["threshold"]
        t["err"] = abs(t["threshold"] - ref["threshold"]["threshold"])
        t["err_closed_form"] = abs(t["threshold"] - closed_form)
    if "fold" in rec and rec["fold"]["fold"] is not None and ref["fold"]["fold"] is not None:
        rec["fold"]["err"] = abs(rec["fold"]["fold"] - ref["fold"]["fold"])


def fmt(x, spec=".1e"):
    return "-" if x is None else format(x, spec)


def print_table(rows):
    head = (f"{'setting':28s} {'I_r err':>9s} {'cold s':>7s} {'warm s':>7s} | {'thr err':>9s} "
            f"{'cold s':>7s} {'warm s':>7s} | {'fold err':>9s} {'cold s':>7s} {'warm s':>7s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        s, t, f = r["solve"], r.get("threshold", {}), r.get("fold", {})
        err = fmt(s.get("err_I_r")) if s["converged"] else "failed"
        print(f"{r['setting']:28s} {err:>9s} {fmt(s['cold_s'], '.1f'):>7s} {fmt(s.get('warm_s'), '.2f'):>7s} | "
              f"{fmt(t.get('err')):>9s} {fmt(t.get('cold_s'), '.1f'):>7s} {fmt(t.get('warm_s'), '.2f'):>7s} | "
              f"{fmt(f.get('err')):>9s} {fmt(f.get('cold_s'), '.1f'):>7s} {fmt(f.get('warm_s'), '.1f'):>7s}")


def pareto_plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, key, err, title in ((axs[0], "solve", "err_I_r", r"solve: error in $I_r$"),
                                (axs[1], "threshold", "err", "ridge threshold"),
                                (axs[2], "fold", "err", "ridge fold")):
        for i, r in enumerate(rows):
            q = r.get(key, {})
            if q.get(err) is None or q.get("warm_s") is None:
                continue
            e = max(q[err], 1e-16)
            ax.loglog(q["warm_s"], e, "o", color=f"C{i % 10}", label=r["setting"])
            ax.annotate(r["setting"], (q["warm_s"], e), fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set(xlabel="warm wall time per call (s)", ylabel="error vs reference", title=title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="two settings only")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-slow-knobs", action="store_true",
                    help="leave out the adaptive-rtol and Kvaerno5 settings (an adaptive Tsit5 rtol=1e-6 "
                         "setting ran for over 20 min without finishing on 2 loaded cores)")
    ap.add_argument("--out", default=str(RESULTS / "speed_accuracy.json"))
    args = ap.parse_args()

    t0 = time.time()
    closed_form = float(ridge_threshold(KR, BETA0, 2))
    ref = measure(REFERENCE, args.repeats)
    check = measure(REFERENCE_CHECK, args.repeats)
    ref_error = dict(I_r=abs(ref["solve"]["I_r"] - check["solve"]["I_r"]),
                     threshold=abs(ref["threshold"]["threshold"] - check["threshold"]["threshold"]),
                     fold=abs(ref["fold"]["fold"] - check["fold"]["fold"]))
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    slow_knob = lambda s: s[3] is not None or s[0] == "Kvaerno5"  # noqa: E731
    settings = QUICK if args.quick else [s for s in SETTINGS if not (args.skip_slow_knobs and slow_knob(s))]
    for setting in settings:
        rec = measure(setting, args.repeats)
        add_errors(rec, ref, closed_form)
        rows.append(rec)
        print(f"  measured {rec['setting']} ({time.time() - t0:.0f} s)", flush=True)
        _write(out, ref, check, ref_error, closed_form, rows, t0, partial=True)  # survives an interruption
    print(f"\nreference {label(REFERENCE)}: I_r = {ref['solve']['I_r']:.12f}, threshold "
          f"{ref['threshold']['threshold']:.12f} (closed form {closed_form:.12f}), fold {ref['fold']['fold']:.12f}")
    print(f"reference's own change when its steps are halved ({label(REFERENCE_CHECK)}): "
          f"I_r {ref_error['I_r']:.1e}, threshold {ref_error['threshold']:.1e}, fold {ref_error['fold']:.1e}\n")
    print_table(rows)
    pareto_plot(rows, out.with_suffix(".png"))
    _write(out, ref, check, ref_error, closed_form, rows, t0, partial=False)
    print(f"\nwrote {out} and {out.with_suffix('.png')} ({time.time() - t0:.0f} s)")


def _write(out, ref, check, ref_error, closed_form, rows, t0, partial):
    result = dict(
        scene=dict(Kr_bar=KR, beta0=BETA0, n=2), reference=ref, reference_check=check,
        reference_error_estimate=ref_error, closed_form_threshold=closed_form, rows=rows,
        partial=partial, precision="float64 only: no float32 path is offered by the solver",
        jax=jax.__version__, device=str(jax.devices()[0]), platform=platform.platform(),
        cpu_count=os.cpu_count(), wall_s=time.time() - t0,
    )
    out.write_text(json.dumps(result, indent=2, default=float))


if __name__ == "__main__":
    main()
