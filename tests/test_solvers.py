"""The 17-dim ODE and its periodic BVP by multiple shooting (sec. 7)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import analysis, model
from bistrip_jax.base_state import RingParameters, circular_state
from bistrip_jax.model import state as st
from bistrip_jax.solvers import (
    RESULTS,
    NewtonOptions,
    Shooting,
    phi,
    phi_unchecked,
    shooting_jacobian,
    solution_derivatives,
    solve_ring,
)
from bistrip_jax.solvers import _solve as solve_module
from bistrip_jax.solvers.shooting import (
    FREE0,
    ShootingUnknowns,
    circle_nodes,
    family_code,
    join_point,
    split_point,
    state_scale,
)
from scipy.optimize import minimize_scalar

from .helpers import DEFAULT_SCENE, OTHER_SCENE

SH = Shooting(num_segments=32, steps_per_segment=8)
DEFAULT = RingParameters(beta_n=0.4, **DEFAULT_SCENE)


def test_phi_at_circle_is_the_circles_derivative():
    """R' = D_III, D' = Omega x D, and beta'' = Omega_III' = Lambda_+-' = 0 on the circle."""
    for s in [0.0, 1.3, 4.0]:
        X = circular_state(s, 155.0, 0.535, 0.3)
        dX = jax.jit(phi)(X, DEFAULT.kappa_g, model.LinearRidge(Kr=155.0, beta_n=0.3))
        exact = jax.jacfwd(lambda s: circular_state(s, 155.0, 0.535, 0.3))(s)
        # closed form vs one jacfwd + 4x4 solve with O(100) entries: round-off ~1e-13
        np.testing.assert_allclose(dX, exact, atol=1e-12)


def _trajectory():
    """A non-circular trajectory: circle at s = 0 with beta, beta', Omega_III, Lambda_-
    kicked, integrated over s in [0, 0.3] (short: the dynamics grows like e^(12 s))."""
    p = RingParameters(155.0, 0.535, 0.25)
    X0 = circular_state(0.0, 155.0, 0.535, 0.25)
    X0 = X0.at[st.BETA].add(0.03).at[st.BETA_P].set(0.1).at[st.OMEGA_III].set(0.05).at[st.LAMBDA_M].set(0.2)
    X0 = X0.at[st.N].set(jnp.array([0.3, -0.2, 0.1]))
    ts = jnp.linspace(0.0, 0.3, 61)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda s, X, a: phi_unchecked(X, *a)), diffrax.Dopri8(), 0.0, 0.3, 1e-3, X0,
        args=(p.kappa_g, p.ridge), stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-12),
        saveat=diffrax.SaveAt(ts=ts, dense=True),
    )
    return p, sol


def test_phi_agrees_with_finite_differences_of_the_balance_laws():
    """Along a non-circular solution of X' = Phi(X), the balance equations written with
    the constitutive law and central finite differences in s hold: an independent route
    (no 4x4 solve, no jacfwd of the law)."""
    p, sol = _trajectory()
    kg = p.kappa_g

    def fields(s):
        x = st.unpack(sol.evaluate(s))
        Om2 = model.omega_II_from_beta(x.beta, kg)
        law = model.constitutive_law(x.beta, x.beta_p, Om2, x.Omega_III, x.Lambda_p, x.Lambda_m)
        frame = jnp.stack([jnp.cross(x.D_II, x.D_III), x.D_II, x.D_III])
        return x, law.M @ frame, law.Delta, Om2

    h = 1e-4
    for s in [0.05, 0.15, 0.25]:
        x, M, Delta, Om2 = fields(s)
        dM = (fields(s + h)[1] - fields(s - h)[1]) / (2 * h)
        dD3 = (fields(s + h)[2][2] - fields(s - h)[2][2]) / (2 * h)
        dbeta = (fields(s + h)[0].beta - fields(s - h)[0].beta) / (2 * h)
        # central differences of size h = 1e-4 on moments of size ~100: truncation
        # O(h^2 M''') ~ 1e-6, round-off ~1e-12/h ~ 1e-8
        scale = 1 + float(jnp.max(jnp.abs(M)))
        np.testing.assert_allclose(dM + jnp.cross(x.D_III, x.N), 0.0, atol=1e-6 * scale)
        ridge_res = dD3 - Delta[0] * Om2 - p.ridge.moment(2 * x.beta)
        assert abs(ridge_res) < 1e-6 * scale
        assert abs(dbeta - x.beta_p) < 1e-7


def test_integration_around_the_circle_closes_and_converges():
    """Integrate X0(0) over L = 2 pi (adaptive Dopri5); the gap to X0(0) falls as rtol
    tightens: at least 30x over a 1000x tighter tolerance (5th order: ~250x expected)."""
    p = RingParameters(155.0, 0.535, 0.3)
    X0 = circular_state(0.0, 155.0, 0.535, 0.3)
    gaps = []
    for rtol in [1e-5, 1e-8]:
        sh = Shooting(num_segments=2, solver=diffrax.Dopri5(), rtol=rtol, atol=rtol)
        X = sh.integrate(sh.integrate(X0, (p.kappa_g, p.ridge)), (p.kappa_g, p.ridge))
        gaps.append(float(jnp.max(jnp.abs(X - X0))))
    assert gaps[1] < 1e-6 and gaps[0] / gaps[1] > 30, gaps


@pytest.mark.slow  # the implicit solver compiled: ~20 s on 2 cores
def test_kvaerno5_fixed_steps_match_dopri8_on_a_segment():
    """The implicit solver on fixed steps (its stage equations at IMPLICIT_STAGE_TOL):
    one segment off the circle, 64 Kvaerno5 steps against adaptive Dopri8 at rtol 1e-13.
    Kvaerno5 is 5th order with h = 2 pi / 32 / 64 = 3e-3: its error is far below 1e-10
    (measured 9e-14)."""
    p = RingParameters(155.0, 0.535, 0.18)
    X0 = circular_state(0.0, 155.0, 0.535, 0.18).at[st.BETA].add(0.02).at[st.BETA_P].add(0.01)
    args = (p.kappa_g, p.ridge)
    ref = Shooting(num_segments=32, solver=diffrax.Dopri8(), rtol=1e-13, atol=1e-13).integrate(X0, args)
    X = Shooting(num_segments=32, steps_per_segment=64, solver=diffrax.Kvaerno5()).integrate(X0, args)
    assert float(jnp.max(jnp.abs(X - ref))) < 1e-10


@pytest.mark.parametrize("solver, steps", [(diffrax.Tsit5, 8), pytest.param(diffrax.Dopri8, 2, marks=pytest.mark.slow)])
def test_variational_jacobians_equal_forward_mode_through_the_solve(solver, steps):
    """The segment Jacobians the shooting uses (the variational equations on the same
    explicit Runge-Kutta steps) against `jax.jacfwd` through `diffrax.diffeqsolve`, at the
    nodes of a buckled ridge solution, with respect to the start state and the ODE's
    arguments: a Runge-Kutta method's derivative is the method applied to the variational
    system, so they agree to round-off (measured 7e-16-2e-15 relative)."""
    from jax.flatten_util import ravel_pytree

    from bistrip_jax.solvers.shooting import _ends_and_jacobians, ode_args

    p = RingParameters(beta_n=0.18, **DEFAULT_SCENE)
    sh = Shooting(num_segments=32, steps_per_segment=steps, solver=solver())
    assert sh.variational and not Shooting(rtol=1e-6, atol=1e-8).variational
    nodes = solve_ring(p, seed="ridge", amplitude=0.05, shooting=sh).nodes
    args = ode_args(p)
    theta, unravel = ravel_pytree(args)

    def by_jacfwd(X):
        return jax.jacfwd(lambda v: sh.integrate(v[:17], unravel(v[17:])))(jnp.concatenate([X, theta]))

    J_ref = jax.vmap(by_jacfwd)(nodes)
    ends, J = _ends_and_jacobians(sh, nodes, args)
    assert J.shape == J_ref.shape == (32, 17, 17 + theta.shape[0])
    assert float(jnp.max(jnp.abs(J - J_ref)) / jnp.max(jnp.abs(J_ref))) < 1e-13
    assert float(jnp.max(jnp.abs(ends - jax.vmap(lambda X: sh.integrate(X, args))(nodes)))) < 1e-12


@pytest.mark.parametrize("solver", [pytest.param(diffrax.Dopri8, marks=pytest.mark.slow), diffrax.Tsit5])
def test_pieces_equal_the_same_steps_in_one_solve_and_share_one_program(solver):
    """`Shooting(pieces=k)`: each segment as k pieces of `steps_per_segment` steps, in a
    rescaled time.  The ends and the variational Jacobians equal those of one solve on
    `k * steps_per_segment` steps (the same Runge-Kutta steps; round-off only, 1e-13
    relative allowed for the Jacobian, whose entries reach ~1e3), and a jitted function
    of the discretisation traces once for every `pieces` (it is a traced value)."""
    import equinox as eqx
    from jax.flatten_util import ravel_pytree

    from bistrip_jax.solvers.shooting import _ends_and_jacobians, ode_args

    p = RingParameters(beta_n=0.18, **DEFAULT_SCENE)
    nodes = solve_ring(p, seed="ridge", amplitude=0.05, shooting=SH).nodes
    args = ode_args(p)
    pieces = Shooting(num_segments=32, steps_per_segment=2, solver=solver(), pieces=4)
    whole = Shooting(num_segments=32, steps_per_segment=8, solver=solver())
    assert pieces.steps_total == whole.steps_total == 8
    e1, J1 = _ends_and_jacobians(pieces, nodes, args)
    e2, J2 = _ends_and_jacobians(whole, nodes, args)
    assert float(jnp.max(jnp.abs(e1 - e2))) < 1e-12
    assert float(jnp.max(jnp.abs(J1 - J2)) / jnp.max(jnp.abs(J2))) < 1e-13
    # the variational route equals forward mode through the pieces' loop
    theta, unravel = ravel_pytree(args)
    ref = jax.jacfwd(lambda v: pieces.integrate(v[:17], unravel(v[17:])))(jnp.concatenate([nodes[3], theta]))
    assert float(jnp.max(jnp.abs(J1[3] - ref)) / jnp.max(jnp.abs(ref))) < 1e-13
    traces = []

    @eqx.filter_jit
    def ends(sh, X):
        traces.append(1)
        return sh.integrate(X, args)

    for k in (1, 2, 4):
        ends(eqx.tree_at(lambda s: s.pieces, pieces, jnp.asarray(k)), nodes[0])
    assert len(traces) == 1
    assert len({pieces, Shooting(num_segments=32, steps_per_segment=2, solver=solver(), pieces=4)}) == 1


def test_segments_integrated_as_one_system_equal_one_solve_per_segment():
    """`Shooting.integrate_segments` (the residual's and Jacobian's route on fixed explicit
    steps: all segments as one stacked ODE) against one `integrate` per segment under
    `jax.vmap` and `jax.jacfwd` through it, on a non-uniform mesh in 2 pieces: each segment
    takes the same steps and stages either way, so they agree to round-off (1e-13
    relative; the Jacobian's entries reach ~1e3). Adaptive steps are refused."""
    p = RingParameters(beta_n=0.18, **DEFAULT_SCENE)
    nodes = solve_ring(p, seed="ridge", amplitude=0.05, shooting=SH).nodes
    from jax.flatten_util import ravel_pytree

    from bistrip_jax.solvers.shooting import ode_args

    args = ode_args(p)
    ell = 1.0 + 0.5 * np.cos(np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False))
    sh = Shooting(num_segments=32, steps_per_segment=4, pieces=2, lengths=ell * 32 / ell.sum())
    ends = sh.integrate_segments(nodes, args, sh.lengths)
    ends_j, J = sh.integrate_segments(nodes, args, sh.lengths, jacobian=True)
    ref = jax.vmap(lambda X, l: sh.integrate(X, args, length=l))(nodes, sh.lengths)
    theta, unravel = ravel_pytree(args)
    ref_J = jax.vmap(lambda X, l: jax.jacfwd(lambda v: sh.integrate(v[:17], unravel(v[17:]), length=l))(
        jnp.concatenate([X, theta])))(nodes, sh.lengths)
    assert float(jnp.max(jnp.abs(ends - ref))) < 1e-13 and float(jnp.max(jnp.abs(ends_j - ref))) < 1e-13
    assert float(jnp.max(jnp.abs(J - ref_J)) / jnp.max(jnp.abs(ref_J))) < 1e-13
    # the dense output (postprocess.dense_states' route) likewise, 4 points a segment
    dense = sh.integrate_dense_segments(nodes, args, 4, sh.lengths)
    ref_d = jax.vmap(lambda X, l: sh.integrate_dense(X, args, 4, length=l))(nodes, sh.lengths)
    assert dense.shape == ref_d.shape == (32, 4, 17) and float(jnp.max(jnp.abs(dense - ref_d))) < 1e-13
    with pytest.raises(ValueError, match="fixed steps of an explicit solver"):
        Shooting(rtol=1e-6, atol=1e-8).integrate_segments(nodes, args)


@pytest.mark.parametrize("bad", [0, 1.5, [1, 2]])
def test_pieces_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="pieces"):
        Shooting(pieces=bad)
    with pytest.raises(ValueError, match="pieces = 1"):
        Shooting(pieces=2).integrate(jnp.zeros(17), (1.0, jnp.zeros(3)), ts=jnp.zeros(2))


@pytest.mark.slow  # ~20 s on 2 cores
def test_dense_output_equals_diffrax_save_times_when_the_pieces_share_the_steps():
    """`Shooting.integrate_dense` (pieces integrated in turn, cacheable) gives the states
    of diffrax's `SaveAt(ts=...)` when the points divide the steps (same steps, 3e-14
    measured), and a finer answer otherwise (16 points on 8 steps: 1 step a piece)."""
    from bistrip_jax.solvers.shooting import ode_args

    p = RingParameters(beta_n=0.18, **DEFAULT_SCENE)
    X0 = solve_ring(p, seed="ridge", amplitude=0.05, shooting=SH).nodes[3]
    args = ode_args(p)
    ts = np.arange(4) * SH.segment_length / 4
    np.testing.assert_allclose(SH.integrate_dense(X0, args, 4), SH.integrate(X0, args, ts=ts), rtol=0, atol=1e-12)
    fine = Shooting(num_segments=32, steps_per_segment=64)
    ts16 = np.arange(16) * SH.segment_length / 16
    dense16 = SH.integrate_dense(X0, args, 16)
    err_pieces = np.max(np.abs(dense16 - fine.integrate_dense(X0, args, 16)))
    err_interp = np.max(np.abs(SH.integrate(X0, args, ts=ts16) - fine.integrate_dense(X0, args, 16)))
    assert err_pieces < err_interp


def test_shooting_unknowns_pack_and_unpack_by_name():
    """The codec: `z` holds the free part of node 0, the other nodes and `mu` last (each
    in units of `state_scale`); unpacking restores the normalised frame of node 0
    (`R = 0`, `D_III = e_x`, `D_II = e_y`) whatever the nodes held, and `(z, p)` splits back."""
    rng = np.random.default_rng(0)
    nodes = jnp.asarray(rng.normal(size=(SH.num_segments, st.STATE_SIZE)))
    scale = state_scale(DEFAULT)
    z = SH.pack(nodes, DEFAULT, 0.25)
    assert z.shape == (SH.num_unknowns,) == (ShootingUnknowns.size(SH.num_segments),)
    assert float(ShootingUnknowns.mu_of(z)) == 0.25 == float(z[-1])
    np.testing.assert_allclose(z[:FREE0.size], nodes[0, FREE0] / scale[FREE0], rtol=1e-15)
    x = SH.unpack(z, DEFAULT)
    np.testing.assert_allclose(x.nodes[1:], nodes[1:], rtol=1e-15)
    np.testing.assert_allclose(x.nodes[0, FREE0], nodes[0, FREE0], rtol=1e-15)
    np.testing.assert_array_equal(x.nodes[0, st.R], 0.0)
    np.testing.assert_array_equal(x.nodes[0, st.D_III], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(x.nodes[0, st.D_II], [0.0, 1.0, 0.0])
    assert float(x.mu) == 0.25
    # the scale matters: forces and multipliers are stored in units of 1 + Kr_bar
    assert float(z[SH.num_unknowns - 1 - st.STATE_SIZE + st.LAMBDA_P]) == pytest.approx(
        float(nodes[-1, st.LAMBDA_P]) / (1.0 + 155.0), rel=1e-14)
    u, p = split_point(join_point(z, 0.4))
    np.testing.assert_array_equal(u, z)
    assert float(p) == 0.4
    # vmappable: a stack of unknowns unpacks row by row
    nodes_batch = jax.vmap(lambda v: SH.unpack(v, DEFAULT).nodes)(jnp.stack([z, 2 * z]))
    np.testing.assert_allclose(nodes_batch[1, 1:], 2 * nodes[1:], rtol=1e-14)


def test_newton_returns_to_the_stable_circle():
    """beta_n = 0.4 lies between the ridge (0.1775) and centerline (0.548) thresholds:
    the circle is the only nearby solution, so a perturbed guess comes back to it."""
    for seed in ["ridge", "centerline"]:
        sol = solve_ring(DEFAULT, seed=seed, n=2, amplitude=0.05, shooting=SH)
        assert sol.converged and sol.residual_norm < 1e-10
        assert sol.I_r < 1e-8 and sol.I_c < 1e-8
        np.testing.assert_allclose(sol.nodes, circle_nodes(DEFAULT, SH), atol=1e-8)
        assert abs(sol.mu) < 1e-10  # the unfolding unknown vanishes on true solutions


_JAC = jax.jit(shooting_jacobian, static_argnums=(2,))


def _circle_singular_values(beta_n, scene, family="none"):
    p = RingParameters(beta_n=beta_n, **scene)
    z = SH.pack(circle_nodes(p, SH), p)
    return np.linalg.svd(np.asarray(_JAC(z, p, SH, family_code(family))), compute_uv=False)


@pytest.mark.parametrize("scene", [DEFAULT_SCENE, OTHER_SCENE])
@pytest.mark.parametrize("family", ["ridge", "centerline"])
@pytest.mark.parametrize("n", [2, 3])
def test_jacobian_singular_exactly_at_closed_form_thresholds(scene, family, n):
    """On the circle, the Jacobian of the plain BVP (all 17 conditions of eq:auto-bcs, no
    phase condition) is regular away from thresholds and singular at the closed-form
    threshold, with a two-dimensional null space (the O(2) double point: a mode and its
    shifted copy).  The threshold is located by minimising the smallest singular value
    over a bracket holding only this threshold, without using the closed form inside it.
    The closed forms come from the nearly-circular law, the Jacobian from the full law."""
    thr = analysis.ridge_threshold if family == "ridge" else analysis.centerline_threshold
    bc = float(thr(scene["Kr_bar"], scene["beta0"], n))
    nb = float(thr(scene["Kr_bar"], scene["beta0"], n + 1 if n == 2 else n - 1))
    half = 0.4 * abs(nb - bc)
    found = minimize_scalar(lambda b: _circle_singular_values(b, scene)[-1], bounds=(bc - half, bc + half),
                            method="bounded", options=dict(xatol=1e-9))
    # sigma_min is V-shaped with slope ~0.1-0.4 near the threshold: the minimiser resolves it
    # to the bracket tolerance, the closed form holds to the discretisation error of the
    # shooting (Tsit5, 8 x 32 steps: ~1e-8 on the circle's modes)
    assert abs(found.x - bc) < 1e-6, (found.x, bc)
    sv = _circle_singular_values(found.x, scene)
    assert sv[-2] < 1e-3 * sv[-3], sv[-4:]  # two singular values vanish together: double point
    # away from it the Jacobian is regular: condition number reported and bounded
    sv_off = _circle_singular_values(bc + half, scene)
    print(f"cond at beta_n = {bc + half:.4f}: {sv_off[0] / sv_off[-1]:.3e}")
    assert sv_off[0] / sv_off[-1] < 1e7


def test_phase_condition_removes_one_copy_at_a_double_point():
    """With the phase condition and the family's relaxed condition, the double point of
    the circle leaves a one-dimensional null space (the copy with beta'(0) + Omega_III(0)
    != 0 is removed); with the other family's relaxation both copies stay."""
    bc = float(analysis.ridge_threshold(155.0, 0.535, 2))
    right = _circle_singular_values(bc, DEFAULT_SCENE, "ridge")
    wrong = _circle_singular_values(bc, DEFAULT_SCENE, "centerline")
    assert right[-1] < 1e-3 * right[-2]
    assert wrong[-2] < 1e-3 * wrong[-3]


def test_buckled_ridge_solution_and_implicit_derivatives():
    """Between the ridge threshold (0.1775) and its fold, a small-amplitude n = 2 ridge
    solution exists (the unstable subcritical branch).  It stays planar (I_c = 0, appendix
    B symmetry), and its derivatives by implicit differentiation equal central finite
    differences of re-solved problems."""
    p = RingParameters(beta_n=0.18, **DEFAULT_SCENE)
    sol = solve_ring(p, seed="ridge", n=2, amplitude=0.05, shooting=SH)
    assert sol.converged and sol.I_r > 1e-2 and sol.I_c < 1e-12
    assert abs(sol.mu) < 1e-8
    d = solution_derivatives(p, sol, family="ridge")
    h = 1e-5
    for k, name in enumerate(["Kr_bar", "beta0", "beta_n"]):
        up = solve_ring(p.replace(**{name: getattr(p, name) + h}), sol)
        dn = solve_ring(p.replace(**{name: getattr(p, name) - h}), sol)
        fd = (up.I_r - dn.I_r) / (2 * h)
        # FD truncation O(h^2 I_r''') plus Newton tolerance 1e-10/h: ~1e-5 relative
        np.testing.assert_allclose(d["I_r"][k], fd, rtol=1e-4, atol=1e-7)
        fd_e = (up.energy - dn.energy) / (2 * h)
        np.testing.assert_allclose(d["energy"][k], fd_e, rtol=1e-4, atol=1e-6)


def test_chord_resolve_from_a_nearby_solution_matches_newton():
    """`NewtonOptions(method="chord")` forms the Jacobian once, at the guess: from the
    solution at a nearby beta_n it must reach the same solution as Newton (both stop on
    steps below 1e-10 and residuals below 1e-8, so I_r agrees to ~1e-9), in more but
    cheaper steps.  "Nearby" matters: 2.5e-3 above the ridge threshold the branch's
    amplitude grows like sqrt(beta_n - beta_c), and from 0.180 to 0.181 the chord did not
    converge in 40 steps (residual 8e-3) where Newton took 6; 2e-4 apart it converges."""
    p = RingParameters(beta_n=0.18, **DEFAULT_SCENE)
    sol = solve_ring(p, seed="ridge", n=2, amplitude=0.05, shooting=SH)
    q = p.replace(beta_n=0.1802)
    newton = solve_ring(q, sol)
    chord = solve_ring(q, sol, newton=NewtonOptions(method="chord"))
    assert newton.converged and chord.converged, chord.reason
    assert abs(float(chord.I_r) - float(newton.I_r)) < 1e-9
    assert float(np.max(np.abs(chord.X - newton.X))) < 1e-7
    assert int(chord.iterations) > int(newton.iterations)


def test_trace_count_does_not_grow_with_parameter_values():
    solve_ring(DEFAULT, shooting=SH)
    n0 = solve_module._TRACES["solve"]
    for Kr, b0, bn in [(150.0, 0.5, 0.3), (160.0, 0.6, 0.35), (155.0, 0.535, 0.45)]:
        solve_ring(RingParameters(Kr, b0, bn), shooting=SH, seed="none")
    assert solve_module._TRACES["solve"] == n0


def test_failed_solve_is_flagged():
    """A guess far from any solution with a step budget of 2 cannot converge: flagged,
    never a success; with throw=True it raises with the reason."""
    p = RingParameters(beta_n=0.19, **DEFAULT_SCENE)
    few = NewtonOptions(max_steps=2)
    sol = solve_ring(p, seed="ridge", amplitude=0.3, shooting=SH, newton=few, throw=False)
    assert not sol.converged and sol.result != RESULTS.successful and sol.reason
    with pytest.raises(RuntimeError, match="solve_ring failed"):
        solve_ring(p, seed="ridge", amplitude=0.3, shooting=SH, newton=few)


def test_converged_point_with_nonzero_unfolding_is_flagged():
    """Newton can converge (residual at round-off) to a solution of the *relaxed* problem
    with mu far from 0: a centerline seed just above the centerline threshold (0.5484)
    lands there.  mu = 0 on every true solution, so such a point is a failure
    (`unfolding_nonzero`), and a tolerance above |mu| accepts the same iterate: the flag,
    not Newton, decides."""
    p = RingParameters(beta_n=0.552, **DEFAULT_SCENE)
    sol = solve_ring(p, seed="centerline", amplitude=0.05, shooting=SH, throw=False)
    assert float(sol.residual_norm) < 1e-8  # Newton itself converged
    assert abs(float(sol.mu)) > 1e-2, float(sol.mu)
    assert sol.result == RESULTS.unfolding_nonzero and "mu" in sol.reason
    loose = NewtonOptions(mu_tol=10.0)
    assert solve_ring(p, seed="centerline", amplitude=0.05, shooting=SH, newton=loose,
                      throw=False).converged
    with pytest.raises(RuntimeError, match="unfolding"):
        solve_ring(p, seed="centerline", amplitude=0.05, shooting=SH)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(guess=np.zeros((5, 17))), "guess must have shape"),
        (dict(guess=np.full((32, 17), np.nan)), "non-finite"),
        (dict(seed="twist"), "seed must be"),
        (dict(seed="ridge", n=1), "n must be an integer >= 2"),
        (dict(family="bend"), "family must be one of"),
        (dict(newton=None), None),
    ],
)
def test_bad_input_raises_before_compiling(kwargs, match):
    if match is None:
        with pytest.raises(ValueError, match="max_steps must be"):
            NewtonOptions(max_steps=0)
        with pytest.raises(ValueError, match="num_segments must be"):
            Shooting(num_segments=1)
        with pytest.raises(ValueError, match="rtol"):
            Shooting(rtol=1e-6)
        with pytest.raises(ValueError, match="beta0 must lie in"):
            RingParameters(155.0, 2.0, 0.3)
        return
    with pytest.raises(ValueError, match=match):
        solve_ring(DEFAULT, shooting=SH, **kwargs)
