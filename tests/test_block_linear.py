"""The structured solve of the shooting Jacobian (`solvers/_block_linear.py`) against the
dense one on the ring's Jacobians, its memory against `M`, and the stiff rings it opens
(`Kr_bar = 1e4`, `1e6`) against the closed-form thresholds of sec. 5."""

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import pytest

from bistrip_jax import analysis
from bistrip_jax.base_state import RingParameters
from bistrip_jax.model import state as st
from bistrip_jax.solvers import NewtonOptions, Shooting, solve_ring
from bistrip_jax.solvers._block_linear import (
    BlockLayout,
    BlockShooting,
    BlockSystem,
    block_solve,
    blocks_from_linear_map,
    circle_singular_point,
    condensed_solve,
    factorise,
)
from bistrip_jax.solvers.shooting import (
    circle_nodes,
    default_num_segments,
    family_code,
    shooting_jacobian,
    shooting_residual,
)
from bistrip_jax.solvers._solve import mode_guess

EPS = np.finfo(float).eps


def _linear_map(z, p, sh, family):
    """`(mv, rmv)`: the residual's linearisation at `z` and its transpose."""
    w = family_code(family)
    lin = jax.linearize(lambda y: shooting_residual(y, p, sh, w), z)[1]
    op = lx.FunctionLinearOperator(lin, jax.eval_shape(lambda: z))
    return op, op.mv, op.transpose().mv


def _point(Kr_bar, beta0, M, family):
    p = RingParameters(Kr_bar, beta0, 0.3)
    sh = Shooting(num_segments=M)
    return p, sh, sh.pack(mode_guess(p, sh, family, 2, 0.05), p)


# (Kr_bar, beta0, M, family): the default scene (M = 16 and its default 32), a second scene,
# and a stiff one (Kr_bar = 2500 on its default 128 segments: e^2.45 a segment, e^314 a turn)
CASES = [(155.0, 0.535, 16, "ridge"), pytest.param(155.0, 0.535, 32, "centerline", marks=pytest.mark.slow),
         (40.0, 0.9, 16, "centerline"), pytest.param(2500.0, 0.535, 128, "ridge", marks=pytest.mark.slow)]


@pytest.mark.parametrize("Kr_bar, beta0, M, family", CASES)
def test_structured_solve_equals_dense_solve(Kr_bar, beta0, M, family):
    """The blocks read off the linearisation are the dense Jacobian's entries (the same
    products: equal to 1e-13 of its largest entry), and the lineax solve with
    `BlockShooting` (a Newton step's solve) equals `jnp.linalg.solve`: the difference is
    bounded by what a backward-stable solve allows, `cond(J) eps` times a modest factor
    (measured: 1.3e-11 at cond 2e7 on M = 256, i.e. 30 cond eps), and the structured
    residual is at round-off of `|J| |x|`."""
    p, sh, z = _point(Kr_bar, beta0, M, family)
    op, mv, rmv = _linear_map(z, p, sh, family)
    J = shooting_jacobian(z, p, sh, family_code(family))
    system = blocks_from_linear_map(mv, rmv, BlockLayout.from_sizes(M, z.shape[0]))
    scale = float(jnp.max(jnp.abs(J)))
    assert float(jnp.max(jnp.abs(system.as_matrix() - J))) <= 1e-13 * scale
    rhs = jax.random.normal(jax.random.PRNGKey(M), z.shape)
    x = lx.linear_solve(op, rhs, BlockShooting(M)).value
    xd = jnp.linalg.solve(J, rhs)
    cond = float(jnp.linalg.cond(J))
    err = float(jnp.max(jnp.abs(x - xd)) / jnp.max(jnp.abs(xd)))
    print(Kr_bar, M, family, "cond", cond, "block vs dense", err)
    assert err <= 1e3 * cond * EPS
    assert float(jnp.max(jnp.abs(J @ x - rhs))) <= 1e3 * EPS * scale * float(jnp.max(jnp.abs(x)))


@pytest.mark.parametrize("Kr_bar, beta0, M, family", [(155.0, 0.535, 16, "ridge"), (40.0, 0.9, 16, "centerline")])
def test_transposed_structured_solve_equals_the_dense_transposed_solve(Kr_bar, beta0, M, family):
    """`BlockShooting.transpose` (the adjoint of a Newton step's solve) solves with `J^T`:
    equal to `jnp.linalg.solve(J.T, rhs)` within the backward-stable bound of the forward
    solve above (`cond(J) eps` times a modest factor), its residual at round-off; and
    transposing twice gives back the forward solve."""
    p, sh, z = _point(Kr_bar, beta0, M, family)
    op, _, _ = _linear_map(z, p, sh, family)
    J = shooting_jacobian(z, p, sh, family_code(family))
    rhs = jax.random.normal(jax.random.PRNGKey(7), z.shape)
    solver = BlockShooting(M)
    state = solver.init(op, {})
    t_state, t_opts = solver.transpose(state, {})
    x = solver.compute(t_state, rhs, t_opts)[0]
    xd = jnp.linalg.solve(J.T, rhs)
    cond = float(jnp.linalg.cond(J))
    assert float(jnp.max(jnp.abs(x - xd)) / jnp.max(jnp.abs(xd))) <= 1e3 * cond * EPS
    scale = float(jnp.max(jnp.abs(J)))
    assert float(jnp.max(jnp.abs(J.T @ x - rhs))) <= 1e3 * EPS * scale * float(jnp.max(jnp.abs(x)))
    back = solver.compute(solver.transpose(t_state, {})[0], rhs, {})[0]
    np.testing.assert_array_equal(np.asarray(back), np.asarray(solver.compute(state, rhs, {})[0]))


@pytest.mark.slow
def test_reverse_mode_through_a_block_route_newton_equals_the_dense_route():
    """`jax.grad` of a functional of a ring solution (the sum of squares of `beta` at the
    nodes) in `beta_n`, through `optimistix.Newton` with the structured solver
    (the implicit function theorem's adjoint solve is `BlockShooting.transpose`), equals
    the same gradient with the dense LU: both differentiate the same converged solution
    (Newton to 1e-12), so they agree to ~1e-9 relative (the adjoint solves' round-off
    times the Jacobian's condition number, 1e4-1e5 here)."""
    import optimistix as optx

    sh = Shooting(num_segments=32)  # the default scene's
    p0 = RingParameters(155.0, 0.535, 0.18)
    z0 = sh.pack(solve_ring(p0, seed="ridge", n=2, amplitude=0.05, shooting=sh).nodes, p0)  # a buckled ring
    w = family_code("ridge")

    def functional(beta_n, solver):
        p = RingParameters(155.0, 0.535, beta_n)
        sol = optx.root_find(lambda z, _: shooting_residual(z, p, sh, w),
                             optx.Newton(rtol=1e-12, atol=1e-12, linear_solver=solver), z0, max_steps=30,
                             adjoint=optx.ImplicitAdjoint(linear_solver=solver))
        nodes = sh.unpack(sol.value, p).nodes
        return jnp.sum(nodes[:, st.BETA] ** 2)

    beta_n = jnp.asarray(0.181)
    g_block = float(jax.grad(functional)(beta_n, BlockShooting(32)))
    g_dense = float(jax.grad(functional)(beta_n, lx.LU()))
    print("grad block", g_block, "dense", g_dense)
    assert np.isfinite(g_block) and abs(g_block) > 0
    assert abs(g_block - g_dense) <= 1e-9 * abs(g_dense)


@pytest.mark.slow
def test_condensation_by_transition_products_fails_on_the_stiff_ring():
    """Single-shooting condensation (forward products of the transition matrices) is exact
    on a mild ring (Kr_bar = 1, 4 segments: equal to the dense solve to 1e-10) and loses
    every digit on the default scene's 32 segments (products ~e^{2.5 M}), where the
    structured QR agrees with the dense solve to round-off (previous test)."""
    for Kr_bar, M, bad in ((1.0, 4, False), (155.0, 32, True)):
        p, sh, z = _point(Kr_bar, 0.535, M, "ridge")
        _, mv, rmv = _linear_map(z, p, sh, "ridge")
        system = blocks_from_linear_map(mv, rmv, BlockLayout.from_sizes(M, z.shape[0]))
        rhs = jax.random.normal(jax.random.PRNGKey(1), z.shape)
        xd = jnp.linalg.solve(shooting_jacobian(z, p, sh, family_code("ridge")), rhs)
        err = float(jnp.max(jnp.abs(condensed_solve(system, rhs) - xd)) / jnp.max(jnp.abs(xd)))
        print(Kr_bar, M, "condensed error", err)
        assert (not err <= 1e-4) if bad else err <= 1e-10


def test_null_vector_and_bordered_system_at_a_branch_point():
    """At the closed-form n = 2 ridge threshold (a branch point of the circle, Kr_bar = 155,
    M = 32) the ridge family's Jacobian is singular (smallest singular value at round-off),
    and the bordered system of a fold / branch-point solve, `[[J, b], [c^T, 0]]`, is regular.
    The structured solve of it equals the dense one to round-off times its condition
    number, and its `v` is the null vector of the dense SVD (to 1e-8: the SVD's own accuracy
    is eps |J| / sigma_{N-1} ~ 1e-9 here)."""
    Kr_bar, beta0 = 155.0, 0.535
    p = RingParameters(Kr_bar, beta0, float(analysis.ridge_threshold(Kr_bar, beta0, 2)))
    sh = Shooting(num_segments=32)
    z = sh.pack(circle_nodes(p, sh), p)
    _, mv, _ = _linear_map(z, p, sh, "ridge")
    J = shooting_jacobian(z, p, sh, family_code("ridge"))
    _, S, Vt = jnp.linalg.svd(J)
    assert float(S[-1]) <= 1e-10 * float(S[0]) and float(S[-2]) >= 1e-7 * float(S[0])
    N = z.shape[0]
    kb, kc = jax.random.split(jax.random.PRNGKey(3))
    b, c = jax.random.normal(kb, (N,)), jax.random.normal(kc, (N,))

    def bordered(v):  # tail unknown tau, dense row c^T
        return jnp.concatenate([mv(v[:N]) + b * v[N], jnp.dot(c, v[:N])[None]])

    rmv_ = jax.linear_transpose(bordered, jax.ShapeDtypeStruct((N + 1,), z.dtype))
    rhs = jnp.zeros(N + 1).at[N].set(1.0)
    x, _ = block_solve(bordered, lambda u: rmv_(u)[0], rhs, 32)
    A = jnp.block([[J, b[:, None]], [c[None], jnp.zeros((1, 1))]])
    xd = jnp.linalg.solve(A, rhs)
    cond = float(jnp.linalg.cond(A))
    assert float(jnp.max(jnp.abs(x - xd)) / jnp.max(jnp.abs(xd))) <= 1e3 * cond * EPS
    v = x[:N] / jnp.linalg.norm(x[:N])
    v = v * jnp.sign(jnp.dot(v, Vt[-1]))
    assert float(jnp.max(jnp.abs(v - Vt[-1]))) <= 1e-8
    # tau ~ sigma_min / ((c . v)(u . b)): ~1e-13 here, against x of order 1
    assert abs(float(x[N])) <= 1e-8 * float(jnp.max(jnp.abs(x)))


def test_factorisation_memory_is_linear_in_the_segments():
    """The factorisation's arrays (shapes from `jax.eval_shape`, nothing computed) have a
    leading axis `M - 2` and trailing axes that do not depend on `M`: the bytes are an
    affine function of `M` (M = 64, 1024, 4096), 400 times less than the
    dense Jacobian at M = 4096 (69,624 unknowns: 39 GB)."""
    per = {}
    for M in (64, 1024, 4096):
        L = BlockLayout(M, 8, 1)
        m, q, f = 17, L.dense_rows, jax.ShapeDtypeStruct
        system = BlockSystem(f((m, 8), float), f((M - 2, m, m), float), f((M - 1, m, m), float),
                             f((M - 1, m, 1), float), f((q, 8), float), f((M - 1, q, m), float),
                             f((q, 1), float), L)
        fac = jax.eval_shape(factorise, system)
        for a in (fac.Q, fac.R, fac.P0, fac.Pn, fac.Pb, fac.Gp):
            assert a.shape[0] == M - 2 and max(a.shape[1:]) <= 2 * m + q
        nbytes = sum(np.prod(a.shape) * a.dtype.itemsize for a in jax.tree.leaves(fac))
        per[M] = nbytes
        if M == 4096:
            assert nbytes * 400 < L.size**2 * 8  # 94.6 MB against 38.8 GB
    # bytes = a + b M exactly: the same increment per segment over both intervals
    assert (per[4096] - per[1024]) / 3072 == (per[1024] - per[64]) / 960 > 0


def _threshold_check(Kr_bar, beta0=0.535):
    """The circle's singular points by the structured route (bisection of the Jacobian's
    determinant sign, ridge and centerline families, default segments) against the closed
    forms. Brackets: 0.15 of the gap to the n = 3 threshold on each side; the relaxed
    problems are also singular at half-integer wavenumbers (0.45 of that gap away)."""
    sh = Shooting(num_segments=default_num_segments(Kr_bar))
    for family, closed in (("ridge", analysis.ridge_threshold), ("centerline", analysis.centerline_threshold)):
        t2, t3 = float(closed(Kr_bar, beta0, 2)), float(closed(Kr_bar, beta0, 3))
        d = 0.15 * abs(t2 - t3)
        found = float(circle_singular_point(Kr_bar, beta0, t2 - d, t2 + d, shooting=sh, family=family))
        print(Kr_bar, family, sh.num_segments, "found", found, "closed form", t2, "error", found - t2)
        # measured: 1e-16 .. 1e-13 (Kr_bar = 155, 1e4); the bracket alone allows 0.15 gap
        assert abs(found - t2) <= 1e-9 * abs(t2)


@pytest.mark.slow
def test_stiff_ring_thresholds_by_the_structured_route_kr_1e4():
    """Kr_bar = 1e4: 256 segments (4344 unknowns), the n = 2 thresholds to 1e-9."""
    _threshold_check(1e4)


@pytest.mark.slow
def test_stiff_ring_thresholds_by_the_structured_route_kr_1e6():
    """Kr_bar = 1e6: 4096 segments (69,624 unknowns; a dense Jacobian would take 39 GB).
    Measured (ridge): 5.1e-13 from the closed form, 946 s on 2 cores under load."""
    _threshold_check(1e6)


@pytest.mark.slow
@pytest.mark.parametrize("Kr_bar", [1e4, 1e6])
def test_newton_on_a_perturbed_circle_of_a_stiff_ring(Kr_bar):
    """Newton with the structured solve (the `"auto"` route above 64 segments) from the
    circle plus 0.01 of the n = 2 ridge mode, 0.01 above the ridge threshold (the circle
    is the only solution nearby): back on the circle, `I_r` and `mu` at round-off."""
    beta_n = float(analysis.ridge_threshold(Kr_bar, 0.535, 2)) + 0.01
    sol = solve_ring(RingParameters(Kr_bar, 0.535, beta_n), seed="ridge", n=2, amplitude=0.01,
                     newton=NewtonOptions(linear_solver="auto"))
    assert sol.shooting.num_segments == default_num_segments(Kr_bar) > 64
    assert float(sol.residual_norm) <= 1e-10 and abs(float(sol.mu)) <= 1e-10 and float(sol.I_r) <= 1e-10


def test_bad_input_is_refused():
    """An unknown linear solver, a layout with fewer unknowns than nodes, an empty bracket."""
    with pytest.raises(ValueError, match="linear_solver must be one of"):
        NewtonOptions(linear_solver="qr")
    with pytest.raises(ValueError, match="fewer than the 32 segments' nodes"):
        BlockLayout.from_sizes(32, 100)
    with pytest.raises(ValueError, match="need lower < upper"):
        circle_singular_point(155.0, 0.535, 0.2, 0.1, shooting=Shooting())
    assert NewtonOptions().route(32) == "dense" and NewtonOptions().route(128) == "block"
    assert NewtonOptions(method="levenberg-marquardt", linear_solver="block").route(128) == "dense"
