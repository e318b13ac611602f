"""The adaptive shooting mesh (`solvers/_mesh.py`, `Shooting.lengths`,
`scenes.ring.follow_branch(mesh=...)`; docs/numerics.md, *An adaptive mesh*)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import RingParameters, Shooting, solve_ring
from bistrip_jax.base_state._params import RING_LENGTH
from bistrip_jax.model import state as st
from bistrip_jax.solvers import MeshAdaptation
from bistrip_jax.solvers._mesh import (
    adapted_lengths,
    equidistribute,
    states_at,
    transfer,
    uniform_lengths,
    with_lengths,
)
from bistrip_jax.solvers.shooting import state_scale as postprocess_scale
from bistrip_jax.solvers.shooting import circle_nodes, family_code, segment_starts, shooting_residual
from bistrip_jax.solvers._solve import mode_guess

SH = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8())
P = RingParameters(155.0, 0.535, 0.18)


def _lengths(seed=0, spread=0.6):
    ell = 1.0 + spread * np.random.default_rng(seed).uniform(-1, 1, SH.num_segments)
    return ell * SH.num_segments / ell.sum()


def test_uniform_lengths_reproduce_the_uniform_residual():
    """`lengths = ones` is the uniform mesh itself: the same residual to the last bit (the
    time rescaling multiplies by 1.0), at a point off every solution."""
    z = SH.pack(mode_guess(P, SH, "ridge", 2, 0.2), P, 1e-3)
    w = family_code("ridge")
    r0 = shooting_residual(z, P, SH, w)
    r1 = shooting_residual(z, P, with_lengths(SH, uniform_lengths(SH.num_segments)), w)
    assert float(jnp.max(jnp.abs(r0))) > 1e-3  # not a solution: the check sees the flow
    np.testing.assert_array_equal(np.asarray(r0), np.asarray(r1))


def test_circle_solves_the_bvp_on_any_mesh():
    """The circle is an exact solution, so on a non-uniform mesh (lengths 0.4-1.6, nodes at
    `segment_starts`) the residual is the integration error only: <= 1e-10 (Dopri8, 8 steps
    on segments up to 1.6 L/32, measured 1e-12); with the nodes of the uniform mesh instead
    it is O(1): the lengths are used."""
    sh = with_lengths(SH, _lengths())
    z = sh.pack(circle_nodes(P, sh), P)
    assert float(jnp.max(jnp.abs(shooting_residual(z, P, sh, family_code("none"))))) < 1e-10
    z_wrong = sh.pack(circle_nodes(P, SH), P)
    assert float(jnp.max(jnp.abs(shooting_residual(z_wrong, P, sh, family_code("none"))))) > 1e-2
    np.testing.assert_allclose(segment_starts(sh)[1:], RING_LENGTH / 32 * np.cumsum(_lengths())[:-1], rtol=1e-14)


def test_equidistribution_puts_equal_shares_in_every_segment():
    """For `w(s) = 1 + 4 cos^2(s)^4` (closed-form integral) the segments of
    `equidistribute` each hold `1/M` of `int (w + floor <w>) ds`: checked by an independent
    fine quadrature, to 1e-4 (the trapezoid rule on 2048 samples; the linear inverse)."""
    s = np.linspace(0, RING_LENGTH, 2048, endpoint=False)
    w = 1 + 4 * np.cos(s) ** 8
    ell = np.asarray(equidistribute(jnp.asarray(s), jnp.asarray(w), 16, 0.5))
    assert abs(ell.sum() - 16) < 1e-12 and ell.min() > 0
    bounds = np.concatenate([[0], np.cumsum(ell) * RING_LENGTH / 16])
    fine = np.linspace(0, RING_LENGTH, 200001)
    v = 1 + 4 * np.cos(fine) ** 8 + 0.5 * (1 + 4 * 35 / 128)  # <cos^8> = 35/128
    W = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(fine))])
    shares = np.diff(np.interp(bounds, fine, W)) / W[-1]
    np.testing.assert_allclose(shares, 1 / 16, atol=1e-4)
    # the floor bounds the longest segment by (1 + c) / c uniform lengths
    assert ell.max() <= 3.0


def test_states_at_the_nodes_are_the_nodes():
    """`states_at` at the segment starts returns the nodes bit for bit (distance 0), and at
    each segment's midpoint the dense output of that segment (`integrate_dense`: the first
    half on 4 steps, against 8 here; Dopri8 on a circle plus a mode: equal to 1e-9)."""
    sh = with_lengths(SH, _lengths(1))
    nodes = mode_guess(P, sh, "ridge", 2, 0.2)
    np.testing.assert_array_equal(np.asarray(states_at(sh, nodes, P, segment_starts(sh))), np.asarray(nodes))
    mid = jax.vmap(lambda X, ell: sh.integrate_dense(X, (P.kappa_g, P.ridge), 2, length=ell))(nodes, sh.lengths)[:, 1]
    s_mid = segment_starts(sh) + 0.5 * sh.lengths * RING_LENGTH / 32
    got = np.asarray(states_at(sh, nodes, P, s_mid))
    scale = np.asarray(postprocess_scale(P))
    np.testing.assert_allclose(got / scale, np.asarray(mid) / scale, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def ridge_point():
    """A ridge solution of the default scene at beta_n = 0.18 (uniform mesh, Dopri8 32 x 8)."""
    sol = solve_ring(P, seed="ridge", family="ridge", shooting=SH, amplitude=0.04)
    assert sol.converged and float(np.ptp(sol.X[:, st.BETA])) > 0.05  # buckled, not the circle
    return sol


@pytest.mark.parametrize("mesh", [pytest.param("beta", marks=pytest.mark.slow), "random"])
def test_transfer_then_newton_gives_the_uniform_solution(ridge_point, mesh):
    """A solution carried over to another mesh (the `|beta''|^(1/2)` equidistribution of
    this point, or random lengths 0.5-1.5) has a small residual (the two meshes'
    integration errors, <= 1e-5), Newton removes it (<= 1e-9), and the solution is the
    uniform mesh's to 1e-8 in `I_r` and in beta on the uniform grid (the discretisation
    errors of Dopri8 32 x 8 at this point are ~1e-10: docs/numerics.md)."""
    z = ridge_point.z
    if mesh == "beta":
        ell = adapted_lengths(z, P, SH, MeshAdaptation(kind="beta"))
    else:
        ell = jnp.asarray(_lengths(2, 0.5))
    assert float(jnp.max(jnp.abs(jnp.log(ell)))) > 0.2  # the mesh does move
    sh = with_lengths(SH, ell)
    z2 = transfer(z, P, SH, sh)
    r = float(jnp.max(jnp.abs(shooting_residual(z2, P, sh, family_code("ridge")))))
    assert r < 1e-5
    sol = solve_ring(P, sh.unpack(z2, P).nodes, family="ridge", shooting=sh)
    assert sol.converged and sol.residual_norm < 1e-9
    assert abs(float(sol.I_r - ridge_point.I_r)) < 1e-8
    np.testing.assert_allclose(sol.X[:, st.BETA], ridge_point.X[:, st.BETA], atol=1e-8)


@pytest.mark.slow
def test_adaptive_ridge_branch_reaches_the_model_edge():
    """The default diagram's discretisation with the adaptive mesh follows the default
    scene's ridge branch n = 2 to the model's edge: the end reason says so with the last
    point's beta_n and beta_min (measured: beta_n = -0.126912, beta_min = 8.3e-4 <
    BETA_EDGE, 85 points, largest |mu| 2.0e-8), the fold is the uniform 32 x 64 mesh's
    (0.19560871087; uniform 32 x 8: 0.19560871068) and the points of the
    smooth part before the fold are those of the uniform mesh to 1e-8 in I_r (the uniform
    Dopri8 32 x 8 points agree with 32 x 64 to 1e-9 there: docs/numerics.md)."""
    from bistrip_jax import circle_bifurcations, default_algorithm, follow_branch
    from bistrip_jax.solvers._solve import BETA_EDGE

    p = RingParameters(155.0, 0.535, 0.0)
    fine = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8(), pieces=4)
    bp = next(b for b in circle_bifurcations(p, SH, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
    alg = default_algorithm(SH, detection=dict(branch_points=False), max_points=200)
    br = follow_branch(bp, p, SH, alg, refine=fine, mesh=MeshAdaptation(), beta_n_bounds=(-0.2, 1.5))
    assert "model's edge" in br.end_reason and f"beta_n = {float(br.beta_n[-1]):.6f}" in br.end_reason
    assert float(br.beta_min[-1]) < 2 * BETA_EDGE and float(br.beta_n[-1]) < -0.1
    assert len(br.folds) == 1 and abs(br.folds[0] - 0.19560871087) < 1e-9
    assert np.max(np.abs(br.mu)) < 1e-6
    assert br.lengths is not None and br.lengths.shape == (len(br.beta_n), 32)
    # the smooth part: each adaptive point before the fold re-solved on the uniform mesh
    for k in np.flatnonzero(np.arange(len(br.beta_n)) < np.argmax(br.beta_n))[::3]:
        pk = p.replace(beta_n=float(br.beta_n[k]))
        sh_k = br.shooting_of(int(k), SH, fine)
        z_u = transfer(jnp.asarray(br.u[k]), pk, sh_k, SH)
        sol = solve_ring(pk, SH.unpack(z_u, pk).nodes, family="ridge", shooting=SH)
        assert sol.converged and abs(float(sol.I_r) - float(br.I_r[k])) < 1e-8


def test_bad_meshes_are_refused():
    """Lengths of the wrong shape, non-positive, or not summing to M raise ValueError, and
    so do bad adaptation settings."""
    for bad in (np.ones(31), np.r_[np.ones(31) * 32 / 31, 0.0], np.ones(32) * 1.1):
        with pytest.raises(ValueError, match="lengths must be 32 finite values > 0 summing to"):
            Shooting(num_segments=32, lengths=bad)
    with pytest.raises(ValueError, match="kind must be"):
        MeshAdaptation(kind="arclength")
    with pytest.raises(ValueError, match="floor must be"):
        MeshAdaptation(floor=0.0)


def test_branch_records_carry_their_meshes():
    """A branch on an adaptive mesh writes each point's lengths and reads them back, and
    `shooting_of` gives each point its discretisation; a uniform branch writes none."""
    from bistrip_jax import RingBranch

    e = np.linspace(0.0, 1.0, 3)
    common = dict(family="ridge", n=2, bifurcation=0.1775, beta_n=e, u=np.zeros((3, 5)), I_r=e, I_c=e, energy=e,
                  beta_min=e, mu=e, s=e, beta=np.zeros((3, 3)), folds=[], end_reason="max points",
                  newton_steps=np.ones(3), covered_circles=[], refined=[0, 0, 1])
    ell = np.stack([np.ones(32), _lengths(3), _lengths(4)])
    b = RingBranch(lengths=ell, **common)
    arrays, meta = b.to_record()
    c = RingBranch.from_record(arrays, meta)
    np.testing.assert_array_equal(c.lengths, ell)
    fine = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8(), pieces=4)
    sh2 = c.shooting_of(2, SH, fine)
    assert int(sh2.pieces) == 4 and np.array_equal(np.asarray(sh2.lengths), ell[2])
    assert "lengths" not in RingBranch(**common).to_record()[0]
    assert RingBranch(**common).shooting_of(2, SH, fine) is fine


def _edge_crossing(segments):
    """`beta_n` where `beta_min` crosses BETA_EDGE on the adaptive Dopri8 `segments` x 8
    branch (log beta_min linear between its last two points)."""
    from bistrip_jax import circle_bifurcations, default_algorithm, follow_branch
    from bistrip_jax.solvers._solve import BETA_EDGE

    p = RingParameters(155.0, 0.535, 0.0)
    sh = Shooting(num_segments=segments, steps_per_segment=8, solver=diffrax.Dopri8())
    fine = Shooting(num_segments=segments, steps_per_segment=8, solver=diffrax.Dopri8(), pieces=4)
    bp = next(b for b in circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
    br = follow_branch(bp, p, sh, default_algorithm(sh, detection=dict(branch_points=False), max_points=200),
                       refine=fine, mesh=MeshAdaptation(), beta_n_bounds=(-0.2, 1.5))
    lb = np.log(br.beta_min[-2:])
    assert lb[-1] < np.log(BETA_EDGE) < lb[0], br.end_reason
    return float(np.interp(np.log(BETA_EDGE), lb[::-1], br.beta_n[-2:][::-1]))


@pytest.mark.slow
def test_the_end_of_the_branch_converges_as_the_mesh_is_refined():
    """Where beta_min crosses BETA_EDGE: 32 and 64 adaptive segments agree to 1e-4 in
    beta_n, the accuracy of the linear interpolation between points 0.005-0.008 apart
    (docs/numerics.md).  Measured: 32 segments -0.121169 and, in another environment
    (the same package versions, another machine) whose round-off took the re-meshing along
    another path, -0.121122 (82 points instead of 85); 64 segments -0.121180 and
    -0.121177."""
    assert abs(_edge_crossing(32) - _edge_crossing(64)) < 1e-4
