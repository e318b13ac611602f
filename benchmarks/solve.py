"""Benchmark: one ring solve (sec. 7), bistrip_jax multiple shooting + Newton against
``scipy.integrate.solve_bvp`` on the same BVP, at matched accuracy, in one run.

Scene: Kr_bar = 155, beta0 = 0.535, n = 2 ridge branch; accuracy at beta_n = 0.18 (between
the ridge threshold 0.177 and the fold 0.196: a buckled solution, I_r ~ 0.05).

bistrip_jax, for each shooting configuration (segments x fixed steps, Tsit5 or Dopri8):

* compile time: first call (the seeded solve at beta_n = 0.18) minus the same call again;
* time per solve from a nearby guess: re-solves at beta_n = 0.181, 0.182, ... each from the
  previous solution, best of ``--repeats`` per step, then the median over the steps; with
  Newton (a Jacobian per step) and with the chord method (``NewtonOptions(method="chord")``:
  one Jacobian per solve); the seeded solve always uses Newton;
* error against a tight reference (Dopri8, 64 segments x 16 steps, same run) in I_r and
  in max_s |beta(s) - beta_ref(s)| (the reference is Fourier-interpolated, spectrally
  accurate for the smooth periodic beta).

scipy ``solve_bvp`` (4th-order collocation, adaptive mesh), for each ``tol``: the same Phi
(``phi_unchecked``, jit + vmap over the mesh, converted to NumPy), the analytic Jacobian
(``fun_jac``: jit + vmap of ``jax.jacfwd``), and the paper's boundary conditions
``eq:auto-bcs``: R(0) = 0, D_III(0) = e_x, D_II(0) = e_y, the 8 periodicity conditions with
beta(L) - beta(0) = mu relaxed by the unknown parameter mu, and the phase condition
beta'(0) + Omega_III(0) = 0 (18 conditions for 17 ODEs + 1 parameter).  Same seed (circle +
0.05 cos 2s ridge mode) for the first solve; the re-solves at 0.181, ... start from the
previous solution (its mesh, states and mu), like the shooting ones.  The jit compile of
Phi for NumPy is done once before timing (and reported).

Usage: ``python benchmarks/solve.py [--quick] [--repeats 3] [--out FILE]``; writes
``benchmarks/results/solve.json`` by default.
"""

import argparse
import math
import platform
import time
from pathlib import Path

from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)

import os

import jax

os.environ["BISTRIP_JAX_CACHE"] = "off"  # time real compilations (read by `import bistrip_jax`)

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_bvp  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.base_state import RingParameters, circular_state  # noqa: E402
from bistrip_jax.model import lambda_plus_nearly_circular, omega_II_from_beta  # noqa: E402
from bistrip_jax.model import state as st  # noqa: E402
from bistrip_jax.solvers import NewtonOptions, Shooting, phi_unchecked, solve_ring  # noqa: E402

HERE = Path(__file__).resolve().parent
KR, BETA0, N_MODE, AMP = 155.0, 0.535, 2, 0.05
BETA_N = 0.18
L = 2.0 * math.pi


# ------------------------------------------------------------------------- helpers


def fourier_eval(values, s):
    """Evaluate the trigonometric interpolant of `values` (uniform periodic grid of
    [0, 2 pi)) at the points `s`."""
    K = values.size
    c = np.fft.rfft(values) / K
    k = np.arange(c.size)
    w = np.full(c.size, 2.0)
    w[0] = 1.0
    if K % 2 == 0:
        w[-1] = 1.0
    return np.real(np.exp(1j * np.outer(s, k)) @ (w * c))


def timed(f):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f())
    return out, time.perf_counter() - t0


def errors(s, beta, I_r, ref):
    return {"err_I_r": abs(I_r - ref["I_r"]),
            "err_beta_max": float(np.max(np.abs(beta - fourier_eval(ref["beta"], s))))}


# ------------------------------------------------------------------- bistrip_jax


def bench_shooting(shooting, beta_ns, repeats, ref=None, method="newton"):
    p0 = RingParameters(KR, BETA0, beta_ns[0])
    seed = dict(seed="ridge", n=N_MODE, amplitude=AMP, shooting=shooting, throw=False)
    sol, t_first = timed(lambda: solve_ring(p0, **seed))
    _, t_second = timed(lambda: solve_ring(p0, **seed))
    rec = {"segments": shooting.num_segments, "steps_per_segment": shooting.steps_per_segment,
           "solver": type(shooting.solver).__name__, "resolve_method": method,
           "compile_s": t_first - t_second, "first_call_s": t_first, "seed_solve_s": t_second,
           "converged": sol.converged, "iterations_seed": int(sol.iterations),
           "I_r": float(sol.I_r), "residual": float(sol.residual_norm)}
    out = {"sol": sol, "rec": rec}
    if ref is not None:
        rec.update(errors(np.asarray(sol.s), np.asarray(sol.beta), float(sol.I_r), ref))
    prev, per_step, iters, ok = sol, [], [], sol.converged
    newton = NewtonOptions(method=method)
    if len(beta_ns) > 1:  # compile the re-solve's method outside the timing
        solve_ring(RingParameters(KR, BETA0, beta_ns[1]), sol, newton=newton, throw=False)
    for bn in beta_ns[1:]:
        p = RingParameters(KR, BETA0, bn)
        best = math.inf
        for _ in range(repeats):
            new, t = timed(lambda: solve_ring(p, prev, newton=newton, throw=False))
            best = min(best, t)
        per_step.append(best)
        iters.append(int(new.iterations))
        ok = ok and new.converged
        prev = new if new.converged else prev  # a failed re-solve is no guess for the next
    rec.update({"resolve_s_per_step": per_step,
                "resolve_s": float(np.median(per_step)) if per_step else None,
                "iterations_resolve": iters, "all_converged": bool(ok)})
    return out


# ------------------------------------------------------------------- scipy peer


def _phi_params(X, params):
    return phi_unchecked(X, params.kappa_g, params.ridge)


# jitted once for all parameter values (params is a pytree of array leaves)
_F_MESH = jax.jit(jax.vmap(_phi_params, in_axes=(1, None), out_axes=1))  # (17,m) -> (17,m)
_J_MESH = jax.jit(jax.vmap(jax.jacfwd(_phi_params), in_axes=(1, None), out_axes=2))


def _bucket(m):
    """Mesh sizes are padded to a power of two (>= 256) so that solve_bvp's changing
    meshes hit a handful of compiled shapes instead of one compile per mesh size."""
    return max(256, 1 << (int(m) - 1).bit_length())


def _padded(f, y, params):
    m = y.shape[1]
    yp = np.pad(y, ((0, 0), (0, _bucket(m) - m)), mode="edge")
    return np.asarray(f(jnp.asarray(yp), params))[..., :m]


def warm_buckets(params, sizes=(256, 512, 1024, 2048, 4096, 8192)):
    """Compile Phi and its Jacobian for the padded mesh sizes; returns the seconds spent."""
    t0 = time.perf_counter()
    for m in sizes:
        y = jnp.asarray(np.tile(np.asarray(circular_state(0.0, KR, BETA0, 0.18))[:, None], (1, m)))
        jax.block_until_ready((_F_MESH(y, params), _J_MESH(y, params)))
    return time.perf_counter() - t0


def make_scipy_problem(params):
    def fun(x, y, p):
        return _padded(_F_MESH, y, params)

    def fun_jac(x, y, p):
        return _padded(_J_MESH, y, params), np.zeros((17, 1, y.shape[1]))

    per_idx = [0, 1, 2, st.BETA, st.BETA_P, 4, 5, 8]  # eq:auto-bcs periodicity

    def bc(ya, yb, p):
        mu = p[0]
        fixed = np.concatenate([ya[st.R], ya[st.D_III] - [1.0, 0.0, 0.0],
                                ya[st.D_II] - [0.0, 1.0, 0.0]])
        per = yb[per_idx] - ya[per_idx]
        per[3] -= mu  # beta(L) - beta(0) = mu (ridge family)
        phase = ya[st.BETA_P] + ya[st.OMEGA_III]
        return np.concatenate([fixed, per, [phase]])

    Ja = np.zeros((18, 17))
    Jb = np.zeros((18, 17))
    Ja[np.arange(9), np.arange(9)] = 1.0
    for r, i in enumerate(per_idx):
        Ja[9 + r, i], Jb[9 + r, i] = -1.0, 1.0
    Ja[17, st.BETA_P] = Ja[17, st.OMEGA_III] = 1.0
    Jp = np.zeros((18, 1))
    Jp[12, 0] = -1.0

    def bc_jac(ya, yb, p):
        return Ja, Jb, Jp

    return fun, fun_jac, bc, bc_jac


def scipy_seed(params, x):
    """The same seed as solve_ring(seed='ridge'): circle + AMP cos(n s) in beta, with the
    first-order Lambda_+ (solvers.mode_guess), on the mesh x."""
    X = np.array(circular_state(x, KR, BETA0, float(params.beta_n)))
    n, a = N_MODE, AMP
    beta = BETA0 + a * np.cos(n * x)
    X[:, st.BETA] = beta
    X[:, st.BETA_P] = -a * n * np.sin(n * x)
    Om2 = omega_II_from_beta(jnp.asarray(beta), params.kappa_g)
    X[:, st.LAMBDA_P] = np.asarray(lambda_plus_nearly_circular(
        Om2, jnp.asarray(beta), jnp.asarray(-a * n**2 * np.cos(n * x)), params.kappa_g,
        params.ridge))
    return X.T


def scipy_observables(res, K=512):
    s = np.arange(K, dtype=float) * (L / K)
    Y = res.sol(s)
    return s, Y[st.BETA], float(np.sqrt(np.mean(Y[st.BETA_P] ** 2)))


def bench_scipy(tol, beta_ns, repeats, mesh0, ref, use_jac=True):
    params = RingParameters(KR, BETA0, beta_ns[0])
    fun, fun_jac, bc, bc_jac = make_scipy_problem(params)
    x = np.linspace(0.0, L, mesh0)
    y0 = scipy_seed(params, x)
    # solve_bvp changes the mesh as it goes: one warm-up solve compiles the (bucketed)
    # shapes it meets, then we time; the warm-up time is reported as its compile cost
    kw = dict(tol=tol, bc_tol=tol, max_nodes=200000,
              fun_jac=fun_jac if use_jac else None, bc_jac=bc_jac if use_jac else None)
    t0 = time.perf_counter()
    solve_bvp(fun, bc, x, y0, p=np.zeros(1), **kw)
    warm = time.perf_counter() - t0
    best, res = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = solve_bvp(fun, bc, x, y0, p=np.zeros(1), **kw)
        best = min(best, time.perf_counter() - t0)
    s, beta, I_r = scipy_observables(res)
    rec = {"tol": tol, "analytic_jacobian": use_jac, "mesh0": mesh0, "status": int(res.status),
           "converged": bool(res.success), "message": res.message, "mesh": int(res.x.size),
           "niter_seed": int(res.niter), "mu": float(res.p[0]), "warmup_s": warm,
           "seed_solve_s": best, "I_r": I_r, **errors(s, beta, I_r, ref)}
    # re-solves from the previous solution
    per_step, prev = [], res
    ok = res.success
    for bn in beta_ns[1:]:
        p = RingParameters(KR, BETA0, bn)
        fun, fun_jac, bc, bc_jac = make_scipy_problem(p)
        kw.update(fun_jac=fun_jac if use_jac else None, bc_jac=bc_jac if use_jac else None)
        best = math.inf
        try:
            for _ in range(repeats):
                t0 = time.perf_counter()
                new = solve_bvp(fun, bc, prev.x, prev.y, p=prev.p, **kw)
                best = min(best, time.perf_counter() - t0)
        except MemoryError:  # measured at tol 1e-9: SuperLU ran out of 23 GB on a re-solve
            rec.update(all_converged=False, resolve_s=None, resolve_s_per_step=per_step,
                       message=f"MemoryError in the re-solve at beta_n = {bn} (SuperLU)")
            return rec
        per_step.append(best)
        ok = ok and new.success
        prev = new
    rec.update({"resolve_s_per_step": per_step,
                "resolve_s": float(np.median(per_step)) if per_step else None,
                "all_converged": bool(ok)})
    return rec


# ------------------------------------------------------------------------ main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="one shooting configuration, two scipy tolerances, 2 re-solves")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results" / "solve.json"))
    args = ap.parse_args(argv)

    steps = 2 if args.quick else 4
    beta_ns = [round(BETA_N + 0.001 * k, 6) for k in range(steps + 1)]
    repeats = 2 if args.quick else args.repeats

    # tight reference: Dopri8 (8th order), 64 segments x 16 steps
    ref_shoot = Shooting(num_segments=64, steps_per_segment=16, solver=diffrax.Dopri8())
    ref_out = bench_shooting(ref_shoot, beta_ns[:1], 1)
    rs = ref_out["sol"]
    if not rs.converged:
        raise RuntimeError(f"reference solve failed: {rs.reason}")
    ref = {"I_r": float(rs.I_r), "beta": np.asarray(rs.beta)}

    # (segments, fixed steps per segment, diffrax solver): Dopri8 (8th order, 13 stages)
    # on 4 steps costs about as much as Tsit5 (5th order, 6 stages) on 8 and is far more
    # accurate, so solve_bvp must then be run tighter to match it
    configs = [(32, 8, "Tsit5")] if args.quick else [
        (32, 4, "Tsit5"), (32, 8, "Tsit5"), (64, 8, "Tsit5"), (32, 2, "Dopri8"), (32, 4, "Dopri8")]
    shooting_recs = []
    for M, S, name in configs:
        for method in ("newton", "chord"):
            sh = Shooting(num_segments=M, steps_per_segment=S, solver=getattr(diffrax, name)())
            out = bench_shooting(sh, beta_ns, repeats, ref, method)
            shooting_recs.append(out["rec"])

    tols = [1e-4, 1e-6] if args.quick else [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    scipy_jit_s = warm_buckets(RingParameters(KR, BETA0, BETA_N))
    scipy_recs = [bench_scipy(t, beta_ns, repeats, 257, ref) for t in tols]

    # matched accuracy: for each shooting configuration, the fastest converged scipy run
    # whose beta error is no larger
    for r in shooting_recs:
        ok = [q for q in scipy_recs if q["all_converged"] and q["err_beta_max"] <= r["err_beta_max"]]
        if not r["all_converged"]:  # a failed re-solve has no time worth comparing
            r["scipy_match"] = None
        elif ok:
            q = min(ok, key=lambda q: q["resolve_s"] or math.inf)
            r["scipy_match"] = {"tol": q["tol"], "err_beta_max": q["err_beta_max"],
                                "resolve_s": q["resolve_s"], "seed_solve_s": q["seed_solve_s"],
                                "speedup_resolve": q["resolve_s"] / r["resolve_s"],
                                "speedup_seed": q["seed_solve_s"] / r["seed_solve_s"]}
        else:
            r["scipy_match"] = None
    # and from scipy's side: for each solve_bvp run, the fastest converged bistrip_jax
    # setting at least as accurate
    for q in scipy_recs:
        ok = [r for r in shooting_recs if r["all_converged"] and r["err_beta_max"] <= q["err_beta_max"]]
        q["bistrip_match"] = None
        if q["all_converged"] and ok:
            r = min(ok, key=lambda r: r["resolve_s"])
            q["bistrip_match"] = {"setting": _setting(r),
                                  "err_beta_max": r["err_beta_max"], "resolve_s": r["resolve_s"],
                                  "speedup_resolve": q["resolve_s"] / r["resolve_s"]}

    dev = jax.devices()[0]
    rec = {
        "benchmark": "solve",
        "scene": {"Kr_bar": KR, "beta0": BETA0, "n": N_MODE, "beta_n": BETA_N,
                  "resolve_beta_n": beta_ns[1:], "seed_amplitude": AMP},
        "reference": {"solver": "Dopri8", "segments": 64, "steps_per_segment": 16,
                      "I_r": ref["I_r"], "residual": float(rs.residual_norm),
                      "compile_s": ref_out["rec"]["compile_s"]},
        "bistrip_jax": shooting_recs,
        "scipy_solve_bvp": scipy_recs,
        "scipy_jit_compile_s": scipy_jit_s,
        "quick": args.quick, "repeats": repeats,
        "jax": jax.__version__, "numpy": np.__version__,
        "scipy": __import__("scipy").__version__, "python": platform.python_version(),
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "cpu_count": __import__("os").cpu_count(),
        "dtype": str(jnp.asarray(1.0).dtype),
    }
    print(format_table(rec))
    print(f"\nwrote {write_record(args.out, rec, default=float)}")
    return rec


def _setting(r):
    return f"{r['solver']} {r['segments']}x{r['steps_per_segment']} {r['resolve_method']}"


def format_table(rec):
    lines = [
        f"Ring solve at Kr_bar={KR:g}, beta0={BETA0:g}, beta_n={BETA_N} (n=2 ridge), "
        f"{rec['device']}, {rec['dtype']}, jax {rec['jax']}, {rec['cpu_count']} cores",
        f"reference: Dopri8 64x16, I_r = {rec['reference']['I_r']:.10f} "
        f"(residual {rec['reference']['residual']:.1e})",
        "",
        f"{'method':<36s} {'err I_r':>9s} {'err beta':>9s} {'compile':>8s} {'seed':>8s} "
        f"{'re-solve':>9s} {'iters':>6s} {'conv':>5s}",
    ]
    for r in rec["bistrip_jax"]:
        name = f"bistrip_jax {_setting(r)}"
        lines.append(
            f"{name:<36s} {r['err_I_r']:9.1e} {r['err_beta_max']:9.1e} {r['compile_s']:7.1f}s "
            f"{r['seed_solve_s']:7.3f}s {r['resolve_s']:8.3f}s "
            f"{str(r['iterations_seed']) + '/' + str(max(r['iterations_resolve'] or [0])):>6s} "
            f"{'yes' if r['all_converged'] else 'NO':>5s}")
    for q in rec["scipy_solve_bvp"]:
        name = f"solve_bvp tol={q['tol']:.0e} mesh={q['mesh']}"
        lines.append(
            f"{name:<36s} {q['err_I_r']:9.1e} {q['err_beta_max']:9.1e} {q['warmup_s']:7.1f}s "
            f"{q['seed_solve_s']:7.3f}s {(q['resolve_s'] or math.nan):8.3f}s {q['niter_seed']:6d} "
            f"{'yes' if q['all_converged'] else 'NO':>5s}")
    lines += ["", "(compile: bistrip_jax first call minus second; solve_bvp column: its "
              "first (warm-up) solve, after jit of Phi/Jacobian for meshes 256..8192 took "
              f"{rec['scipy_jit_compile_s']:.1f}s)",
              "times: seed = solve from circle + 0.05 cos 2s at beta_n=0.18; re-solve = "
              "median over beta_n=0.181.. of best-of-repeats, from the previous solution",
              "matched accuracy (fastest solve_bvp with err beta "
              "<= the shooting one):"]
    for r in rec["bistrip_jax"]:
        m = r["scipy_match"]
        name = f"  {_setting(r)}"
        if m is None:
            lines.append(f"{name}: " + ("no solve_bvp run reached its accuracy" if r["all_converged"]
                                        else "a re-solve failed: not compared"))
        else:
            lines.append(f"{name}: solve_bvp tol={m['tol']:.0e}: re-solve "
                         f"{m['resolve_s']:.3f}s vs {r['resolve_s']:.3f}s -> "
                         f"{m['speedup_resolve']:.1f}x; seeded solve {m['speedup_seed']:.1f}x")
    lines.append("from solve_bvp's side (fastest converged bistrip_jax setting at least as accurate):")
    for q in rec["scipy_solve_bvp"]:
        m = q.get("bistrip_match")
        name = f"  solve_bvp tol={q['tol']:.0e} (err beta {q['err_beta_max']:.1e}, re-solve {(q['resolve_s'] or math.nan):.3f}s)"
        lines.append(f"{name}: " + ("none" if m is None else
                     f"{m['setting']} ({m['err_beta_max']:.1e}) {m['resolve_s']:.3f}s -> {m['speedup_resolve']:.1f}x"))
    return "\n".join(lines)


if __name__ == "__main__":
    main()
