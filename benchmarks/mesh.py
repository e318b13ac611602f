"""The end of the default scene's ridge branch n = 2 under mesh refinement, uniform and
adaptive (``docs/numerics.md``, *An adaptive mesh*): for each discretisation
(segments x Dopri8 steps per segment, refined x4 past MU_REFINE as `bistrip diagram`
does) the branch from its branch point to its end, with the end's `beta_n`, `beta_min`
and reason, the fold, the largest `|mu|`, the points and the time.

Usage: ``python benchmarks/mesh.py [--configs uniform:32:8 adaptive:32:8 ...]
[--out benchmarks/results/mesh.json]``.
"""

import argparse
import json
import time
from pathlib import Path

import diffrax
import jax.numpy as jnp
import numpy as np

from _provenance import provenance
from bistrip_jax import (MeshAdaptation, RingParameters, Shooting, circle_bifurcations, default_algorithm,
                         follow_branch, solve_ring)
from bistrip_jax.base_state._params import RING_LENGTH
from bistrip_jax.model import state as st
from bistrip_jax.solvers import NewtonOptions
from bistrip_jax.solvers._mesh import states_at
from bistrip_jax.solvers._solve import BETA_EDGE

PARAMS = RingParameters(155.0, 0.535, 0.0)
#: the fixed beta_n near the end of the branch at which the meshes' solutions are compared
BETA_N_REF = -0.10


def run(mesh: str, segments: int, steps: int, max_points: int = 200) -> dict:
    sh = Shooting(num_segments=segments, steps_per_segment=steps, solver=diffrax.Dopri8())
    fine = Shooting(num_segments=segments, steps_per_segment=steps, solver=diffrax.Dopri8(), pieces=4)
    t = time.time()
    bp = [b for b in circle_bifurcations(PARAMS, sh, (0.0, 0.5), ns=(2,), families=("ridge",))][0]
    alg = default_algorithm(sh, detection=dict(branch_points=False), max_points=max_points)
    br = follow_branch(bp, PARAMS, sh, alg, refine=fine, beta_n_bounds=(-0.2, 1.5),
                       mesh=MeshAdaptation() if mesh == "adaptive" else None)
    seconds = time.time() - t
    # where beta_min crosses BETA_EDGE: log(beta_min) linear in beta_n between the last two points
    lb = np.log(br.beta_min[-2:])
    edge = float(np.interp(np.log(BETA_EDGE), lb[::-1], br.beta_n[-2:][::-1])) if lb[-1] < np.log(BETA_EDGE) else None
    # the solution at a fixed beta_n near the end, Newton from the branch's nearest point on its mesh
    ref = {}
    if br.beta_n[-1] < BETA_N_REF:
        after = np.flatnonzero(np.arange(len(br.beta_n)) > np.argmax(br.beta_n))
        k = int(after[np.argmin(np.abs(br.beta_n[after] - BETA_N_REF))])
        pk = PARAMS.replace(beta_n=BETA_N_REF)
        shk = br.shooting_of(k, sh, fine)
        sol = solve_ring(pk, shk.unpack(br.u[k], pk).nodes, family="ridge", shooting=shk, points_per_segment=16,
                         throw=False, newton=NewtonOptions(rtol=1e-11, atol=1e-11, residual_tol=1e-10))
        # beta at s = 0 (the maximum, a node on every mesh) and s = L/4 (the minimum, by the
        # symmetry of the n = 2 ridge mode): values at fixed s, not on a mesh-dependent grid
        b0, b4 = np.asarray(states_at(shk, sol.nodes, pk, jnp.asarray([0.0, RING_LENGTH / 4])))[:, st.BETA]
        ref = dict(from_beta_n=float(br.beta_n[k]), converged=bool(sol.converged), beta_at_0=float(b0),
                   beta_at_quarter=float(b4), residual_norm=float(sol.residual_norm), I_r=float(sol.I_r), beta_min=float(sol.beta_min), mu=float(sol.mu))
    return dict(mesh=mesh, segments=segments, steps_per_segment=steps, refine_pieces=4,
                points=int(len(br.beta_n)), beta_n_end=float(br.beta_n[-1]), beta_min_end=float(br.beta_min[-1]),
                beta_n_at_edge=edge, at_beta_n_ref=dict(beta_n=BETA_N_REF, **ref),
                fold=[float(f) for f in br.folds], max_abs_mu=float(np.max(np.abs(br.mu))),
                end_reason=br.end_reason, seconds=seconds,
                points_beta_n=[float(x) for x in br.beta_n], points_I_r=[float(x) for x in br.I_r],
                points_beta_min=[float(x) for x in br.beta_min], points_mu=[float(x) for x in br.mu])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=["uniform:32:8", "adaptive:32:8", "adaptive:64:8"])
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "mesh.json"))
    a = ap.parse_args()
    rows = []
    for c in a.configs:
        mesh, segments, steps = c.split(":")
        rows.append(run(mesh, int(segments), int(steps)))
        r = rows[-1]
        print(f"{mesh:8s} {segments:>3s} x {steps:>2s}: {r['points']:3d} points, end beta_n = {r['beta_n_end']:.6f}, "
              f"beta_min = {r['beta_min_end']:.3g}, at the edge {r['beta_n_at_edge']}, at {BETA_N_REF}: "
              f"{r['at_beta_n_ref']}, max |mu| = {r['max_abs_mu']:.1e}, {r['seconds']:.0f} s; "
              f"{r['end_reason']}", flush=True)
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(dict(provenance(), rows=rows), indent=1))


if __name__ == "__main__":
    main()
