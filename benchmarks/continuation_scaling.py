"""Benchmark: the continuation against the segment count M, on the dense route
(``continuation.DenseJacobian``: LU of the dense bordered Jacobian) and the structured
one (``continuation.BlockJacobian``: the structured QR), M = 16 ... 4096.

Scene: the default ring (``Kr_bar = 155``, ``beta0 = 0.535``), the circle's branch in
``beta_n`` from ``beta_n = 0.3`` (a regular point: no threshold within the steps), ridge
family, Tsit5 with 8 fixed steps a segment on M segments (more than the scene needs: the
cost of the step, not of the physics, is measured). Per route and M: ``continue_branch``
with ``optimistix.Newton`` as the corrector (one Jacobian per iteration), ``--points``
points, timed on the second call of the same compiled step (the first one compiles), and
the compiled step's memory (XLA's memory analysis: arguments, outputs and temporaries).
Check: the two routes' points agree (max difference of the unknowns).

Usage: ``python benchmarks/continuation_scaling.py [--segments M ...] [--dense-max 256] [--points 4]``;
writes ``benchmarks/results/continuation_scaling.json``.
"""

import argparse
import time
from pathlib import Path

from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.base_state import RingParameters  # noqa: E402
from bistrip_jax.continuation import NewtonCorrector, continue_branch  # noqa: E402
from bistrip_jax.continuation._step import _step, no_jacobian  # noqa: E402
from bistrip_jax.scenes import _ring as ring  # noqa: E402
from bistrip_jax.solvers import Shooting  # noqa: E402
from bistrip_jax.solvers.shooting import circle_unknowns  # noqa: E402

HERE = Path(__file__).resolve().parent


def run(M, route, points):
    sh = Shooting(num_segments=M, steps_per_segment=8)
    p = RingParameters(155.0, 0.535, 0.3)
    problem = ring.ring_problem(p, sh, "ridge", linear_solver=route)
    alg = ring.default_algorithm(sh, max_points=points, corrector=NewtonCorrector(),
                                 steps=dict(ds=0.01, ds_max=0.01), detection=dict(branch_points=False))
    z, _ = circle_unknowns(p, sh)
    go = lambda: continue_branch(problem, z, p.beta_n, alg, p_bounds=(0.25, 0.45))
    t0 = time.perf_counter()
    go()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    br = go()
    warm = time.perf_counter() - t0
    x = jnp.concatenate([z, jnp.asarray(p.beta_n)[None]])
    e = jnp.zeros_like(x).at[-1].set(1.0)
    args = (problem, alg, x, e, jnp.asarray(0.01), jnp.asarray([0.25, 0.45]), jnp.array(False), e,
            no_jacobian(problem, x))
    dyn, static = eqx.partition(args, eqx.is_array)
    mem = jax.jit(lambda d: _step(*eqx.combine(d, static))).lower(dyn).compile().memory_analysis()
    peak = (mem.argument_size_in_bytes + mem.output_size_in_bytes + mem.temp_size_in_bytes) / 1e6
    return br, dict(segments=M, unknowns=sh.num_unknowns, route=route, points=int(br.num_points),
                    newton_steps=int(np.sum(br.newton_steps)), first_call_s=first, warm_s=warm,
                    warm_per_point_s=warm / max(int(br.num_points), 1), step_peak_MB=peak)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[16, 64, 256, 1024, 4096])
    ap.add_argument("--dense-max", type=int, default=256)
    ap.add_argument("--points", type=int, default=4)
    a = ap.parse_args()
    rows, agree = [], {}
    print("| M | unknowns | route | points | Newton steps | warm s | s / point | step peak MB | first call s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for M in a.segments:
        branches = {}
        for route in ("dense", "block"):
            if route == "dense" and M > a.dense_max:
                continue
            br, row = run(M, route, a.points)
            branches[route] = br
            rows.append(row)
            print(f"| {M} | {row['unknowns']} | {route} | {row['points']} | {row['newton_steps']} | {row['warm_s']:.3f} | "
                  f"{row['warm_per_point_s']:.4f} | {row['step_peak_MB']:.1f} | {row['first_call_s']:.1f} |", flush=True)
        if len(branches) == 2 and branches["dense"].num_points == branches["block"].num_points:
            agree[M] = float(np.max(np.abs(np.asarray(branches["dense"].u) - np.asarray(branches["block"].u))))
            print(f"  M = {M}: max |u_dense - u_block| = {agree[M]:.1e}", flush=True)
    write_record(HERE / "results" / "continuation_scaling.json",
                 dict(benchmark="continuation_scaling", rows=rows, dense_minus_block=agree))


if __name__ == "__main__":
    main()
