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
Each setting runs in a subprocess under a wall-clock cap (``--cap``, seconds): a part
(solve, threshold, fold) that has not finished when the cap runs out is recorded as "did not
finish in N s" and the run goes on.  The load average of the (shared) machine is recorded
with each row.

Precision: the solver runs in float64 only (the package checks it).  Instead of a float32
row, ``float32`` measures the shooting residual evaluated in float32 (a subprocess with
``jax_enable_x64`` off) at a float64-converged solution of the default scene: its floor
against Newton's ``residual_tol`` and the error in ``I_r`` it implies (the Newton correction
``-J^{-1} F32`` pushed through ``dI_r/dz``, and ``I_r`` itself evaluated in float32).

Usage: ``python benchmarks/speed_accuracy.py [--quick] [--repeats 3] [--cap 900]
[--only adaptive,kvaerno5,float32]``; prints a table, writes
``benchmarks/results/speed_accuracy.json`` (after each setting) and a Pareto plot
``benchmarks/results/speed_accuracy.png``.  ``--only`` measures the named groups
(``fixed``, ``adaptive``, ``kvaerno5``, ``float32``) and merges them into the existing JSON,
reusing its reference.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _provenance import provenance  # noqa: E402  (benchmarks/ is on sys.path)

import jax

os.environ["BISTRIP_JAX_CACHE"] = "off"  # time real compilations (read by `import bistrip_jax`)

import diffrax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import minimize_scalar  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.analysis import ridge_threshold  # noqa: E402
from bistrip_jax.base_state import RingParameters  # noqa: E402
from bistrip_jax.scenes import _ring as ring  # noqa: E402
from bistrip_jax.solvers import Shooting, shooting_jacobian, solve_ring  # noqa: E402
from bistrip_jax.solvers import _postprocess as postprocess  # noqa: E402
from bistrip_jax.solvers.shooting import circle_nodes, family_code, shooting_residual  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
KR, BETA0 = 155.0, 0.535
SOLVERS = {"Tsit5": diffrax.Tsit5, "Dopri8": diffrax.Dopri8, "Kvaerno5": diffrax.Kvaerno5}

#: (solver, segments, steps per segment (the first step h/steps when adaptive), rtol or None)
FIXED = [
    ("Tsit5", 32, 4, None), ("Tsit5", 32, 8, None), ("Tsit5", 32, 16, None),
    ("Tsit5", 32, 64, None), ("Tsit5", 64, 8, None), ("Dopri8", 32, 2, None), ("Dopri8", 32, 8, None),
]
ADAPTIVE = [("Tsit5", 32, 8, 1e-6), ("Tsit5", 32, 8, 1e-9)]
#: Kvaerno5 on 8 fixed steps: the stage root find (VeryChord) reports divergence on the first
#: step of every segment (measured, any stage tolerance 1e-12 .. 1e-8); on 64 it converges
KVAERNO5 = [("Kvaerno5", 32, 64, None), ("Kvaerno5", 32, 8, 1e-6), ("Kvaerno5", 32, 8, None)]
GROUPS = dict(fixed=FIXED, adaptive=ADAPTIVE, kvaerno5=KVAERNO5)
SETTINGS = FIXED + ADAPTIVE + KVAERNO5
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
        z = sh.pack(circle_nodes(p, sh), p)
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
    # 14 points: with the chord corrector's steps the default scene's fold lies between
    # points 10 and 11 (9 points end before it)
    alg = ring.default_algorithm(sh, detection=dict(branch_points=False), max_points=14)

    def run():
        bp = next(b for b in ring.circle_bifurcations(p, sh, (0.1, 0.3), ns=(2,), families=("ridge",)))
        return ring.follow_branch(bp, p, sh, alg)

    br, cold = timed(run)
    _, warm = timed(run)
    return dict(fold=br.folds[0] if br.folds else None, end_reason=br.end_reason, points=len(br.beta_n),
                cold_s=cold, warm_s=warm)


def base_record(setting):
    return dict(setting=label(setting), solver=setting[0], segments=setting[1], steps_per_segment=setting[2],
                rtol=setting[3])


def measure(setting, repeats, partial_out=None):
    """All three parts in this process; with `partial_out`, the record is written there
    after each part (what a capped run keeps)."""
    sh = shooting_of(*setting)
    rec = base_record(setting)
    for part, f in (("solve", lambda: measure_solve(sh, repeats)), ("threshold", lambda: measure_threshold(sh)),
                    ("fold", lambda: measure_fold(sh))):
        rec[part] = f()
        if partial_out is not None:
            Path(partial_out).write_text(json.dumps(rec, default=float))
    return rec


def measure_capped(setting, repeats, cap):
    """:func:`measure` in a fresh subprocess (real cold times) killed after `cap` seconds;
    the parts it did not finish are recorded as such."""
    rec = base_record(setting)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rec.json"
        cmd = [sys.executable, __file__, "--worker", json.dumps(setting), "--worker-out", str(path),
               "--repeats", str(repeats)]
        failure = None
        try:
            proc = subprocess.run(cmd, timeout=cap, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if proc.returncode != 0:
                lines = proc.stderr.strip().splitlines() or [""]
                # the exception's own line, not only the last one (equinox appends advice)
                errors = [ln for ln in lines if "Error" in ln and not ln.startswith(" ")]
                failure = f"worker exited with {proc.returncode}: " + (errors[-1] if errors else lines[-1])
        except subprocess.TimeoutExpired:
            failure = f"did not finish in {cap:.0f} s"
        if path.exists():
            rec.update(json.loads(path.read_text()))
    for part in ("solve", "threshold", "fold"):
        if part not in rec:
            rec[part] = dict(did_not_finish=failure, reason=failure)
            if part == "solve":
                rec[part].update(converged=False, I_r=None, cold_s=None)
    rec["subprocess_wall_s"] = time.perf_counter() - t0
    rec["load_avg_1min"] = [load0[0], os.getloadavg()[0]]  # at start and end of the row
    rec["measured_at"] = time.strftime("%Y-%m-%d %H:%M:%S")
    return rec


def add_errors(rec, ref, closed_form):
    s = rec["solve"]
    if s["converged"]:
        s["err_I_r"] = abs(s["I_r"] - ref["solve"]["I_r"])
    t = rec.get("threshold", {})
    if t.get("threshold") is not None:
        t["err"] = abs(t["threshold"] - ref["threshold"]["threshold"])
        t["err_closed_form"] = abs(t["threshold"] - closed_form)
    if rec.get("fold", {}).get("fold") is not None and ref["fold"]["fold"] is not None:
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
        err = fmt(s.get("err_I_r")) if s["converged"] else ("dnf" if s.get("did_not_finish") else "failed")
        print(f"{r['setting']:28s} {err:>9s} {fmt(s['cold_s'], '.1f'):>7s} {fmt(s.get('warm_s'), '.2f'):>7s} | "
              f"{fmt(t.get('err')):>9s} {fmt(t.get('cold_s'), '.1f'):>7s} {fmt(t.get('warm_s'), '.2f'):>7s} | "
              f"{fmt(f.get('err')):>9s} {fmt(f.get('cold_s'), '.1f'):>7s} {fmt(f.get('warm_s'), '.1f'):>7s}")


def pareto_plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, key, err, title in ((axs[0], "solve", "err_I_r", r"solve: error in $I_r$"),
                                (axs[1], "threshold", "err", "ridge threshold"),
                                (axs[2], "fold", "err", "ridge fold")):
        for i, r in enumerate(rows):
            q = r.get(key, {})
            if q.get(err) is None or q.get("warm_s") is None:
                continue
            e = max(q[err], 1e-16)
            marker = "s" if r.get("rtol") is not None else "o"  # squares: adaptive steps
            ax.loglog(q["warm_s"], e, marker, color=f"C{i % 10}", label=r["setting"])
            ax.annotate(r["setting"], (q["warm_s"], e), fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set(xlabel="warm wall time per call (s)", ylabel="error vs reference", title=title)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    fig.suptitle("circles: fixed steps, squares: adaptive rtol (machine load of each row: in the JSON)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def measure_float32(out_dir):
    """Floor of the shooting residual evaluated in float32 at a float64-converged solution
    (Tsit5 32 x 8, beta_n = 0.18), and the `I_r` error it implies."""
    sh = Shooting(num_segments=32, steps_per_segment=8)
    p = RingParameters(KR, BETA0, 0.18)
    sol = solve_ring(p, seed="ridge", amplitude=0.05, shooting=sh)
    z = np.asarray(sol.z)
    F64 = np.asarray(shooting_residual(sol.z, p, sh, "ridge"))
    path_in, path_out = Path(out_dir) / "z.npy", Path(out_dir) / "f32.json"
    np.save(path_in, z)
    subprocess.run([sys.executable, __file__, "--float32-worker", str(path_in), "--worker-out", str(path_out)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900)
    r = json.loads(path_out.read_text())
    F32 = np.asarray(r.pop("F"))
    J = np.asarray(shooting_jacobian(sol.z, p, sh, "ridge"))
    dz = -np.linalg.solve(J, F32)  # the Newton correction a float32 residual asks for

    def I_r_of(zz):
        nodes = sh.unpack(zz, p).nodes
        return postprocess.indicators(postprocess.dense_states(sh, nodes, p, 8)[1])[0]

    _, dI = jax.jvp(I_r_of, (sol.z,), (jax.numpy.asarray(dz),))
    return dict(
        setting="Tsit5 32x8, ridge solution at beta_n = 0.18 (converged in float64)",
        residual_max_float64=float(np.max(np.abs(F64))), residual_max_float32=float(np.max(np.abs(F32))),
        residual_tol=1e-8, float32_eps=float(np.finfo(np.float32).eps), jacobian_cond=float(np.linalg.cond(J)),
        newton_correction_max=float(np.max(np.abs(dz))), I_r=float(sol.I_r), I_r_error_from_residual_floor=abs(float(dI)),
        **r,
    )


def float32_worker(path_in, path_out):
    """Evaluate the residual and `I_r` in float32 (x64 off after the package switched it on)."""
    jax.config.update("jax_enable_x64", False)
    import jax.numpy as jnp

    sh = Shooting(num_segments=32, steps_per_segment=8)
    p = RingParameters(KR, BETA0, 0.18)
    z = jnp.asarray(np.load(path_in).astype(np.float32))
    F = shooting_residual(z, p, sh, "ridge")
    nodes = sh.unpack(z, p).nodes
    I_r = postprocess.indicators(postprocess.dense_states(sh, nodes, p, 8)[1])[0]
    Path(path_out).write_text(json.dumps(dict(F=np.asarray(F, dtype=np.float64).tolist(), dtype=str(F.dtype),
                                              I_r_float32=float(I_r))))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="two settings only")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cap", type=float, default=900.0, help="wall-clock cap per setting (s)")
    ap.add_argument("--only", default=None,
                    help="comma-separated groups among " + ", ".join([*GROUPS, "float32"]) +
                         ": measure only these and merge them into the existing JSON (its reference is reused)")
    ap.add_argument("--skip-slow-knobs", action="store_true", help="leave out the adaptive-rtol and Kvaerno5 settings")
    ap.add_argument("--out", default=str(RESULTS / "speed_accuracy.json"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--worker-out", help=argparse.SUPPRESS)
    ap.add_argument("--float32-worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        measure(tuple(json.loads(args.worker)), args.repeats, partial_out=args.worker_out)
        return
    if args.float32_worker:
        float32_worker(args.float32_worker, args.worker_out)
        return

    t0 = time.time()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    closed_form = float(ridge_threshold(KR, BETA0, 2))
    if args.only:
        groups = args.only.split(",")
        unknown = set(groups) - {*GROUPS, "float32"}
        if unknown:
            raise SystemExit(f"--only: unknown groups {sorted(unknown)}; choose among {[*GROUPS, 'float32']}")
        old = json.loads(out.read_text())
        ref, check, ref_error, rows = old["reference"], old["reference_check"], old["reference_error_estimate"], old["rows"]
        extra = {k: old[k] for k in ("float32", "updates") if k in old}
        settings = [s for g in groups if g in GROUPS for s in GROUPS[g]]
        t_first = old.get("wall_s", 0.0)
    else:
        groups, extra, rows, t_first = [*GROUPS, "float32"], {}, [], None
        ref = measure(REFERENCE, args.repeats)
        check = measure(REFERENCE_CHECK, args.repeats)
        ref_error = dict(I_r=abs(ref["solve"]["I_r"] - check["solve"]["I_r"]),
                         threshold=abs(ref["threshold"]["threshold"] - check["threshold"]["threshold"]),
                         fold=abs(ref["fold"]["fold"] - check["fold"]["fold"]))
        slow_knob = lambda s: s[3] is not None or s[0] == "Kvaerno5"  # noqa: E731
        settings = QUICK if args.quick else [s for s in SETTINGS if not (args.skip_slow_knobs and slow_knob(s))]
        if args.quick or args.skip_slow_knobs:
            groups = []
    extra.setdefault("updates", []).append(dict(groups=groups, started=time.strftime("%Y-%m-%d %H:%M:%S"),
                                                load_avg=list(os.getloadavg()), cap_s=args.cap))
    save = lambda partial: _write(out, ref, check, ref_error, closed_form, rows, t0, partial, extra, t_first)  # noqa: E731
    for setting in settings:
        rec = measure_capped(setting, args.repeats, args.cap)
        add_errors(rec, ref, closed_form)
        rows[:] = [r for r in rows if r["setting"] != rec["setting"]] + [rec]
        print(f"  measured {rec['setting']} ({time.time() - t0:.0f} s)", flush=True)
        save(True)  # survives an interruption
    if "float32" in groups:
        with tempfile.TemporaryDirectory() as d:
            extra["float32"] = measure_float32(d)
        print("  float32:", extra["float32"], flush=True)
    print(f"\nreference {label(REFERENCE)}: I_r = {ref['solve']['I_r']:.12f}, threshold "
          f"{ref['threshold']['threshold']:.12f} (closed form {closed_form:.12f}), fold {ref['fold']['fold']:.12f}")
    print(f"reference's own change when its steps are halved ({label(REFERENCE_CHECK)}): "
          f"I_r {ref_error['I_r']:.1e}, threshold {ref_error['threshold']:.1e}, fold {ref_error['fold']:.1e}\n")
    print_table(rows)
    pareto_plot(rows, out.with_suffix(".png"))
    save(False)
    print(f"\nwrote {out} and {out.with_suffix('.png')} ({time.time() - t0:.0f} s)")


def _write(out, ref, check, ref_error, closed_form, rows, t0, partial, extra, t_first=None):
    result = dict(
        scene=dict(Kr_bar=KR, beta0=BETA0, n=2), reference=ref, reference_check=check,
        reference_error_estimate=ref_error, closed_form_threshold=closed_form, rows=rows,
        partial=partial, precision="float64 only (the solver checks it); see 'float32' for the residual floor "
                                    "float32 would put on Newton",
        jax=jax.__version__, device=str(jax.devices()[0]), platform=platform.platform(),
        cpu_count=os.cpu_count(), wall_s=(time.time() - t0) if t_first is None else t_first, **extra,
    )
    result.update(provenance())
    out.write_text(json.dumps(result, indent=2, default=float))


if __name__ == "__main__":
    main()
