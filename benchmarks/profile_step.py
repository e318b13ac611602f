"""Benchmark: the anatomy of one continuation step of the default diagram, warm and cold.

Scene: the default ring (``Kr_bar = 155``, ``beta0 = 0.535``) on the diagram's
discretisations (``scenes.ring_diagram.diagram_shootings()``: Dopri8 32 x 8, refined to
4 pieces of 8 steps), the ridge family's unknowns at ``beta_n = 0.18``. Measured:

- the pieces of a step, each its own jitted program (best of 10 calls): the shooting
  residual and its Jacobian (the variational equations), coarse and refined;
- one compiled step (``continuation._step._step``, the chord corrector) from a point
  continued with ``ds = 0.02``: its wall time and chord iterations;
- the step's program (persistent cache off): trace and lowering time, XLA compile time,
  the number of ``while`` loops and of ``diffeqsolve`` copies in its StableHLO;
- every step of the centerline branch (``follow_branch`` as the diagram calls it, second
  call, warm): wall time, step size asked and used, chord / Newton iterations; the steps
  whose chord failed (``ds`` used below ``ds`` asked) counted apart.

Usage: ``python benchmarks/profile_step.py``; prints tables, writes
``benchmarks/results/profile_step.json``.
"""

import os

os.environ.setdefault("BISTRIP_JAX_CACHE", "off")  # the compile time is measured: no persistent cache

import re  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)
from _timing import best_time  # noqa: E402

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.base_state import RingParameters  # noqa: E402
from bistrip_jax.continuation import _step  # noqa: E402
from bistrip_jax.continuation._pseudo_arclength import _prepare  # noqa: E402
from bistrip_jax.scenes import _ring as ring  # noqa: E402
from bistrip_jax.scenes._ring_diagram import diagram_shootings  # noqa: E402
from bistrip_jax.solvers import solve_ring  # noqa: E402

HERE = Path(__file__).resolve().parent
SCENE = RingParameters(155.0, 0.535, 0.18)


def best_ms(f, *args):
    return 1e3 * best_time(f, args, 10)


def pieces():
    out = {}
    for name, sh in zip(("coarse", "refined"), diagram_shootings()):
        sol = solve_ring(SCENE, seed="ridge", n=2, amplitude=0.05, shooting=sh)
        problem = ring.ring_problem(SCENE, sh, "ridge")
        x = jnp.concatenate([sol.z, jnp.array([SCENE.beta_n])])
        out[name] = dict(unknowns=int(x.shape[0]), steps_per_segment=sh.steps_total,
                         residual_ms=best_ms(jax.jit(lambda y: problem.F(y)), x),
                         jacobian_ms=best_ms(jax.jit(lambda y: problem.residual_and_jacobian(y)), x))
    return out


def one_step():
    sh = diagram_shootings()[0]
    sol = solve_ring(SCENE, seed="ridge", n=2, amplitude=0.05, shooting=sh)
    problem = ring.ring_problem(SCENE, sh, "ridge")
    alg = ring.default_algorithm(sh, detection=dict(branch_points=False))
    x0, t_ref, normal, bounds = _prepare(problem, sol.z, SCENE.beta_n, alg, 1, (-0.2, 1.5), None)
    ds = jnp.asarray(0.02)
    start = _step.step(problem, alg, x0, t_ref, ds, bounds, jnp.array(True), normal)
    args = (problem, alg, start.x, start.t, ds, bounds, jnp.array(False), normal, start.J)
    pt = _step.step(*args)
    wall = best_ms(lambda: _step.step(*args))

    f = eqx.filter_jit(_step._step)
    t = time.perf_counter()
    lowered = f.lower(*args)
    lower_s = time.perf_counter() - t
    text = lowered.as_text()
    t = time.perf_counter()
    lowered.compile()
    compile_s = time.perf_counter() - t
    funcs = re.findall(r"func\.func (?:private |public )?@([A-Za-z0-9_]+)", text)
    copies = lambda name: sum(1 for g in funcs if re.fullmatch(name + r"(_\d+)?", g))  # noqa: E731
    return dict(step_ms=wall, chord_iterations=int(pt.newton_steps), trace_and_lower_s=lower_s, compile_s=compile_s,
                while_loops=text.count("stablehlo.while"), diffeqsolve_copies=copies("diffeqsolve"),
                residual_integrations=copies("_ends"), jacobian_integrations=copies("_ends_and_jacobians"),
                stablehlo_lines=text.count("\n"))


def centerline_steps():
    params = RingParameters(155.0, 0.535, 0.535)
    sh, fine = diagram_shootings()
    bp = next(b for b in ring.circle_bifurcations(params, sh, (-0.2, 1.5), ns=(2,)) if b.family == "centerline")
    alg = ring.default_algorithm(sh, detection=dict(branch_points=False), max_points=80)
    compiled, log = _step._step_compiled, []

    def timed(*a):
        t = time.perf_counter()
        r = compiled(*a)
        jax.block_until_ready(r.x)
        log.append(dict(wall_s=time.perf_counter() - t, ds=float(a[4]), ds_used=float(r.ds_used),
                        iterations=int(r.newton_steps), start=bool(a[6])))
        return r

    _step._step_compiled = timed
    try:
        ring.follow_branch(bp, params, sh, alg, refine=fine)  # loads / compiles
        log.clear()
        t = time.perf_counter()
        br = ring.follow_branch(bp, params, sh, alg, refine=fine)
        total = time.perf_counter() - t
    finally:
        _step._step_compiled = compiled
    arc = [s for s in log if not s["start"]]
    failed = [s for s in arc if s["ds_used"] < s["ds"]]
    return dict(points=len(br.beta_n), follow_branch_s=total, steps=len(log), step_wall_s=sum(s["wall_s"] for s in log),
                mean_iterations=float(np.mean([s["iterations"] for s in arc])),
                chord_failed_steps=len(failed), chord_failed_wall_s=sum(s["wall_s"] for s in failed), log=log)


def main():
    rec = dict(benchmark="profile_step", scene=dict(Kr_bar=155.0, beta0=0.535, beta_n=float(SCENE.beta_n)), pieces=pieces())
    print("| discretisation | unknowns | residual | residual and Jacobian |\n|---|---|---|---|")
    for name, p in rec["pieces"].items():
        print(f"| {name} (Dopri8 32 x {p['steps_per_segment']}) | {p['unknowns']} | {p['residual_ms']:.2f} ms "
              f"| {p['jacobian_ms']:.1f} ms |")
    rec["step"] = s = one_step()
    print(f"\none coarse step: {s['step_ms']:.1f} ms, {s['chord_iterations']} chord iterations; its program: "
          f"trace + lowering {s['trace_and_lower_s']:.1f} s, compile {s['compile_s']:.1f} s, {s['while_loops']} while "
          f"loops, {s['diffeqsolve_copies']} diffeqsolve copies ({s['residual_integrations']} residual, "
          f"{s['jacobian_integrations']} variational integrations)")
    rec["centerline"] = c = centerline_steps()
    print(f"\ncenterline branch (warm): {c['points']} points in {c['follow_branch_s']:.2f} s, {c['steps']} steps "
          f"{c['step_wall_s']:.2f} s, {c['mean_iterations']:.1f} corrector iterations a step; chord failed (step "
          f"halved) on {c['chord_failed_steps']} steps, {c['chord_failed_wall_s']:.2f} s")
    rec["load_average"] = list(os.getloadavg())
    print(f"load average {rec['load_average']}")
    print("wrote", write_record(HERE / "results" / "profile_step.json", rec))


if __name__ == "__main__":
    main()
