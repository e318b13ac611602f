r"""Structured linear algebra for the multiple-shooting Jacobian (`eq:auto-BVP`, sec. 7).

**Layout.** The unknowns are `x = (y_0, Y_1, ..., Y_{M-1}, b)`: `head` components of the
first node (8 for the ring: the free components of $\mathcal{X}(0)$), `block = 17`
components of each interior node, and `tail` trailing unknowns `b` (`mu`; with the
continued parameter `p` in a continuation). The rows are the `M - 1` continuity blocks

$$E_k:\quad A_k Y_k + B_k Y_{k+1} + C_k b = f_k,\qquad k = 0, \dots, M - 2,$$

(`Y_0 = y_0`, `B_k = -I` for the ring), then `q = head + tail` *dense* rows
$\sum_k D_k Y_k + D_b b = g$: the periodicity conditions and the phase condition of
`eq:auto-bcs` (which couple `Y_{M-1}` back to `y_0`: the periodic wrap) and any bordering
row (the pseudo-arclength or tangent row, a bordering vector of a fold or branch-point
test). The matrix is block-bidiagonal with the wrap and the border; the dense matrix is
never formed.

**Elimination** (stable compactification, Wright 1992 / Mattheij 1985; the orthogonal
analogue of AUTO-07p's condensation with pivoting across block rows, `brbd.c`): a
`lax.scan` over the interior nodes carries a relation of `block + q` rows in
`(y_0, Y_k, b)`; at node `k` the relation is stacked on `E_k`, a Householder QR of the
`Y_k` column block (`2 block + q` rows) eliminates `Y_k`, its first `block` rows (the
triangular `R_k`) are kept for the back substitution and the other `block + q` rows are the
relation in `(y_0, Y_{k+1}, b)`. Every step is orthogonal, so nothing grows: the
transition matrices of a stiff ring grow like `e^{2.5}` a segment and their products like
`e^{2.5 M}` (single-shooting condensation, :func:`condensed_solve`, loses every digit,
``benchmarks/linear_scaling.py``), the relation never forms those products. The last
relation is a square `(block + q)` system in `(y_0, Y_{M-1}, b)` (LU). Cost
`O(M (2 block + q)^2 block)`, memory `O(M (2 block + q)^2)`: linear in `M`.

**Blocks from the residual.** :func:`blocks_from_linear_map` reads the blocks off a linear
map and its transpose (a `lineax` operator): `2 block + head + tail` products (the
interior columns in two colour classes, node parity: `E_k` sees only `Y_k` and
`Y_{k+1}`) and `q` transposed products for the dense rows. On the linearisation of the
shooting residual (`jax.linearize`: the segment Jacobians of `Shooting.integrate_with_jacobian`
computed once, each product an `einsum` with them) this costs `O(M block^3)`.
:class:`BlockShooting` wraps it as a `lineax.AbstractLinearSolver`, the `linear_solver=` of
`optimistix.Newton`.
"""

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import lineax as lx
import numpy as np
import optimistix as optx

from ..base_state._params import RingParameters
from ..model import state as st
from .shooting import Shooting, circle_nodes, family_code, shooting_residual


class BlockLayout(eqx.Module):
    """Sizes of a shooting system (module docstring). All static.

    **Arguments:** `num_segments` (`M >= 2`), `head` (unknowns of the first node),
    `tail` (trailing unknowns), `block` (unknowns of an interior node, 17).

    **Raises:** `ValueError` for sizes out of range.
    """

    num_segments: int = eqx.field(static=True)
    head: int = eqx.field(static=True)
    tail: int = eqx.field(static=True)
    block: int = eqx.field(static=True, default=st.STATE_SIZE)

    def __check_init__(self):
        if not (isinstance(self.num_segments, int) and self.num_segments >= 2):
            raise ValueError(f"num_segments must be an integer >= 2, got {self.num_segments!r}.")
        for name in ("head", "tail", "block"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (1 if name == "block" else 0)):
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}.")

    @property
    def dense_rows(self) -> int:
        """`q = head + tail`: the rows after the continuity blocks."""
        return self.head + self.tail

    @property
    def size(self) -> int:
        """Unknowns (= rows)."""
        return self.head + self.block * (self.num_segments - 1) + self.tail

    @classmethod
    def from_sizes(cls, num_segments: int, num_unknowns: int, head: int = 8, block: int = st.STATE_SIZE):
        """The layout of a square system of `num_unknowns` with `M` segments: the tail is
        what is left after the nodes.

        **Raises:** `ValueError` if `num_unknowns` leaves a negative tail.
        """
        tail = num_unknowns - head - block * (num_segments - 1)
        if tail < 0:
            raise ValueError(f"{num_unknowns} unknowns are fewer than the {num_segments} segments' nodes "
                             f"({head} + {block} x {num_segments - 1}).")
        return cls(num_segments, head, tail, block)


class BlockSystem(eqx.Module):
    """The blocks of a shooting matrix (module docstring), `m = block`, `q = dense_rows`.

    **Arguments:** `A0` `(m, head)` (`y_0` in `E_0`); `A` `(M - 2, m, m)` (`Y_k` in `E_k`,
    `k = 1 .. M - 2`); `B` `(M - 1, m, m)` (`Y_{k+1}` in `E_k`); `C` `(M - 1, m, tail)`;
    `D0` `(q, head)`, `D` `(M - 1, q, m)` (`Y_1 .. Y_{M-1}`), `Db` `(q, tail)`: the dense rows.
    """

    A0: jax.Array
    A: jax.Array
    B: jax.Array
    C: jax.Array
    D0: jax.Array
    D: jax.Array
    Db: jax.Array
    layout: BlockLayout

    def split(self, v):
        """`(y_0, Y (M - 1, m), b)` of an unknown vector."""
        L = self.layout
        n = L.head + L.block * (L.num_segments - 1)
        return v[:L.head], v[L.head:n].reshape(L.num_segments - 1, L.block), v[n:]

    def split_rows(self, r):
        """`(f (M - 1, m), g (q,))` of a right-hand side."""
        L = self.layout
        n = L.block * (L.num_segments - 1)
        return r[:n].reshape(L.num_segments - 1, L.block), r[n:]

    def mv(self, v):
        """The matrix times `v` (`O(M m^2)`)."""
        y0, Y, b = self.split(v)
        left = jnp.concatenate([(self.A0 @ y0)[None], jnp.einsum("kij,kj->ki", self.A, Y[:-1])])
        f = left + jnp.einsum("kij,kj->ki", self.B, Y) + jnp.einsum("kij,j->ki", self.C, b)
        g = self.D0 @ y0 + jnp.einsum("kij,kj->i", self.D, Y) + self.Db @ b
        return jnp.concatenate([f.ravel(), g])

    def as_matrix(self):
        """The dense matrix (checks and small systems only: `O(M^2)` memory)."""
        L = self.layout
        return jax.vmap(self.mv, in_axes=1, out_axes=1)(jnp.eye(L.size, dtype=self.A0.dtype))


def blocks_from_linear_map(mv, rmv, layout: BlockLayout, dtype=float) -> BlockSystem:
    """The blocks of the linear map `mv` (`rmv` its transpose) of a shooting layout: the
    head and tail columns by one product each, the interior columns by `2 block` products
    (nodes of one parity together), the dense rows by `q` transposed products.

    Exact when the continuity block `E_k` depends on `Y_k`, `Y_{k+1}` and `b` only (the
    multiple-shooting structure); other entries of the map are not seen.
    """
    L = layout
    M, m, h, nb, q = L.num_segments, L.block, L.head, L.tail, L.dense_rows
    n_nodes = m * (M - 1)
    N = L.size
    edge = jnp.concatenate([jnp.arange(h), h + n_nodes + jnp.arange(nb)])
    edge_cols = jnp.zeros((h + nb, N), dtype).at[jnp.arange(h + nb), edge].set(1.0)  # (h + nb, N)
    parity = jnp.arange(1, M) % 2  # of Y_1 .. Y_{M-1}
    colour = jnp.stack([(parity == r).astype(dtype)[:, None] * jnp.eye(m, dtype=dtype)[j][None, :]
                        for r in (0, 1) for j in range(m)])  # (2m, M-1, m)
    probes = jnp.concatenate([edge_cols, jnp.pad(colour.reshape(2 * m, n_nodes), ((0, 0), (h, nb)))])
    out = jax.vmap(mv)(probes)  # (h + nb + 2m, N)
    f = out[:, :n_nodes].reshape(-1, M - 1, m)  # [probe, k, row]
    A0 = f[:h, 0].T
    C = jnp.moveaxis(f[h:h + nb], 0, -1)  # (M-1, m, nb)
    fc = f[h + nb:].reshape(2, m, M - 1, m)  # [parity, column j, k, row i]
    k = jnp.arange(M - 1)
    # Y_k in E_k (k >= 1): probe parity k % 2; Y_{k+1} in E_k: probe parity (k + 1) % 2
    A = jnp.transpose(fc[k % 2, :, k, :], (0, 2, 1))[1:]  # fc[...] is (M-1, m_col, m_row)
    B = jnp.transpose(fc[(k + 1) % 2, :, k, :], (0, 2, 1))
    rows = jax.vmap(rmv)(jnp.zeros((q, N), dtype).at[jnp.arange(q), n_nodes + jnp.arange(q)].set(1.0))  # (q, N)
    D0, D, Db = rows[:, :h], rows[:, h:h + n_nodes].reshape(q, M - 1, m), rows[:, h + n_nodes:]
    return BlockSystem(A0, A, B, C, D0, jnp.moveaxis(D, 1, 0), Db, L)


class BlockFactorisation(eqx.Module):
    """The structured QR of a :class:`BlockSystem` (module docstring): per interior node the
    orthogonal factor `Q` `(M - 2, 2m + q, 2m + q)`, the triangular `R` `(M - 2, m, m)` and the
    pivot rows' other coefficients `P0` (on `y_0`), `Pn` (on `Y_{k+1}`), `Pb` (on `b`), `Gp`
    `(M - 2, m, q)` (on the dense rows' part in the nodes after `Y_{k+1}`); the dense rows'
    node blocks `D` `(M - 1, q, m)`; the LU of the last relation `(m + q)^2`. Memory
    `O(M (2m + q)^2)`.
    """

    Q: jax.Array
    R: jax.Array
    P0: jax.Array
    Pn: jax.Array
    Pb: jax.Array
    Gp: jax.Array
    D: jax.Array
    lu: jax.Array
    piv: jax.Array
    sign_q: jax.Array
    layout: BlockLayout

    def slogdet(self):
        """`(sign, log|det|)` of the matrix, the sign up to a factor `+-1` fixed by the
        layout (the row order of the elimination): its changes along a path of matrices of
        one layout are those of the determinant (`O(M)`, no over/underflow)."""
        dR = jnp.diagonal(self.R, axis1=1, axis2=2)
        dU = jnp.diagonal(self.lu)
        swaps = jnp.sum(self.piv != jnp.arange(self.piv.shape[0], dtype=self.piv.dtype))
        sign = jnp.prod(self.sign_q) * jnp.prod(jnp.sign(dR)) * jnp.prod(jnp.sign(dU)) * (1.0 - 2.0 * (swaps % 2).astype(dR.dtype))
        return sign, jnp.sum(jnp.log(jnp.abs(dR))) + jnp.sum(jnp.log(jnp.abs(dU)))

    @property
    def nbytes(self) -> int:
        """Bytes held by the factorisation (its arrays' sizes)."""
        return int(sum(np.prod(a.shape) * a.dtype.itemsize
                       for a in (self.Q, self.R, self.P0, self.Pn, self.Pb, self.Gp, self.D, self.lu, self.piv)))

    def solve(self, rhs):
        """`x` with `matrix @ x = rhs`, `rhs` `(N,)` (`O(M (2m + q)^2)`)."""
        L = self.layout
        m, M = L.block, L.num_segments
        n = m * (M - 1)
        f, g = rhs[:n].reshape(M - 1, m), rhs[n:]

        def forward(r, xs):
            Q, fk = xs
            r = Q.T @ jnp.concatenate([r[:m], r[m:], fk])
            return r[m:], r[:m]

        r0 = jnp.concatenate([f[0], g])
        r, h = jax.lax.scan(forward, r0, (self.Q, f[1:]))
        end = jsl.lu_solve((self.lu, self.piv), r)
        y0, YL, b = end[:L.head], end[L.head:L.head + m], end[L.head + m:]

        def backward(carry, xs):
            Ynext, acc = carry  # Y_{k+1} and sum_{j >= k+2} D_j Y_j
            R, P0, Pn, Pb, Gp, Dnext, hk = xs
            Yk = jsl.solve_triangular(R, hk - P0 @ y0 - Pn @ Ynext - Pb @ b - Gp @ acc)
            return (Yk, acc + Dnext @ Ynext), Yk

        zero = jnp.zeros(L.dense_rows, rhs.dtype)
        _, Y = jax.lax.scan(backward, (YL, zero), (self.R, self.P0, self.Pn, self.Pb, self.Gp, self.D[1:], h),
                            reverse=True)
        return jnp.concatenate([y0, Y.ravel(), YL, b])


class TransposedFactorisation(eqx.Module):
    """The transpose of a :class:`BlockFactorisation`'s matrix: :meth:`solve` is the
    transpose of the structured solve (a linear map of the right-hand side:
    `jax.linear_transpose` runs its scans, orthogonal factors and triangular solves
    backwards), `x` with `matrix^T @ x = rhs` in the same `O(M (2m + q)^2)`."""

    factorisation: BlockFactorisation

    def solve(self, rhs):
        return jax.linear_transpose(self.factorisation.solve, rhs)(rhs)[0]


def factorise(system: BlockSystem) -> BlockFactorisation:
    """The structured QR of `system` (module docstring).

    The carried relation's rows are orthogonal combinations of continuity rows and of the
    original dense rows; `G` `(m + q, q)` records the latter, so that the dense rows'
    coefficients on the nodes still ahead enter as `G @ D_{k+1}` (and, in the pivot rows,
    as `Gp` times the sum over the nodes after `Y_{k+1}`, :meth:`BlockFactorisation.solve`).
    """
    L = system.layout
    m, q = L.block, L.dense_rows
    dt = system.A0.dtype
    U = jnp.concatenate([system.A0, system.D0])
    V = jnp.concatenate([system.B[0], system.D[0]])
    W = jnp.concatenate([system.C[0], system.Db])
    G = jnp.concatenate([jnp.zeros((m, q), dt), jnp.eye(q, dtype=dt)])

    def step(carry, xs):
        U, V, W, G = carry
        Ak, Bk, Ck, Dnext = xs
        Q, R = jnp.linalg.qr(jnp.concatenate([V, Ak]), mode="complete")
        Qt = Q.T
        Yn = Qt @ jnp.concatenate([G @ Dnext, Bk])
        Un = Qt @ jnp.concatenate([U, jnp.zeros((m, U.shape[1]), dt)])
        Wn = Qt @ jnp.concatenate([W, Ck])
        Gn = Qt @ jnp.concatenate([G, jnp.zeros((m, q), dt)])
        return (Un[m:], Yn[m:], Wn[m:], Gn[m:]), (Q, R[:m], Un[:m], Yn[:m], Wn[:m], Gn[:m])

    (U, V, W, _), (Q, R, P0, Pn, Pb, Gp) = jax.lax.scan(
        step, (U, V, W, G), (system.A, system.B[1:], system.C[1:], system.D[1:]))
    lu, piv = jsl.lu_factor(jnp.concatenate([U, V, W], axis=1))
    # one small LU after the other (`lax.map`), not one batched LU: two batched LAPACK calls
    # of one program at once (the bisection's two ends) deadlocked XLA's CPU pool on 2 cores
    # (native stacks: both pool threads in `jax::ParallelBatchMap` under `lapack_dgetrf_ffi`)
    sign_q = jax.lax.map(lambda Qk: jnp.linalg.slogdet(Qk)[0], Q)
    return BlockFactorisation(Q, R, P0, Pn, Pb, Gp, system.D, lu, piv, sign_q, L)


def condensed_solve(system: BlockSystem, rhs):
    """Single-shooting condensation, for comparison only (unstable on stiff rings): the
    continuity blocks solved forward, `Y_{k+1} = -B_k^{-1}(A_k Y_k + C_k b - f_k)`, as affine
    functions of `(y_0, b)` (products of the transition matrices), then the `q` dense rows
    solved for `(y_0, b)`. Exact in exact arithmetic; its error grows like the products'
    condition, `e^{2.5 M}` for the ring (``benchmarks/linear_scaling.py``)."""
    L = system.layout
    m, h, nb = L.block, L.head, L.tail
    f, g = system.split_rows(rhs)
    dt = system.A0.dtype
    # Y_k = S_k [y0; b; 1]
    S1 = -jnp.linalg.solve(system.B[0], jnp.concatenate([system.A0, system.C[0], -f[0][:, None]], axis=1))

    def step(S, xs):
        Ak, Bk, Ck, fk = xs
        rhs_k = Ak @ S + jnp.concatenate([jnp.zeros((m, h), dt), Ck, -fk[:, None]], axis=1)
        Sn = -jnp.linalg.solve(Bk, rhs_k)
        return Sn, Sn

    _, Srest = jax.lax.scan(step, S1, (system.A, system.B[1:], system.C[1:], f[1:]))
    S = jnp.concatenate([S1[None], Srest])  # (M-1, m, h + nb + 1)
    G = jnp.einsum("kij,kjl->il", system.D, S) + jnp.concatenate(
        [system.D0, system.Db, jnp.zeros((L.dense_rows, 1), dt)], axis=1)
    ends = jnp.linalg.solve(G[:, :-1], g - G[:, -1])
    Y = jnp.einsum("kij,j->ki", S, jnp.concatenate([ends, jnp.ones(1, dt)]))
    return jnp.concatenate([ends[:h], Y.ravel(), ends[h:]])


class BlockShooting(lx.AbstractLinearSolver):
    """`lineax` solver for a square linear operator with the multiple-shooting layout
    (module docstring): the blocks read off the operator (:func:`blocks_from_linear_map`:
    its `mv` and its transpose), then the structured QR (:func:`factorise`). For
    `optimistix.Newton(linear_solver=BlockShooting(M))`, whose operator is the
    linearisation of the residual.

    **Arguments:** `num_segments` (`M`); `head` (unknowns of the first node, default 8);
    `block` (17). The tail (trailing unknowns) is what the operator's size leaves.

    The result is `lineax.RESULTS.singular` where the solution is not finite.
    """

    num_segments: int = eqx.field(static=True)
    head: int = eqx.field(static=True, default=8)
    block: int = eqx.field(static=True, default=st.STATE_SIZE)

    def layout(self, num_unknowns: int) -> BlockLayout:
        return BlockLayout.from_sizes(self.num_segments, num_unknowns, self.head, self.block)

    def init(self, operator: lx.AbstractLinearOperator, options: dict[str, Any]):
        n_in = operator.in_size()
        if operator.out_size() != n_in:
            raise ValueError(f"BlockShooting needs a square operator, got {operator.out_size()} x {n_in}.")
        dtype = operator.in_structure().dtype
        system = blocks_from_linear_map(operator.mv, operator.transpose().mv, self.layout(n_in), dtype)
        return factorise(system)

    def compute(self, state, vector, options: dict[str, Any]):
        x = state.solve(vector)
        result = lx.RESULTS.where(jnp.all(jnp.isfinite(x)), lx.RESULTS.successful, lx.RESULTS.singular)
        return x, result, {}

    def transpose(self, state, options):
        """The solve with the transposed matrix, for adjoints (reverse mode through a
        Newton on this solver: `lineax`'s transpose rule of `linear_solve`)."""
        if isinstance(state, TransposedFactorisation):
            return state.factorisation, options
        return TransposedFactorisation(state), options

    def conj(self, state, options):
        return state, options

    def assume_full_rank(self) -> bool:
        return True


def block_solve(mv, rmv, rhs, num_segments: int, head: int = 8, block: int = st.STATE_SIZE):
    """Solve `mv(x) = rhs` for a square linear map with the shooting layout (`rmv` its
    transpose) by the structured QR; returns `(x, factorisation)`."""
    layout = BlockLayout.from_sizes(num_segments, rhs.shape[0], head, block)
    fac = factorise(blocks_from_linear_map(mv, rmv, layout, rhs.dtype))
    return fac.solve(rhs), fac


def shooting_slogdet(z, params: RingParameters, shooting: Shooting, family):
    """`(sign, log|det|)` of the shooting Jacobian at `z` by the structured QR
    (:meth:`BlockFactorisation.slogdet`: the sign up to a factor fixed by `M`; traced)."""
    return _shooting_factorisation(z, params, shooting, family_code(family))[1].slogdet()


def _shooting_factorisation(z, params: RingParameters, shooting: Shooting, w):
    """The linearisation of the shooting residual at `z` (a `lineax` operator) and the
    structured QR of its Jacobian."""
    lin = jax.linearize(lambda y: shooting_residual(y, params, shooting, w), z)[1]
    op = lx.FunctionLinearOperator(lin, jax.eval_shape(lambda: z))
    layout = BlockLayout.from_sizes(shooting.num_segments, z.shape[0])
    return op, factorise(blocks_from_linear_map(op.mv, op.transpose().mv, layout, z.dtype))


#: inverse (subspace) iterations of :func:`smallest_singular` and power iterations of its
#: estimate of the largest singular value
NULL_ITERATIONS, NORM_ITERATIONS = 4, 30


def largest_singular(mv, rmv, n: int, dtype=float):
    """An estimate of the largest singular value of the matrix with products `mv`, `rmv`
    (transpose): :data:`NORM_ITERATIONS` steps of the power iteration on `A^T A` from a
    fixed start (a few percent low at most; traced)."""

    def power(_, v):
        v = rmv(mv(v))
        return v / jnp.linalg.norm(v)

    v0 = jax.random.normal(jax.random.PRNGKey(1), (n,), dtype)
    v = jax.lax.fori_loop(0, NORM_ITERATIONS, power, v0 / jnp.linalg.norm(v0))
    return jnp.linalg.norm(mv(v))


def smallest_singular(mv, rmv, solve, solve_t, n: int, k: int = 1, dtype=float, scale=None):
    r"""The `k + 1` smallest singular values (over the largest) and the right singular
    vectors of the `k` smallest of a square matrix given by its products `mv`, `rmv`
    (transpose) and its solves `solve`, `solve_t` (transpose), none of it formed (traced).

    Inverse subspace iteration on `A^T A` (:data:`NULL_ITERATIONS` times `A^{-1} A^{-T}` on
    `k + 1` vectors from a fixed start, then Rayleigh-Ritz: the SVD of `A Q`, `n x (k + 1)`),
    which converges like `(sigma_i / sigma_{k+2})^{2 iterations}`: at once for a null space
    (`sigma_i ~ 1e-11` of the largest against `sigma_{k+2}` of order 1e-4 at the ring's
    branch points), and the `(k + 1)`-th value to ~1e-8 where it is 10 times below the next.
    The values are divided by `scale`, by default an estimate of the largest
    (:func:`largest_singular`), as an SVD route divides by its first. The left singular
    vectors are those of the transpose (swap `mv`/`rmv` and `solve`/`solve_t`).

    **Returns:** `(S, V)`: `S` `(k + 1,)` descending; `V` `(n, k)`, unit columns in the same
    order (the last is the smallest's).
    """
    Q, _ = jnp.linalg.qr(jax.random.normal(jax.random.PRNGKey(0), (n, k + 1), dtype))
    # (A^T A)^{-1} = A^{-1} A^{-T}: its eigenvectors are A's right singular vectors; one
    # column after the other (`lax.map`: no batched LAPACK)
    inverse = lambda X: jax.lax.map(lambda q: solve(solve_t(q)), X.T).T
    Q = jax.lax.fori_loop(0, NULL_ITERATIONS, lambda _, Q: jnp.linalg.qr(inverse(Q))[0], Q)
    _, S, Vt = jnp.linalg.svd(jax.lax.map(mv, Q.T).T, full_matrices=False)
    V = Q @ Vt.T  # columns: descending singular values
    scale = largest_singular(mv, rmv, n, dtype) if scale is None else scale
    return S / scale, V[:, 1:]


def shooting_null_space(z, params: RingParameters, shooting: Shooting, family, k: int = 1):
    r"""The `k` smallest singular values and right singular vectors of the shooting
    Jacobian at `z` without forming it (the block route's counterpart of the SVD of
    :func:`solvers.shooting.null_vector`; traced): :func:`smallest_singular` with the
    structured QR and its transpose.

    **Returns:** `(S, V)`: `S` `(k + 1,)` the `k + 1` smallest singular values over the
    largest, descending; `V` `(N, k)` the right singular vectors of the `k` smallest, in
    the same order (the last is the smallest's), unit.
    """
    op, fac = _shooting_factorisation(z, params, shooting, family_code(family))
    back = TransposedFactorisation(fac)
    return smallest_singular(op.mv, op.transpose().mv, fac.solve, back.solve, z.shape[0], k, z.dtype)


def circle_singular_point(Kr_bar, beta0, lower, upper, *, shooting: Shooting, family="ridge",
                          max_steps: int = 40):
    r"""The natural angle in `[lower, upper]` where the determinant of the shooting
    Jacobian of `family` at the circle changes sign (a threshold, `eq:RidgeModeCriterion` /
    `eq:centerlineModeCriterion`): bisection (`optimistix.Bisection`, `max_steps` halvings of
    the bracket) of the sign from :func:`shooting_slogdet`, the structured route, so no size
    limit. The relaxed problem of a family is also singular where a mode of half-integer
    wavenumber (antiperiodic, `mu != 0`) fits: the bracket must hold one sign change.

    **Returns:** `beta_n` (traced scalar).

    **Raises:** `ValueError` unless `lower < upper`; `equinox`'s runtime error when the
    determinant has the same sign at both ends (`optimistix.Bisection`).
    """
    if not float(lower) < float(upper):
        raise ValueError(f"need lower < upper, got {lower!r}, {upper!r}.")
    f = lambda x: jnp.asarray(x, float)
    return _bisect_circle(f(Kr_bar), f(beta0), f(lower), f(upper), shooting, family_code(family), max_steps)


@eqx.filter_jit
def _bisect_circle(Kr_bar, beta0, lower, upper, shooting, w, max_steps):
    def sign(beta_n, _=None):
        p = RingParameters(Kr_bar, beta0, beta_n)
        return shooting_slogdet(shooting.pack(circle_nodes(p, shooting), p), p, shooting, w)[0]

    solver = optx.Bisection(rtol=0.0, atol=0.0)  # the sign is never small: max_steps halvings
    sol = optx.root_find(sign, solver, 0.5 * (lower + upper), options={"lower": lower, "upper": upper},
                         max_steps=max_steps, throw=False)
    return sol.value
