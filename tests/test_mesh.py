"""The adaptive shooting mesh (`solvers/mesh.py`, `Shooting.lengths`,
`scenes.ring.follow_branch(mesh=...)`; docs/numerics.md, *An adaptive mesh*)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import RingParameters, Shooting, solve_ring
from bistrip_jax.base_state.params import RING_LENGTH
from bistrip_jax.model import state as st
from bistrip_jax.solvers import MeshAdaptation
from bistrip_jax.solvers.mesh import (
    adapted_lengths,
    equidistribute,
    states_at,
    transfer,
    uniform_lengths,
    with_lengths,
)
from bistrip_jax.solvers.shooting import state_scale as postprocess_scale
from bistrip_jax.solvers.shooting import circle_nodes, family_code, segment_starts, shooting_residual
from bistrip_jax.solvers.solve import mode_guess

SH = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8())
P = RingParameters(155.0, 0.535, 0.19)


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
    """A ridge solution of the default scene at beta_n = 0.19 (uniform mesh, Dopri8 32 x 8)."""
    sol = solve_ring(P, seed="ridge", family="ridge", shooting=SH, amplitude=0.3)
    assert sol.converged and float(np.ptp(sol.X[:, st.BETA])) > 0.1  # buckled, not the circle
    return sol


@pytest.mark.parametrize("kind", ["error", "beta"])
def test_transfer_then_newton_gives_the_uniform_solution(ridge_point, kind):
    """A solution carried over to the adapted mesh has a small residual (the two meshes'
    integration errors, <= 1e-5), Newton removes it (<= 1e-9), and the solution is the
    uniform mesh's to 1e-8 in `I_r` and in beta on the uniform grid (the two discretisation
    errors of Dopri8 32 x 8 at this point, ~1e-9: docs/numerics.md)."""
    z = ridge_point.z
    ell = adapted_lengths(z, P, SH, MeshAdaptation(kind=kind))
    assert float(jnp.max(jnp.abs(jnp.log(ell)))) > 0.05  # the mesh does move
    sh = with_lengths(SH, ell)
    z2 = transfer(z, P, SH, sh)
    r = float(jnp.max(jnp.abs(shooting_residual(z2, P, sh, family_code("ridge")))))
    assert r < 1e-5
    sol = solve_ring(P, sh.unpack(z2, P).nodes, family="ridge", shooting=sh)
    assert sol.converged and sol.residual_norm < 1e-9
    assert abs(float(sol.I_r - ridge_point.I_r)) < 1e-8
    np.testing.assert_allclose(sol.X[:, st.BETA], ridge_point.X[:, st.BETA], atol=1e-8)
