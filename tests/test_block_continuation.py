"""The continuation on the structured route (`continuation.BlockJacobian`): the same
branch, tangents, folds and null vectors as the dense route, and branches of rings too
stiff for a dense Jacobian."""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ellipk

from bistrip_jax import analysis
from bistrip_jax.base_state import RingParameters
from bistrip_jax.model import state as st
from bistrip_jax.continuation import (RESULTS, BlockJacobian, BroydenCorrector, ChordCorrector, ContinuationProblem,
                                      DenseJacobian, NewtonSettings, PseudoArclength, StepControl, continue_branch,
                                      switch_branch)
from bistrip_jax.scenes import _ring as ring
from bistrip_jax.scenes._ring_diagram import DIAGRAM_SOLVERS
from bistrip_jax.solvers import Shooting
from bistrip_jax.solvers._block_linear import shooting_null_space
from bistrip_jax.solvers.shooting import circle_nodes, default_num_segments, family_code, shooting_jacobian

SCENE = dict(Kr_bar=155.0, beta0=0.535)
SH = Shooting(num_segments=16)


def _ridge_bp(sh=SH, linear_solver="dense"):
    p = RingParameters(beta_n=0.3, **SCENE)
    bp = next(b for b in ring.circle_bifurcations(p, sh, (0.1, 0.3), linear_solver=linear_solver)
              if b.family == "ridge")
    return p, bp


def _through_the_fold(linear_solver):
    """The ridge branch of the default scene on 16 Tsit5 segments through its fold: the
    generic driver on the ring's problem with a `mu` stop out of the way (this coarse
    discretisation has `|mu|` ~1e-4 at the fold; the fold of the discrete problem is
    still a fold)."""
    p, bp = _ridge_bp()
    problem = ring.ring_problem(p, SH, "ridge", mu_stop=1.0, linear_solver=linear_solver)
    # the chord corrector: its linear iterations are insensitive to the routes' round-off,
    # so both take the same steps; Broyden's (the default) next to the fold end at 1e-8 on
    # one iteration or the next depending on it (measured at one step: 11 Broyden steps on one
    # route, on the other a Broyden solve that failed and 4 Newton steps)
    # the fold located without the p tolerance: with it each route stops at its own first
    # probe within 1e-12 of the turn, whose tangent is the fold's null vector only to
    # ~sqrt(2 ptol / c) (measured 4.0e-6 between the routes, against 1e-6 asked below)
    alg = ring.default_algorithm(SH, max_points=14, steps=dict(ds_max=0.1, predictor="tangent"),
                                 detection=dict(branch_points=False, locate_ptol=0.0),
                                 corrector=ChordCorrector(max_steps=15))
    v, _ = ring.augmented_null_vector(bp, p, SH, "ridge", "dense")
    amp = ring.switch_amplitude(v, bp, p, SH, 0.05)
    return problem, switch_branch(problem, bp.u, bp.beta_n, v, alg, amp, tangent_old=bp.tangent)


@pytest.mark.slow  # two routes compiled and continued, 12 points each: ~2 min on 2 cores
def test_block_route_continuation_equals_the_dense_route_through_a_fold():
    """Same corrector iterations, same points (to 1e-12: round-off of two backward-stable
    solves, amplified by the bordered Jacobian's condition ~1e7 near the fold, gives
    ~1e-13 measured), same fold (located by the same probes) on both routes; the fold's
    null vectors from the tangent and the transposed structured solve are those of the
    dense SVD."""
    (pd, dense), (pb, block) = _through_the_fold("dense"), _through_the_fold("block")
    assert isinstance(pd.linear_algebra, DenseJacobian) and isinstance(pb.linear_algebra, BlockJacobian)
    assert dense.num_points == block.num_points >= 8
    np.testing.assert_array_equal(dense.newton_steps, block.newton_steps)
    assert np.max(np.abs(dense.p - block.p)) <= 1e-12
    assert np.max(np.abs(dense.u - block.u)) <= 1e-10
    fd, fb = dense.folds(), block.folds()
    assert len(fd) == len(fb) == 1 and fd[0].located and fb[0].located
    assert abs(fd[0].p - fb[0].p) <= 1e-12
    assert fb[0].null_dim == 1 and fb[0].singular_values.size == 0
    # the dense SVD's vectors of the smallest singular value (signs arbitrary; its null_dim
    # counts more below null_rtol = 1e-4 of the scale on this coarse mesh): the block route's
    # equal them to 1e-6
    # (the fold is located in arclength to locate_atol = 1e-6, so F_u there is singular to
    # ~1e-6 relative, and its null vectors are defined to that)
    for k in ("right_null_vectors", "left_null_vectors"):
        a, b = getattr(fd[0], k)[:, 0], getattr(fb[0], k)[:, 0]
        assert min(np.max(np.abs(a - b)), np.max(np.abs(a + b))) <= 1e-6, k


# the one-dimensional case compiles a second program (k is static) for the same algorithm:
# in the slow suite (the fast suite's elastica branch point checks one null vector too)
@pytest.mark.parametrize("family, k", [("none", 2), pytest.param("ridge", 1, marks=pytest.mark.slow)])
def test_block_null_space_equals_the_svd(family, k):
    """At the closed-form n = 2 ridge threshold (Kr_bar = 155, M = 16) the plain BVP's
    Jacobian has a two-dimensional null space (O(2)) and the ridge family's a one-dimensional
    one. Inverse subspace iteration with the structured QR gives the same null spaces as the
    SVD of the dense Jacobian, and the smallest non-null singular value within 10% (the
    power-iteration estimate of the largest one sets the scale; measured 0.3%). Tolerances:
    the null singular values are ~1e-13 of the largest at the closed-form threshold (the
    discrete problem's threshold is that close to it), against 2.4e-5 for the next one (1e-9
    allowed); the null subspaces agree to 1e-7 (another subspace would differ by O(1))."""
    p = RingParameters(beta_n=float(analysis.ridge_threshold(155.0, 0.535, 2)), **SCENE)
    z = SH.pack(circle_nodes(p, SH), p)
    J = np.asarray(shooting_jacobian(z, p, SH, family_code(family)))
    _, S, Vt = np.linalg.svd(J)
    Sb, Vb = (np.asarray(a) for a in shooting_null_space(z, p, SH, family_code(family), k))
    assert Sb.shape == (k + 1,) and Vb.shape == (z.shape[0], k)
    assert np.all(Sb[1:] <= 1e-9) and np.all(S[-k:] / S[0] <= 1e-9)
    assert abs(Sb[0] / (S[-k - 1] / S[0]) - 1.0) <= 0.1, (Sb, S[-k - 1:] / S[0])
    null = Vt[-k:].T
    # the same subspace: each block vector is in the span of the SVD's null vectors
    assert np.max(np.abs(null @ (null.T @ Vb) - Vb)) <= 1e-7


@pytest.mark.slow
def test_circle_branch_points_on_both_routes_are_the_same():
    """`circle_bifurcations` and the switching direction on the block route (no SVD) equal
    the dense route's: the same points and null-space dimensions, the same null vectors
    (to 1e-7: measured 1.5e-8, as in `test_block_null_space_equals_the_svd`)."""
    p = RingParameters(beta_n=0.3, **SCENE)
    dense = ring.circle_bifurcations(p, SH, (0.1, 0.6), linear_solver="dense")
    block = ring.circle_bifurcations(p, SH, (0.1, 0.6), linear_solver="block")
    assert [(b.beta_n, b.family, b.null_dim) for b in dense] == [(b.beta_n, b.family, b.null_dim) for b in block]
    assert [b.null_dim for b in dense] == [2, 2]
    for d, b in zip(dense, block):
        span = d.null_vectors @ np.linalg.lstsq(d.null_vectors, b.null_vectors, rcond=None)[0]
        assert np.max(np.abs(span - b.null_vectors)) <= 1e-7
        vd, _ = ring.augmented_null_vector(d, p, SH, d.family, "dense")
        vb, _ = ring.augmented_null_vector(b, p, SH, b.family, "block")
        assert min(np.max(np.abs(vd - vb)), np.max(np.abs(vd + vb))) <= 1e-7


def test_the_ring_problem_picks_its_route():
    """`ring_problem`'s `auto` route: dense on 16 segments, blocks on 128; an unknown
    route is refused with the choices."""
    p, _ = _ridge_bp()
    assert isinstance(ring.ring_problem(p, Shooting(num_segments=128), "ridge").linear_algebra, BlockJacobian)
    assert isinstance(ring.ring_problem(p, SH, "ridge").linear_algebra, DenseJacobian)
    with pytest.raises(ValueError, match="linear_solver must be one of"):
        ring.ring_problem(p, SH, "ridge", linear_solver="qr")


# --- branch points on the structured route: the Euler elastica by multiple shooting ---

#: segments, Tsit5 steps a segment: h = 1/64, the discrete buckling load within ~1e-9 of pi^2
ELASTICA_M, ELASTICA_STEPS = 8, 8


def _elastica_flow(Y, p):
    """One segment (length 1/M) of `theta'' + p sin(theta) = 0`, `Y = (theta, theta')`."""
    term = diffrax.ODETerm(lambda s, y, p: jnp.stack([y[1], -p * jnp.sin(y[0])]))
    h = 1.0 / ELASTICA_M
    sol = diffrax.diffeqsolve(term, diffrax.Tsit5(), 0.0, h, h / ELASTICA_STEPS, Y, args=p,
                              stepsize_controller=diffrax.ConstantStepSize(), adjoint=diffrax.ForwardMode(),
                              max_steps=ELASTICA_STEPS + 2)
    return sol.ys[-1]


@jax.custom_jvp
def _elastica_segment(Y, p):
    return _elastica_flow(Y, p)


@_elastica_segment.defjvp
def _elastica_segment_jvp(primals, tangents):
    """The segment's derivative as a matrix (`jax.jacfwd` through the solve), so its
    linearisation is a matrix product, which the block route's `jax.linear_transpose`
    can transpose (a linearised `while_loop` cannot be; the ring's flow does the same with
    its variational equations, `solvers.shooting.flow`)."""
    (Y, p), (dY, dp) = primals, tangents
    J = jax.jacfwd(lambda v: _elastica_flow(v[:2], v[2]))(jnp.concatenate([Y, p[None]]))
    return _elastica_flow(Y, p), J @ jnp.concatenate([dY, jnp.asarray(dp)[None]])


def elastica(u, p, args):
    """Multiple shooting of the elastica with `theta'(0) = theta'(1) = 0`, in the block
    layout (`head = 1`: `theta(0)`; `block = 2`: the other nodes; no tail but `p`): the
    continuity blocks, then `theta'(1)`. Trivial branch `theta = 0`; simple (pitchfork)
    branch points at `p = (k pi)^2`, mode `cos(k pi s)`; on the first buckled branch
    `p = 4 K(sin(theta(0) / 2))^2` (half a period of the pendulum on the unit length)."""
    nodes = jnp.concatenate([jnp.stack([u[0], 0.0]), u[1:]]).reshape(ELASTICA_M, 2)
    ends = jax.vmap(lambda Y: _elastica_segment(Y, p))(nodes)
    return jnp.concatenate([(ends[:-1] - nodes[1:]).ravel(), ends[-1, 1:]])


def _elastica_trivial_branch(linear_algebra):
    problem = ContinuationProblem(elastica, linear_algebra=linear_algebra)
    alg = PseudoArclength(newton=NewtonSettings(rtol=1e-12, atol=1e-12), steps=StepControl(ds=0.5, ds_max=1.0),
                          max_points=40)
    n = 1 + 2 * (ELASTICA_M - 1)
    return problem, alg, continue_branch(problem, jnp.zeros(n), 5.0, alg, p_bounds=(5.0, 15.0))


def test_block_route_locates_a_simple_branch_point_as_the_dense_route_does():
    """The elastica's trivial branch from p = 5 to 15 on both routes: one branch point,
    located at the same load (bisection of the determinant's sign on the block route, the
    golden search of sigma_min on the dense one), within the discretisation of pi^2, the
    null vector of `F_u` the sampled mode
    `(cos(pi s), -pi sin(pi s))` on both routes and the left null vector the dense SVD's
    (the block route's inverse iteration converges at once on a null space); the switch on
    the block route follows the buckled branch of the closed form."""
    runs = {name: _elastica_trivial_branch(la) for name, la in
            (("dense", DenseJacobian()), ("block", BlockJacobian(ELASTICA_M, head=1, block=2)))}
    bps = {}
    for name, (_, _, br) in runs.items():
        assert br.result == RESULTS.p_bound
        (bps[name],) = br.branch_points()
    d, b = bps["dense"], bps["block"]
    assert "det_sign" in b.detected_by and b.null_dim == 1 and d.null_dim == 1
    # pi^2 to the discretisation (Tsit5, h = 1/64: 6.7e-11 measured); the two routes' searches
    # (both to 1e-14 in arclength) 2e-14 apart measured
    assert abs(b.p - math.pi**2) <= 1e-9 and abs(b.p - d.p) <= 1e-10
    s = np.arange(ELASTICA_M) / ELASTICA_M
    mode = np.concatenate([[1.0], np.stack([np.cos(np.pi * s), -np.pi * np.sin(np.pi * s)], axis=1)[1:].ravel()])
    mode /= np.linalg.norm(mode)
    for v in (b.right_null_vectors[:, 0], d.right_null_vectors[:, 0]):
        # the discretisation (measured 3.5e-12 on both routes)
        assert min(np.max(np.abs(v - mode)), np.max(np.abs(v + mode))) <= 1e-9
    lb, ld = b.left_null_vectors[:, 0], d.left_null_vectors[:, 0]
    assert min(np.max(np.abs(lb - ld)), np.max(np.abs(lb + ld))) <= 1e-10  # measured 4.7e-16
    # the smallest singular value at the located point, over the largest: a null space
    # (measured 1.6e-16, the next 0.11)
    assert b.singular_values[-1] <= 1e-12 and b.singular_values[0] > 1e-2

    problem, alg, _ = runs["block"]
    v = b.right_null_vectors[:, 0] * np.sign(b.right_null_vectors[0, 0])
    new = switch_branch(problem, b.u, b.p, v, alg, 0.2, tangent_old=b.tangent, p_bounds=(5.0, 15.0),
                        max_points=8)
    assert new.num_points >= 5
    theta0, p = new.u[:, 0], new.p
    assert np.all(theta0 > 0.03)  # off the trivial branch (the first point at 0.037)
    # closed form p = 4 K(k)^2, k = sin(theta(0)/2); scipy's ellipk takes m = k^2 (measured
    # 1.3e-11 relative up to theta(0) = 0.96: the discretisation)
    np.testing.assert_allclose(p, 4.0 * ellipk(np.sin(theta0 / 2.0) ** 2) ** 2, rtol=1e-9)


def test_a_start_from_the_last_jacobian_on_the_block_route():
    """`Branch.last_jacobian` on the block route is the route's block system: a start solve
    from it (Broyden's corrector iterating with it, Newton as the fallback) lands where
    Newton's start does, from a guess off the elastica's trivial branch (both solve to
    1e-12 on an O(1) system: 1e-10 leaves a margin), and a Jacobian of the dense form is
    refused there."""
    problem = ContinuationProblem(elastica, linear_algebra=BlockJacobian(ELASTICA_M, head=1, block=2))
    alg = PseudoArclength(corrector=BroydenCorrector(), newton=NewtonSettings(rtol=1e-12, atol=1e-12),
                          steps=StepControl(ds=0.5, ds_max=1.0), max_points=4)
    n = 1 + 2 * (ELASTICA_M - 1)
    first = continue_branch(problem, jnp.zeros(n), 5.0, alg, p_bounds=(5.0, 15.0))
    assert first.num_points == 4 and first.p[-1] < math.pi**2  # still before the branch point
    J = first.last_jacobian
    assert jax.tree.structure(J) == jax.tree.structure(problem.linear_algebra.zeros(n + 1, jnp.float64))
    guess = first.u[-1] + 1e-3 * np.cos(np.arange(n))
    kw = dict(tangent0=first.tangents[-1], max_points=2, p_bounds=(5.0, 15.0))
    newton = continue_branch(problem, guess, first.p[-1], alg, **kw)
    broyden = continue_branch(problem, guess, first.p[-1], alg, jacobian0=J, **kw)
    assert newton.num_points == broyden.num_points == 2
    np.testing.assert_allclose(broyden.u, newton.u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(broyden.p, newton.p, rtol=0, atol=1e-10)
    assert np.max(np.abs(broyden.u[0])) <= 1e-10  # back on the trivial branch
    with pytest.raises(ValueError, match="jacobian0"):
        continue_branch(problem, guess, first.p[-1], alg, jacobian0=jnp.zeros((n, n + 1)), **kw)


def double_elastica(u, p, args):
    """Two uncoupled copies of :func:`elastica` in one block layout (`head = 2`:
    `theta_1(0), theta_2(0)`; `block = 4`; then `theta_1'(1), theta_2'(1)`): every load
    `(k pi)^2` is a double branch point of the trivial branch (the null space of `F_u` is
    the mode in either copy), where the bordered determinant's sign does not change."""
    nodes = jnp.concatenate([jnp.stack([u[0], 0.0, u[1], 0.0]), u[2:]]).reshape(ELASTICA_M, 4)
    ends = jax.vmap(lambda Y: jnp.concatenate([_elastica_segment(Y[:2], p), _elastica_segment(Y[2:], p)]))(nodes)
    return jnp.concatenate([(ends[:-1] - nodes[1:]).ravel(), ends[-1, 1::2]])


@pytest.mark.slow  # both routes of a doubled elastica compiled and continued: 75 s on 2 cores
def test_block_route_locates_a_double_branch_point_as_the_dense_route_does():
    """The trivial branch of two uncoupled elasticas from p = 5 to 15 on both routes: no
    sign change of the determinant, a dip of `sigma_min` at pi^2 on both, the block
    route's `sigma_min` (inverse iteration with the factorisation of a bordered matrix with
    the same singular values) equal to the dense SVD's at every point, and one double
    branch point (`null_dim = 2`) at the same load on both routes, its null space of `F_u`
    the sampled mode in either copy, its left null space the dense SVD's."""
    n = 2 + 4 * (ELASTICA_M - 1)
    runs = {}
    for name, la in (("dense", DenseJacobian()), ("block", BlockJacobian(ELASTICA_M, head=2, block=4))):
        problem = ContinuationProblem(double_elastica, linear_algebra=la)
        alg = PseudoArclength(newton=NewtonSettings(rtol=1e-12, atol=1e-12), steps=StepControl(ds=0.5, ds_max=1.0),
                              max_points=40)
        runs[name] = continue_branch(problem, jnp.zeros(n), 5.0, alg, p_bounds=(5.0, 15.0))
    d, b = runs["dense"], runs["block"]
    assert d.result == b.result == RESULTS.p_bound
    np.testing.assert_array_equal(b.p, d.p)  # the trivial branch: the same steps
    assert np.all(b.det_sign == b.det_sign[0]) and np.all(d.det_sign == d.det_sign[0])
    # two vectors of inverse iteration, four times, converge like (sigma_N / sigma_{N-2})^8
    # on the pair of equal smallest values (the copies): measured 5.1e-11 relative at worst
    np.testing.assert_allclose(b.sigma_min, d.sigma_min, rtol=1e-8)
    (pd,), (pb,) = d.branch_points(), b.branch_points()
    assert pd.detected_by == pb.detected_by == "sigma_min" and pd.null_dim == pb.null_dim == 2
    # pi^2 to the discretisation (6.7e-11, as for one elastica); the golden searches of the
    # two routes' sigma_min to locate_atol in arclength: 3.4e-14 apart measured
    assert abs(pb.p - math.pi**2) <= 1e-9 and abs(pb.p - pd.p) <= 1e-10
    s = np.arange(ELASTICA_M) / ELASTICA_M
    mode = np.stack([np.cos(np.pi * s), -np.pi * np.sin(np.pi * s)], axis=1)
    copies = np.zeros((n, 2))
    for k in range(2):
        nodes = np.zeros((ELASTICA_M, 4))
        nodes[:, 2 * k:2 * k + 2] = mode
        copies[:, k] = np.concatenate([nodes[0, ::2], nodes[1:].ravel()])
    copies, _ = np.linalg.qr(copies)
    for v in (pb.right_null_vectors, pd.right_null_vectors):
        assert v.shape == (n, 2)
        # the plane of the two copies of the mode, to the discretisation (3.4e-12 measured)
        assert np.max(np.abs(copies @ (copies.T @ v) - v)) <= 1e-9
    lb, ld = pb.left_null_vectors, pd.left_null_vectors
    assert lb.shape == ld.shape == (n, 2)
    assert np.max(np.abs(ld @ (ld.T @ lb) - lb)) <= 1e-10  # the same plane: 8.3e-16 measured
    # the located point's smallest singular values over the largest: two at round-off
    # (measured 2.2e-16, 1.3e-16; the next 0.11)
    assert np.all(pb.singular_values[1:] <= 1e-12) and pb.singular_values[0] > 1e-2


@pytest.mark.slow  # a Kr_bar = 2500 ring on the block route, two switches: 67 s on 2 cores
def test_a_stiff_switch_starts_at_the_basin_amplitude():
    """Kr_bar = 2500 on its default 128 segments (the block route): `follow_branch`'s
    default amplitude 0.05 lies outside the switch's basin (its first solve diverges,
    measured), and the retry at `basin_amplitude` = 0.05 x 155 / 2500 = 0.0031 starts the
    ridge branch: its first point lies that far from the branch point (weighted norm of
    the continuation) and the branch leaves the circle upwards with `|mu|` at round-off."""
    p = RingParameters(2500.0, 0.535, 0.3)
    sh = Shooting(num_segments=default_num_segments(2500.0))
    (bp,) = ring.circle_bifurcations(p, sh, (0.0, 1.0), ns=(2,), families=("ridge",))
    alg = ring.default_algorithm(sh, max_points=3, detection=dict(branch_points=False))
    br = ring.follow_branch(bp, p, sh, alg)
    assert len(br.beta_n) == 3, br.end_reason
    w = np.asarray(alg.weights_for(len(bp.u) + 1, jnp.float64))
    dx = np.concatenate([br.u[0] - bp.u, [br.beta_n[0] - bp.beta_n]])
    distance = float(np.sqrt(np.sum(w * dx**2)))
    assert 0.5 * ring.basin_amplitude(2500.0) <= distance <= 2.0 * ring.basin_amplitude(2500.0), distance
    assert np.all(np.diff(br.beta_n) > 0) and br.beta_n[0] > bp.beta_n
    assert np.max(np.abs(br.mu)) <= 1e-9  # measured 3.6e-13


def _stiff_ridge_branch(Kr_bar, amplitude, ds, points):
    """The ridge branch of a stiff ring on its default segments (the `"auto"` route: block),
    switched at the circle's branch point and followed `points` points in steps `ds`; with
    the mode amplitude `A` of each point (the cosine coefficient of `beta`'s mode 2 over
    the nodes, odd in the branch's amplitude) and the closed-form threshold."""
    sh = Shooting(num_segments=default_num_segments(Kr_bar), steps_per_segment=8, solver=DIAGRAM_SOLVERS["dopri8"]())
    p = RingParameters(Kr_bar, 0.535, 0.2)
    bp = next(b for b in ring.circle_bifurcations(p, sh, (0.1, 0.3), families=("ridge",)) if b.n == 2)
    thr = float(analysis.ridge_threshold(Kr_bar, 0.535, 2))
    assert isinstance(ring.ring_problem(p, sh, "ridge").linear_algebra, BlockJacobian)
    assert abs(bp.beta_n - thr) <= 1e-12
    alg = ring.default_algorithm(sh, max_points=points, steps=dict(ds=ds, ds_max=ds, ds_min=ds / 1e4),
                                 detection=dict(branch_points=False))
    br = ring.follow_branch(bp, p, sh, alg, amplitude=amplitude)
    assert len(br.beta_n) == points, br.end_reason
    M = sh.num_segments
    beta = np.stack([np.asarray(sh.unpack(jnp.asarray(u), p.replace(beta_n=b)).nodes[:, st.BETA])
                     for u, b in zip(br.u, br.beta_n)])
    A = 2.0 / M * beta @ np.cos(2 * 2 * np.pi * np.arange(M) / M)
    print(Kr_bar, repr(br.beta_n), repr(A), br.mu, br.newton_steps)
    assert np.all(np.abs(br.mu) < 1e-8) and np.all(br.I_c < 1e-10) and np.all(np.abs(A) > 0)
    return br, A, thr


@pytest.mark.slow  # 256 Dopri8 segments (4344 unknowns), 6 points: ~1 min on 2 cores
def test_stiff_ridge_branch_on_the_block_route_leaves_the_circle_at_the_closed_form_threshold():
    """Kr_bar = 1e4 on its default 256 segments, where `"auto"` takes the block route (a
    dense step would factorise 4344 x 4345 matrices): the circle's branch point from the
    block null space, the ridge branch switched and followed in short steps (amplitude
    0.001: the Newton basin of the switch shrinks as the ridge stiffens, about like
    `1 / Kr_bar`; 0.01 diverges, measured), then the pitchfork `beta_n - beta_c = a A^2 +
    b A^4 + ...` fitted to the points (`A` 6e-4 .. 1.2e-3: the stiff ridge's series in
    `A^2` has large coefficients) and extrapolated to `A = 0` approaches the closed-form
    threshold as the fit's degree grows, to 5e-7 at degree 3; `mu ~ 0` and `I_c = 0` (the
    ridge branch stays planar)."""
    br, A, thr = _stiff_ridge_branch(1e4, amplitude=0.001, ds=5e-4, points=6)
    errors = [abs(float(np.polyfit(A**2, br.beta_n, d)[-1]) - thr) for d in (1, 2, 3)]
    # measured 6.9e-6, 7.6e-7, 1.4e-7: each further term of the series in A^2 gains
    assert errors[0] > errors[1] > errors[2] and errors[2] < 5e-7, (errors, br.beta_n, A)


@pytest.mark.slow  # 4096 Dopri8 segments (69,624 unknowns), 4 points: ~4 min on 2 cores, 2 GB
def test_ridge_branch_of_kr_1e6_on_the_block_route():
    """Kr_bar = 1e6 (4096 segments; a dense Jacobian would take 39 GB, and the dense route
    refuses it): the ridge branch switched and continued four points on the block route
    (amplitude 1e-5, steps 1e-5: the `1 / Kr_bar` scaling of the switch's basin; 1e-4 ..
    2e-3 diverge, measured), every point a true solution (`|mu| < 1e-8`, `I_c = 0`), the
    branch leaving the circle on the side the closed forms predict (`beta_n` above the
    threshold and growing with `A^2`), and its linear extrapolation in `A^2` to `A = 0`
    at least 5 times closer to the closed-form threshold than the nearest point (measured:
    5.8e-8 against 7.7e-7, with `A` 5.8e-6 .. 1.2e-5; the series in `A^2` has a coefficient
    ~2e4 here, 100 times the one at `Kr_bar = 1e4`)."""
    br, A, thr = _stiff_ridge_branch(1e6, amplitude=1e-5, ds=1e-5, points=4)
    assert np.all(br.beta_n > thr) and np.all(np.diff(br.beta_n) > 0) and np.all(np.diff(A**2) > 0)
    beta_c = float(np.polyfit(A**2, br.beta_n, 1)[-1])
    assert abs(beta_c - thr) <= 0.2 * (br.beta_n[0] - thr), (beta_c, thr, br.beta_n, A)
