r"""How a continuation forms and solves with `J = [F_u F_p]`: densely, or by the blocks of
a multiple-shooting layout.

Every linear solve of a continuation step is a solve with a *bordered* Jacobian
`[[J], [n^T]]` (`N + 1` square): the corrector's `[F(x); n^T (x - a)]` (`n = W t`, `e_p`
or a hyperplane's normal), the tangent's `[[J], [(W t_ref)^T]] t = e_{N+1}` and the
branch-point test `det [[J], [(W t)^T]]`. A route holds `J` in the form it solves with:

- :class:`DenseJacobian` (default): `J` an `(N, N + 1)` array from `jax.jacfwd`, LU
  solves, SVDs for the branch-point test and its fallbacks. `O(N^2)` memory, `O(N^3)`
  time: any residual.
- :class:`BlockJacobian`: `J` as the blocks of a multiple-shooting matrix
  (:class:`solvers.block_linear.BlockSystem`; continuity rows coupling consecutive nodes,
  a few dense rows, the border as one more dense row), read off `jax.linearize` of `F`
  and its transpose, solved by the structured QR (`solvers.block_linear`: stable
  compactification, AUTO-07p's condensation analogue). `O(M)` time and memory in the
  segments `M`. The residual must have the shooting layout (`head` free components of
  the first node, `block` per interior node, trailing unknowns, `p` last). Branch points
  are detected as on the dense route, by the sign of the bordered determinant (the
  structured QR's) and by dips of `sigma_min`, here the smallest singular value of a
  bordered matrix with the same values, from inverse iteration with its factorisation
  (:meth:`BlockJacobian.test_functions`, :func:`solvers.block_linear.smallest_singular`; no
  SVD of a matrix this route never forms): simple and double points.  Their null
  vectors and singular values come from the same inverse iteration.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ..solvers._block_linear import (BlockLayout, BlockSystem, TransposedFactorisation,
                                     blocks_from_linear_map, factorise, largest_singular, smallest_singular)
from ..solvers._chord_or_newton import DenseLU


class DenseJacobian(eqx.Module):
    """`J` as a dense `(N, N + 1)` array (`jax.jacfwd`), bordered solves by LU (module
    docstring)."""

    #: the matrix is formed: the host-side SVDs of special points apply
    forms_matrix = True

    def linearise(self, F, x):
        """`(J, F(x))` from one forward-mode pass."""
        return jax.jacfwd(lambda y: (F(y),) * 2, has_aux=True)(x)

    #: `(B, G(x))` of a square (bordered) residual `G(x) = [F(x); normal^T (x - a)]`: the same pass
    linearise_square = linearise

    def zeros(self, n1: int, dtype):
        """A `J` of zeros (a point with no Jacobian yet)."""
        return jnp.zeros((n1 - 1, n1), dtype)

    def bordered_solve(self, J, normal, rhs):
        """`y` with `[[J], [normal^T]] y = rhs`."""
        return jnp.linalg.solve(self.bordered(J, normal), rhs)

    def bordered(self, J, normal):
        """The square `[[J], [normal^T]]`, `(N + 1, N + 1)`."""
        return jnp.concatenate([J, normal[None, :]], axis=0)

    def unborder(self, B):
        """`J` from a bordered `B = [[J], [normal^T]]`."""
        return B[:-1]

    def bordered_sign(self, J, normal):
        """The sign of `det [[J], [normal^T]]` (`slogdet`: the magnitude can over/underflow)."""
        sign, _ = jnp.linalg.slogdet(self.bordered(J, normal))
        return sign.astype(J.dtype)

    def factorise(self, B):
        """The LU factorisation of a bordered matrix (:class:`solvers.DenseLU`)."""
        return DenseLU().factorise(B)

    def solve(self, factorisation, rhs):
        """`B^{-1} rhs` with a :meth:`factorise` of `B`."""
        return DenseLU().solve(factorisation, rhs)

    def null_direction(self, J, t_ref, w):
        """A null vector of `J` where the bordered tangent solve failed (exactly at a branch
        point): the last right singular vector, signed along `W t_ref`."""
        _, _, vt = jnp.linalg.svd(J, full_matrices=True)
        v = vt[-1]
        return jnp.where(jnp.sum(w * v * t_ref) < 0, -v, v)

    def sigma_min(self, J, w):
        """The smallest singular value of `J W^{-1/2}` (the branch-point test function)."""
        return jnp.linalg.svd(J / jnp.sqrt(w)[None, :], compute_uv=False)[-1]

    def test_functions(self, J, w, t):
        """The branch-point test functions `(sigma_min, det_sign)` at a point with tangent
        `t`: :meth:`sigma_min` and :meth:`bordered_sign` with the border `W t`."""
        return self.sigma_min(J, w), self.bordered_sign(J, w * t)


class BlockJacobian(eqx.Module):
    """`J` as the blocks of a multiple-shooting matrix, solved by the structured QR (module
    docstring).

    **Arguments:** `num_segments` (`M >= 2`); `head` (unknowns of the first node, 8 for
    the ring); `block` (unknowns of an interior node, 17). The trailing unknowns are what
    the size leaves (`mu` and `p` for the ring).
    """

    num_segments: int = eqx.field(static=True)
    head: int = eqx.field(static=True, default=8)
    block: int = eqx.field(static=True, default=17)

    forms_matrix = False

    def layout(self, n1: int) -> BlockLayout:
        """The bordered system's layout, `n1 = N + 1` unknowns (and rows)."""
        return BlockLayout.from_sizes(self.num_segments, n1, self.head, self.block)

    def linearise(self, F, x):
        """`(J, F(x))`: `J` a :class:`BlockSystem` of the bordered layout whose border (the
        last dense row) is zero, from `jax.linearize` of `F` and its transpose
        (`2 block + head + tail` products and `head + tail` transposed ones)."""
        zero = jnp.zeros(1, x.dtype)
        system, Gx = self.linearise_square(lambda y: jnp.concatenate([F(y), zero]), x)
        return system, Gx[:-1]

    def zeros(self, n1: int, dtype):
        L = self.layout(n1)
        M, m, h, nb, q = L.num_segments, L.block, L.head, L.tail, L.dense_rows
        z = lambda *shape: jnp.zeros(shape, dtype)
        return BlockSystem(z(m, h), z(M - 2, m, m), z(M - 1, m, m), z(M - 1, m, nb), z(q, h), z(M - 1, q, m),
                           z(q, nb), L)

    def bordered(self, J: BlockSystem, normal) -> BlockSystem:
        """`J` with `normal` as its last dense row."""
        L = J.layout
        n = L.head + L.block * (L.num_segments - 1)
        return eqx.tree_at(lambda s: (s.D0, s.D, s.Db), J, (
            J.D0.at[-1].set(normal[:L.head]),
            J.D.at[:, -1, :].set(normal[L.head:n].reshape(L.num_segments - 1, L.block)),
            J.Db.at[-1].set(normal[n:])))

    def bordered_solve(self, J, normal, rhs):
        return factorise(self.bordered(J, normal)).solve(rhs)

    def linearise_square(self, G, x):
        """`(B, G(x))` of a square (bordered) residual `G(x) = [F(x); normal^T (x - a)]`: `B` the
        :class:`BlockSystem` of its linearisation (from `jax.linearize` and its transpose), the
        border its last dense row."""
        Gx, lin = jax.linearize(G, x)
        lin_t = jax.linear_transpose(lin, x)
        return blocks_from_linear_map(lin, lambda r: lin_t(r)[0], self.layout(x.shape[0]), x.dtype), Gx

    def unborder(self, B):
        """`J` (its border zero) from a bordered `B`."""
        return self.bordered(B, jnp.zeros(B.layout.size, B.D0.dtype))

    def factorise(self, B):
        """The structured QR of a bordered system (:func:`solvers.block_linear.factorise`)."""
        return factorise(B)

    def solve(self, factorisation, rhs):
        """`B^{-1} rhs` with a :meth:`factorise` of `B`."""
        return factorisation.solve(rhs)

    def null_direction(self, J, t_ref, w):
        """The bordered solve again with the border `w` (all unknowns at once) where the one
        with `W t_ref` failed, signed along `W t_ref` (no SVD: the matrix is never formed)."""
        n1 = t_ref.shape[0]
        v = self.bordered_solve(J, w, jnp.zeros(n1, t_ref.dtype).at[-1].set(1.0))
        return jnp.where(jnp.sum(w * v * t_ref) < 0, -v, v)

    def _scaled_bordered(self, J, normal, w):
        r"""The products and solves of `\hat B = [[J], [normal^T]] W^{-1/2}` for
        :func:`solvers.block_linear.smallest_singular`, and the structured factorisation of
        `[[J], [normal^T]]` they use."""
        B = self.bordered(J, normal)
        fac = factorise(B)
        back = TransposedFactorisation(fac)
        sq = jnp.sqrt(w)
        transpose = jax.linear_transpose(B.mv, normal)
        return (lambda x: B.mv(x / sq), lambda y: transpose(y)[0] / sq,
                lambda r: sq * fac.solve(r), lambda r: back.solve(sq * r)), fac

    def test_functions(self, J, w, t):
        r"""The branch-point test functions `(sigma_min, det_sign)` at a point with tangent
        `t`, from one structured factorisation of the bordered
        `B = [[J], [\alpha (W t)^T]]`, without an SVD.

        `sigma_min`: the smallest singular value of `\hat J = J W^{-1/2}`, the dense route's
        test function: that of `\hat B = B W^{-1/2}`, whose singular values are those of
        `\hat J` with the zero of its unit null vector `W^{1/2} t` replaced by `\alpha`
        (`\hat B^T \hat B = \hat J^T \hat J + \alpha^2 \hat t \hat t^T`), here twice the
        power iteration's estimate of the largest of `\hat J`
        (:func:`solvers.block_linear.largest_singular`), so that the smallest is `\hat J`'s;
        by inverse iteration on two vectors with the factorisation
        (:func:`solvers.block_linear.smallest_singular`): at a double branch point two
        values vanish at once.

        `det_sign`: the sign of `det [[J], [(W t)^T]]` (that of `det B`: `\alpha > 0` scales
        one row) up to a factor fixed by the layout (:meth:`BlockFactorisation.slogdet`): its
        changes along a branch are the determinant's."""
        sq = jnp.sqrt(w)
        transpose = jax.linear_transpose(J.mv, t)
        alpha = 2.0 * largest_singular(lambda x: J.mv(x / sq), lambda y: transpose(y)[0] / sq, t.shape[0], t.dtype)
        ops, fac = self._scaled_bordered(J, alpha * w * t, w)
        S, _ = smallest_singular(*ops, t.shape[0], 1, t.dtype, scale=1.0)
        return S[-1], fac.slogdet()[0]

    def branch_point_vectors(self, J, t, w, k: int = 2):
        r"""Singular values and singular vectors at a (located) branch point, from the
        bordered `B = [[J], [(W t)^T]]` scaled to `\hat B = B W^{-1/2}` (:func:`smallest_singular`
        with its structured QR): `\hat B^T \hat B = \hat J^T \hat J + \hat t \hat t^T`
        (`\hat J = J W^{-1/2}`, `\hat t = W^{1/2} t` its unit null vector), so `\hat B` has
        the singular values of `\hat J` with its zero replaced by 1, and a branch point
        (`J` of rank `N - 1`, or `N - 2` at a double one) makes it singular.

        **Returns:** `(S, V, Y)`: `S` `(k + 1,)` the `k + 1` smallest singular values of
        `\hat B` over its largest, descending; `V`, `Y` `(N + 1, k)` the right singular
        vectors of the `k` smallest in the unknowns `x` (`W^{-1/2}` times those of
        `\hat B`) and the left ones: with `t`, the `V` of the vanishing values span the null
        space of `J`, and the `Y` of the vanishing values have `J^T y = 0`
        (`B^T (y, eta) = 0` gives `eta t^T W t = -t^T J^T y = 0`)
        (:func:`continuation.special_points` turns them into the null vectors of `F_u`).
        """
        (mv, rmv, solve, solve_t), _ = self._scaled_bordered(J, w * t, w)
        n1 = t.shape[0]
        S, V = smallest_singular(mv, rmv, solve, solve_t, n1, k, t.dtype)
        _, Y = smallest_singular(rmv, mv, solve_t, solve, n1, k, t.dtype, scale=1.0)
        return S, V / jnp.sqrt(w)[:, None], Y

    def left_null_vector(self, J, normal):
        r"""The left null vector of `F_u` at a fold, unit: the first `N` components of `y`
        with `[[J], [normal^T]]^T y = e_{N+1}`, `normal = W t`. At a fold `t = (v, 0)`
        with `F_u v = 0`, so the last equation's coefficient of `normal` vanishes on `v`:
        `F_u^T y_N = -y_{N+1} W_u v` dotted with `v` gives `y_{N+1} = 0`, i.e.
        `F_u^T y_N = 0` (and `F_p^T y_N = 1`). One transposed structured solve."""
        n1 = normal.shape[0]
        fac = TransposedFactorisation(factorise(self.bordered(J, normal)))
        y = fac.solve(jnp.zeros(n1, normal.dtype).at[-1].set(1.0))[:-1]
        return y / jnp.linalg.norm(y)


#: the routes a `ContinuationProblem` accepts
JACOBIAN_ROUTES = (DenseJacobian, BlockJacobian)
