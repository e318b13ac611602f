"""Benchmark: one linear solve with the shooting Jacobian (sec. 7), the structured QR of
``bistrip_jax.solvers._block_linear`` against the dense LU, for M = 16 ... 4096 segments.

Scene: ``beta0 = 0.535``, ``beta_n = 0.3``, the circle plus 0.05 times the n = 2 ridge mode,
ridge family, at the stiffness whose default segment count is M
(``Kr_bar = (2.5 M / 2 pi)^2 / 2``, segments of ~2.5/sqrt(Kr_bar)/sqrt(2)), Tsit5 with 8
fixed steps a segment. Both routes start from the residual's linearisation
(``jax.linearize``: the segment Jacobians integrated once, shared, timed on their own as
"integration"):

* dense: the matrix from ``N`` products (``vmap`` over the identity), then LU
  (``jnp.linalg.solve``);
* block: the blocks from ``2*17 + 9`` products and 9 transposed ones
  (``blocks_from_linear_map``), the structured QR (``factorise``) and the solve.

Each: best of ``--repeats`` of the jitted call after a warm-up call; memory as XLA's
compiled memory analysis (arguments + outputs + temporaries of the compiled program: the
peak it allocates) and the bytes of what each route keeps for further solves (the dense
matrix and its LU, or ``BlockFactorisation.nbytes``). Accuracy: max |x_block - x_dense| /
max |x_dense|, the block solution's residual, and the error of single-shooting condensation
(``condensed_solve``: products of transition matrices) against the block solve.

Usage: ``python benchmarks/linear_scaling.py [--quick] [--segments M ...] [--dense-max 512] [--repeats 3]``;
writes ``benchmarks/results/linear_scaling.json``.
"""

import argparse
import math
from pathlib import Path

from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)
from _timing import best_time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import lineax as lx  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (float64 on)
from bistrip_jax.base_state import RingParameters  # noqa: E402
from bistrip_jax.solvers import Shooting  # noqa: E402
from bistrip_jax.solvers._block_linear import (
    BlockLayout,
    blocks_from_linear_map,
    condensed_solve,
    factorise,
)
from bistrip_jax.solvers.shooting import family_code, shooting_residual  # noqa: E402
from bistrip_jax.solvers._solve import mode_guess  # noqa: E402

HERE = Path(__file__).resolve().parent


def _peak(f, args):
    m = f.lower(*args).compile().memory_analysis()
    if m is None:
        return None
    return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes)


def case(M, dense_max, repeats):
    Kr = (2.5 * M / (2 * math.pi)) ** 2 / 2
    p = RingParameters(Kr, 0.535, 0.3)
    sh = Shooting(num_segments=M)
    z = sh.pack(mode_guess(p, sh, "ridge", 2, 0.05), p)
    w = family_code("ridge")
    N = z.shape[0]
    layout = BlockLayout.from_sizes(M, N)
    rhs = jax.random.normal(jax.random.PRNGKey(0), (N,))

    @jax.jit
    def linearise(z):
        return jax.linearize(lambda y: shooting_residual(y, p, sh, w), z)[1]

    lin = linearise(z)
    t_int = best_time(linearise, (z,), repeats)
    rmv_of = lambda lin: lx.FunctionLinearOperator(lin, jax.eval_shape(lambda: z)).transpose().mv

    @jax.jit
    def block(lin, rhs):
        fac = factorise(blocks_from_linear_map(lin, rmv_of(lin), layout))
        return fac.solve(rhs)

    @jax.jit
    def block_factor(lin):
        return factorise(blocks_from_linear_map(lin, rmv_of(lin), layout))

    fac = block_factor(lin)
    x = block(lin, rhs)
    row = {"M": M, "Kr_bar": Kr, "unknowns": N,
           "integration_s": t_int,
           "block_s": best_time(block, (lin, rhs), repeats),
           "block_peak_bytes": _peak(block, (lin, rhs)),
           "block_factorisation_bytes": fac.nbytes,
           "block_residual": float(jnp.max(jnp.abs(lin(x) - rhs)))}
    system = blocks_from_linear_map(lin, rmv_of(lin), layout)
    xc = jax.jit(condensed_solve)(system, rhs)
    row["condensed_error"] = float(jnp.max(jnp.abs(xc - x)) / jnp.max(jnp.abs(x)))
    if M <= dense_max:
        @jax.jit
        def dense(lin, rhs):
            J = jax.vmap(lin, in_axes=1, out_axes=1)(jnp.eye(N))
            return jnp.linalg.solve(J, rhs)

        xd = dense(lin, rhs)
        row.update(dense_s=best_time(dense, (lin, rhs), repeats), dense_peak_bytes=_peak(dense, (lin, rhs)),
                   dense_factorisation_bytes=2 * N * N * 8,
                   block_vs_dense=float(jnp.max(jnp.abs(x - xd)) / jnp.max(jnp.abs(xd))),
                   dense_residual=float(jnp.max(jnp.abs(lin(xd) - rhs))))
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="M = 16 ... 256 only")
    ap.add_argument("--dense-max", type=int, default=512, help="largest M solved densely")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--segments", type=int, nargs="+", default=None, help="these M only")
    ap.add_argument("--out", default=str(HERE / "results" / "linear_scaling.json"))
    a = ap.parse_args()
    Ms = a.segments or [16, 32, 64, 128, 256] + ([] if a.quick else [512, 1024, 2048, 4096])
    rows = []
    rec = {"benchmark": "linear_scaling", "scene": "beta0 0.535, beta_n 0.3, ridge n=2 mode 0.05, "
           "Kr_bar = (2.5 M / 2 pi)^2 / 2, Tsit5 8 steps a segment", "repeats": a.repeats, "rows": rows}
    hdr = f"{'M':>5} {'N':>6} {'integr s':>9} {'block s':>9} {'block MB':>9} {'fact MB':>8} " \
          f"{'dense s':>9} {'dense MB':>9} {'blk-dns':>8} {'condensed':>9}"
    print(hdr)
    for M in Ms:
        r = case(M, a.dense_max, a.repeats)
        rows.append(r)
        mb = lambda b: f"{b / 1e6:9.2f}" if b is not None else f"{'-':>9}"
        print(f"{r['M']:5d} {r['unknowns']:6d} {r['integration_s']:9.4f} {r['block_s']:9.4f} "
              f"{mb(r['block_peak_bytes'])} {r['block_factorisation_bytes'] / 1e6:8.2f} "
              + (f"{r['dense_s']:9.4f} {mb(r['dense_peak_bytes'])} {r['block_vs_dense']:8.1e} "
                 if "dense_s" in r else f"{'-':>9} {'-':>9} {'-':>8} ")
              + f"{r['condensed_error']:9.1e}", flush=True)
        write_record(a.out, rec)  # after each row: a long run keeps what it measured
    print("wrote", a.out)


if __name__ == "__main__":
    main()
