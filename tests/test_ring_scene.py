"""The ring scene: circle bifurcations, branch switching, buckled branches (sec. 7)."""

import math

import numpy as np
import pytest

from bistrip_jax import analysis
from bistrip_jax.base_state import RingParameters
from bistrip_jax.continuation import BroydenCorrector, switch_branch
from bistrip_jax.model import state as st
from bistrip_jax.scenes import _ring as ring
from bistrip_jax.solvers import Shooting
from bistrip_jax.solvers.shooting import circle_nodes, family_code, shooting_residual

from .helpers import DEFAULT_SCENE, OTHER_SCENE

SH = Shooting(num_segments=32, steps_per_segment=8)
ALG = ring.default_algorithm(SH, max_points=6, steps=dict(ds=0.004, ds_max=0.004), detection=dict(branch_points=False))


def _bps(scene, ns=(2, 3)):
    p = RingParameters(beta_n=scene["beta0"], **scene)
    return p, ring.circle_bifurcations(p, SH, (-0.5, 1.5), ns=ns)


def test_default_algorithm_overrides_fields_of_the_ring_settings():
    """Grouped overrides replace single fields and keep the ring's others; bad values are
    refused by the settings' own checks."""
    alg = ring.default_algorithm(SH, max_points=12, steps=dict(ds_max=0.1),
                                 detection=dict(branch_points=False))
    assert alg.max_points == 12 and alg.steps.ds_max == 0.1 and alg.steps.ds == 0.02
    assert not alg.detection.branch_points and alg.detection.null_rtol == 1e-4
    assert isinstance(alg.corrector, BroydenCorrector) and alg.corrector.max_steps == 15
    assert alg.steps.predictor == "quadratic"
    assert alg.newton.residual_tol == 1e-8 and alg.weights.shape == (SH.num_unknowns + 1,)
    with pytest.raises(ValueError, match="StepControl: need ds_min <= ds <= ds_max"):
        ring.default_algorithm(SH, steps=dict(ds=1.0))


@pytest.mark.parametrize("scene", [DEFAULT_SCENE, OTHER_SCENE])
def test_circle_bifurcations_match_closed_forms_and_are_double(scene):
    """Detected from the exact co-rotating Jacobian, checked in the shooting
    discretisation: each is a double point (null dimension 2) of the plain BVP, and the
    null vectors of the discrete problem name the same family and n."""
    p, bps = _bps(scene)
    seen = set()
    for bp in bps:
        thr = analysis.ridge_threshold if bp.family == "ridge" else analysis.centerline_threshold
        assert abs(bp.beta_n - float(thr(scene["Kr_bar"], scene["beta0"], bp.n))) < 1e-9
        assert bp.null_dim == 2
        assert ring.identify_mode(bp.null_vectors, SH, p.replace(beta_n=bp.beta_n)) == (bp.family, bp.n)
        seen.add((bp.family, bp.n))
    assert {("ridge", 2), ("ridge", 3), ("centerline", 2)} <= seen


@pytest.mark.parametrize("scene", [DEFAULT_SCENE, OTHER_SCENE])
@pytest.mark.parametrize("family", ["ridge", "centerline"])
@pytest.mark.parametrize("n", [2, 3])
def test_branches_leave_the_circle_at_the_closed_form_threshold(scene, family, n):
    """Follow the switched branch a few points and extrapolate back to zero amplitude: a
    pitchfork has beta_n - beta_c = a I^2 + b I^4, so a fit of beta_n against I^2 gives
    where the branch leaves the circle, independently of where the switch started.  It
    must equal the closed-form threshold to 1e-6.  Along the ridge branch I_c = 0 (the
    centerline stays planar: appendix B); along the centerline branch I_r / I_c^2 stays
    bounded (pure twist to first order, sec. 5.7).  mu stays ~0: true solutions."""
    p, bps = _bps(scene, ns=(n,))
    bp = next(b for b in bps if b.family == family)
    assert bp.n == n
    br = ring.follow_branch(bp, p, SH, ALG, amplitude=0.004)
    assert len(br.beta_n) >= 4, br.end_reason
    print(br.beta_n, br.I_r, br.I_c)
    I = br.I_r if family == "ridge" else br.I_c
    coef = np.polyfit(I**2, br.beta_n, 2)
    beta_c = float(coef[-1])
    thr = analysis.ridge_threshold if family == "ridge" else analysis.centerline_threshold
    assert abs(beta_c - float(thr(scene["Kr_bar"], scene["beta0"], n))) < 1e-6, (beta_c, br.beta_n, I)
    assert np.all(np.abs(br.mu) < 1e-7)
    if family == "ridge":
        assert np.all(br.I_c < 1e-10) and np.all(br.I_r > 1e-3)
    else:
        ratio = br.I_r / br.I_c**2
        assert np.all(br.I_c > 1e-3) and np.all(ratio < 10.0), ratio


def test_appendix_B_symmetry_maps_a_solution_to_a_solution():
    """On the centerline branch (twisted, out of plane), the reflection G: y -> -y (the
    ring's plane is (x, z) in the normalisation of sec. 7) with D_I -> G D_I,
    D_II -> -G D_II, D_III -> G D_III, N -> G N, beta unchanged, Omega_III -> -Omega_III,
    Lambda_+- -> +-Lambda_+- (eq:symmetryDef) maps the computed solution to a different
    state that satisfies all the equations and boundary conditions (every residual row
    but the phase condition, which the reflection does not preserve)."""
    p, bps = _bps(DEFAULT_SCENE, ns=(2,))
    bp = next(b for b in bps if b.family == "centerline")
    br = ring.follow_branch(bp, p, SH, ALG, amplitude=0.02)
    k = len(br.beta_n) - 1
    pk = p.replace(beta_n=float(br.beta_n[k]))
    x = SH.unpack(br.u[k], pk)
    nodes, mu = np.asarray(x.nodes).copy(), x.mu
    G = np.diag([1.0, -1.0, 1.0])
    for blk, sign in ((st.R, 1), (st.D_III, 1), (st.D_II, -1), (st.N, 1)):
        nodes[:, blk] = sign * nodes[:, blk] @ G.T
    nodes[:, st.OMEGA_III] *= -1
    nodes[:, st.LAMBDA_M] *= -1
    z = SH.pack(nodes, pk, float(mu))
    assert np.max(np.abs(nodes[:, st.OMEGA_III])) > 1e-3  # a different solution
    res = np.asarray(shooting_residual(z, pk, SH, family_code("centerline")))
    assert np.max(np.abs(res[:-1])) < 1e-9, np.max(np.abs(res[:-1]))


@pytest.mark.slow  # two discretisations compiled and continued: ~50 s on 2 cores
def test_refinement_hands_the_branch_over_where_mu_grows(monkeypatch):
    """`follow_branch(refine=...)`: the ridge branch on 32 x 4 Tsit5 steps, whose |mu|
    passes MU_REFINE a few points after the switch, continues on 32 x 8.  The refined
    points are a contiguous tail; every coarse point has |mu| <= MU_REFINE; each point is
    a solution of its own discretisation and agrees with a solve of the fine one at the
    same beta_n (Newton from its nodes): to 1e-8 for the refined points (the same
    discretisation; the corrector's step criterion is 1e-8), and, for the coarse ones, to
    1e-4: |mu| <= 1e-6 bounds the coarse error in I_r only loosely on 4 Tsit5 steps
    (measured: 1.4e-5 at the last coarse point, I_r = 0.225; with Dopri8 32 x 8, the
    diagram's default, 1.2e-6 at |mu| = 8e-7, docs/numerics.md)."""
    from bistrip_jax.solvers import NewtonOptions, solve_ring

    coarse = Shooting(num_segments=32, steps_per_segment=4)
    p, bps = _bps(DEFAULT_SCENE, ns=(2,))
    bp = next(b for b in bps if b.family == "ridge")
    alg = ring.default_algorithm(SH, detection=dict(branch_points=False), max_points=12)
    pieces = []  # (first step asked, the piece) of the coarse piece (the switch) and the refined one

    def spy(run):
        def call(*args, **kwargs):
            pieces.append((kwargs.get("ds0"), run(*args, **kwargs)))
            return pieces[-1][1]
        return call

    monkeypatch.setattr(ring, "switch_branch", spy(ring.switch_branch))
    monkeypatch.setattr(ring, "continue_branch", spy(ring.continue_branch))
    br = ring.follow_branch(bp, p, coarse, alg, amplitude=0.05, refine=SH)
    (first, coarse_piece), (ds0, fine_piece) = pieces
    assert first == 0.05  # as long as the switch
    assert ds0 == float(coarse_piece.ds[-1]) > alg.steps.ds
    halvings = math.log2(ds0 / float(fine_piece.ds[1]))  # the first step: ds0, or halved from it
    assert halvings >= 0 and abs(halvings - round(halvings)) < 1e-9, (ds0, fine_piece.ds[:3])
    r = np.asarray(br.refined)
    assert r.shape == br.beta_n.shape and r.any() and not r[0], (r, br.mu)
    k = int(np.argmax(r))
    assert r[k:].all()
    assert np.all(np.abs(br.mu[:k]) <= ring.MU_REFINE)
    assert len(br.beta_n) <= 12
    for i in (k - 1, k, len(r) - 1):
        bn = float(br.beta_n[i])
        nodes = SH.unpack(br.u[i], p.replace(beta_n=bn)).nodes
        # the branch keeps its first point past MU_STOP = 1e-4 (the stop's point): solve_ring
        # must accept that |mu| too (measured 3.6e-4 there), the agreement is the check
        sol = solve_ring(p.replace(beta_n=bn), np.asarray(nodes), shooting=SH, family="ridge",
                         newton=NewtonOptions(mu_tol=1e-2))
        tol = 1e-8 if r[i] else 1e-4
        assert abs(float(sol.I_r) - br.I_r[i]) < tol, (i, float(sol.I_r), br.I_r[i])


def test_refine_needs_the_same_segments():
    p, bps = _bps(DEFAULT_SCENE, ns=(2,))
    with pytest.raises(ValueError, match="num_segments"):
        ring.follow_branch(bps[0], p, SH, ALG, refine=Shooting(num_segments=16))


@pytest.mark.slow
def test_ridge_fold_converges_as_the_discretisation_tightens(capsys):
    """The ridge fold of the default scene (paper: 0.196), located by the bordered fold
    solve, for three discretisations: the change between successive refinements must
    shrink, and the finest two agree to 1e-6.  (32 x 4 is too coarse: with the chord
    corrector's steps its branch stopped on |mu| = 1.2e-4 before bracketing the fold.)"""
    folds = []
    for segs, steps in [(32, 8), (32, 16), (32, 32)]:
        sh = Shooting(num_segments=segs, steps_per_segment=steps)
        p = RingParameters(beta_n=0.535, **DEFAULT_SCENE)
        bp = next(b for b in ring.circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
        br = ring.follow_branch(bp, p, sh, ring.default_algorithm(sh, detection=dict(branch_points=False), max_points=12))
        assert br.folds, br.end_reason
        folds.append(br.folds[0])
    changes = np.abs(np.diff(folds))
    with capsys.disabled():
        print(f"\nridge fold: {folds}, changes {changes}")
    assert changes[1] < changes[0] and changes[1] < 1e-6
    assert abs(folds[-1] - 0.196) < 5e-4  # the paper's value, to its 3 digits


def test_a_switch_outside_its_basin_is_retried_at_the_basin_amplitude():
    """A switching amplitude far outside the switch's basin (2.0: the guess integrates to
    non-finite values) is tried once more at `basin_amplitude` (0.05 at Kr_bar = 155): the
    branch is the one switched at 0.05 itself, bit for bit. Where the switch does not start
    (its first solve alone, `continuation.switch_branch`, at 2.0), the end reason names the
    amplitudes tried, the stiffness and the measured scaling of the basin, rather than the
    solver's message alone."""
    p, bps = _bps(DEFAULT_SCENE, ns=(2,))
    bp = next(b for b in bps if b.family == "ridge")
    assert ring.basin_amplitude(p.Kr_bar) == 0.05 and ring.basin_amplitude(1550.0) == pytest.approx(0.005)
    retried = ring.follow_branch(bp, p, SH, ALG, amplitude=2.0)
    direct = ring.follow_branch(bp, p, SH, ALG, amplitude=0.05)
    assert len(retried.beta_n) == len(direct.beta_n) > 0
    np.testing.assert_array_equal(retried.u, direct.u)

    v, _ = ring.augmented_null_vector(bp, p, SH, bp.family)
    failed = switch_branch(ring.ring_problem(p, SH, bp.family), bp.u, bp.beta_n, v, ALG, 2.0, tangent_old=bp.tangent)
    assert failed.num_points == 0
    reason = ring._switch_failure(failed, [2.0, 0.05], p)
    assert "switching amplitude 2, then 0.05 at Kr_bar = 155" in reason and "pass a smaller amplitude" in reason
    assert reason.startswith("Non-finite values"), reason


@pytest.mark.parametrize("scene", [DEFAULT_SCENE, OTHER_SCENE])
def test_the_family_null_vector_from_the_plain_null_space_is_the_svds(scene):
    """`family_null_vector` (no Jacobian, no SVD: the plain double null space and the
    phase condition) is the null vector of the family's Jacobian that its SVD gives
    (`augmented_null_vector`), up to sign, to 1e-8, and as nearly a null vector: `|J v|`
    within 10 times the SVD's own `|J w| = S_min` (or 1e-13 `S_0`).  At the closed-form
    threshold the discrete Jacobians are singular only to the discretisation's error
    (`S_min / S_0` 2e-16 - 1.3e-12 here), so both vectors are approximate null vectors
    that differ by ~`S_min / S_{-2}`: measured 5e-11 - 5.7e-10 apart, `|J v| / S_min` up to
    8.  Where the null space does not fix it (one direction, or both satisfying the phase
    condition) it is `None`."""
    from bistrip_jax.solvers.shooting import shooting_jacobian

    p, bps = _bps(scene)
    for bp in bps:
        v = ring.family_null_vector(bp, p, SH)
        w, S = ring.augmented_null_vector(bp, p, SH, bp.family)
        assert min(np.linalg.norm(v - w), np.linalg.norm(v + w)) < 1e-8, (bp.family, bp.n)
        J = np.asarray(shooting_jacobian(bp.u, p.replace(beta_n=bp.beta_n), SH, bp.family))
        assert np.linalg.norm(J @ v) < max(10 * S[-1], 1e-13 * S[0]), (bp.family, bp.n)
    bp = bps[0]
    v = ring.family_null_vector(bp, p, SH)
    assert ring.family_null_vector(bp._replace(null_vectors=np.stack([v, v], axis=1)), p, SH) is None  # phase 0
    V = np.asarray(bp.null_vectors)
    assert ring.family_null_vector(bp._replace(null_vectors=np.stack([V[:, 0], V[:, 0]], axis=1)), p, SH) is None
    assert ring.family_null_vector(bp._replace(null_dim=1), p, SH) is None


def test_a_switched_branch_steps_first_as_far_as_the_switch():
    """`follow_branch`: the first step after the switched point is `|amplitude|` long
    (within `[ds, ds_max]`), not `steps.ds`: the chord from the first point to the second
    in the weighted norm is that step (on the hyperplane `ds` along the tangent: at least
    `ds`, and within a few per cent of it for this curvature)."""
    p, bps = _bps(DEFAULT_SCENE, ns=(2,))
    bp = next(b for b in bps if b.family == "ridge")
    alg = ring.default_algorithm(SH, max_points=2, steps=dict(ds=0.01), detection=dict(branch_points=False))
    w = np.asarray(alg.weights)
    for amplitude, step in ((0.05, 0.05), (0.004, 0.01)):
        br = ring.follow_branch(bp, p, SH, alg, amplitude=amplitude)
        assert len(br.beta_n) == 2
        dx = np.concatenate([br.u[1] - br.u[0], [br.beta_n[1] - br.beta_n[0]]])
        chord = float(np.sqrt(np.sum(w * dx**2)))
        assert step <= chord * (1 + 1e-9) and chord < 1.05 * step, (amplitude, chord)


def test_switch_puts_a_maximum_of_beta_at_s0():
    """Whatever the sign of the null vector from the SVD, the ridge branch is entered with
    beta(0) growing (s = 0 at a maximum of beta: the well-conditioned phase, see
    `switch_amplitude`); flipping the vector flips the amplitude, and a centerline switch
    makes Omega_III grow just after s = 0."""
    p, bps = _bps(DEFAULT_SCENE, ns=(2,))
    for bp in bps:
        v, _ = ring.augmented_null_vector(bp, p, SH, bp.family)
        for vv in (v, -v):
            a = ring.switch_amplitude(vv, bp, p, SH, 0.05)
            dnodes = SH.unpack(a * vv, p.replace(beta_n=bp.beta_n)).nodes
            lead = dnodes[0, st.BETA] if bp.family == "ridge" else dnodes[1, st.OMEGA_III]
            assert abs(a) == 0.05 and float(lead) > 0


def test_covered_circle_is_recognised_only_when_beta_is_uniform_at_beta_m():
    """The m-times covered circle has uniform beta with cos(beta) = kappa_g / m
    (Omega_II = m, eq:kappaG-OmegaII); the simple circle (m = 1) and a buckled state are
    not reported."""
    import math

    p = RingParameters(beta_n=1.2, **DEFAULT_SCENE)
    args = ring.ring_problem(p, SH, "centerline").args
    nodes = np.asarray(circle_nodes(p, SH)).copy()
    for m in (2, 3, 5):
        nodes[:, st.BETA] = math.acos(math.cos(0.535) / m)
        assert ring.covered_circle_multiplicity(SH.pack(nodes, p), 1.2, args) == m
    nodes[:, st.BETA] += 1e-2 * np.cos(2 * np.arange(SH.num_segments) * SH.segment_length)
    assert ring.covered_circle_multiplicity(SH.pack(nodes, p), 1.2, args) == 0
    nodes[:, st.BETA] = 0.535
    assert ring.covered_circle_multiplicity(SH.pack(nodes, p), 1.2, args) == 0


def test_turning_point_stop_fires_next_to_a_covered_circle_only():
    """The continuation's stop at a turning point (`near_covered_circle`) is looser than
    the located check, since it sees a point up to one step from the turn: it accepts
    beta spread < 5e-2 with kappa_g / cos(mean beta) within 0.1 of m >= 2, and refuses
    the simple circle and the spread of the ridge fold (0.38 measured)."""
    import math

    p = RingParameters(beta_n=1.2, **DEFAULT_SCENE)
    args = ring.ring_problem(p, SH, "centerline").args
    nodes = np.asarray(circle_nodes(p, SH)).copy()
    ripple = np.cos(2 * np.arange(SH.num_segments) * SH.segment_length)
    near = lambda nd: bool(ring.near_covered_circle(SH.pack(nd, p), 1.2, args))
    nodes[:, st.BETA] = math.acos(math.cos(0.535) / 3) - 1e-3 + 5e-3 * ripple  # spread 1e-2
    assert near(nodes)
    nodes[:, st.BETA] = math.acos(math.cos(0.535) / 3) + 0.1 * ripple  # spread 0.2
    assert not near(nodes)
    nodes[:, st.BETA] = 0.535 + 5e-3 * ripple  # the simple circle, m = 1
    assert not near(nodes)


@pytest.mark.slow  # Dopri8 32 x 8, refined to 4 pieces of 8 steps: ~1 min on 2 cores
def test_ridge_branch_goes_through_its_fold_to_beta_zero():
    """The default scene's ridge branch n = 2 from its threshold through its fold (paper:
    0.196) to the end of the model's domain, where beta reaches 0 at two opposite points
    (paper: beta_n ~ 0), on the diagram's discretisation: Dopri8 32 x 8, refined to the
    same in 4 pieces (Dopri8 32 x 32) where |mu| passes MU_REFINE (after the fold).
    Measured: fold 0.1956087, end at beta_n = -0.0129 with min beta 0.020, |mu| <= 1.5e-6
    all along (mu = 0 on true solutions: it measures the discretisation error).  The last
    coarse point agrees with a fine solve at its beta_n to 5e-6 in I_r (measured 1.2e-6
    at |mu| = 8e-7 against Tsit5 32 x 64, docs/numerics.md)."""
    import diffrax

    from bistrip_jax.solvers import solve_ring

    sh = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8())
    fine = Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8(), pieces=4)
    p = RingParameters(beta_n=0.535, **DEFAULT_SCENE)
    bp = next(b for b in ring.circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
    br = ring.follow_branch(bp, p, sh, ring.default_algorithm(sh, detection=dict(branch_points=False), max_points=40),
                            refine=fine)
    assert f"a node's beta < {ring.BETA_STOP:g} (the uniform mesh's stop" in br.end_reason, br.end_reason
    assert f"beta_n = {float(br.beta_n[-1]):.6f}" in br.end_reason and "beta_min = " in br.end_reason
    assert len(br.folds) == 1 and abs(br.folds[0] - 0.196) < 5e-4  # the paper's 3 digits
    assert float(br.beta_min[-1]) < ring.BETA_STOP and abs(float(br.beta_n[-1])) < 0.05
    assert np.max(np.abs(br.mu)) < 1e-5
    k = int(np.argmax(br.refined))
    assert k > 0 and br.refined[k:].all() and br.beta_n[k] < br.folds[0]  # refined after the fold
    bn = float(br.beta_n[k - 1])
    nodes = fine.unpack(br.u[k - 1], p.replace(beta_n=bn)).nodes
    sol = solve_ring(p.replace(beta_n=bn), np.asarray(nodes), shooting=fine, family="ridge")
    assert abs(float(sol.I_r) - br.I_r[k - 1]) < 5e-6
    # the two minima of beta sit half a turn apart (n = 2), maxima at s = 0 and pi
    beta = br.beta[-1]
    k = np.argsort(beta)[:2]
    assert abs(abs(br.s[k[0]] - br.s[k[1]]) - np.pi) < 0.2
    assert beta[0] > 1.0


@pytest.mark.slow  # ~50 points of the centerline branch: ~1-2 min on 2 cores
def test_centerline_branch_turns_at_the_triply_covered_circle_not_at_a_fold():
    """The centerline branch n = 2 of the default scene turns back in beta_n at 1.2692
    where it passes through the circle covered three times (uniform beta =
    arccos(kappa_g / 3) = 1.27996, no twist): reported as a crossing, not a fold."""
    import math

    p = RingParameters(beta_n=0.535, **DEFAULT_SCENE)
    bp = next(b for b in ring.circle_bifurcations(p, SH, (0.4, 0.7), ns=(2,)) if b.family == "centerline")
    br = ring.follow_branch(bp, p, SH, ring.default_algorithm(SH, detection=dict(branch_points=False), max_points=80))
    assert br.folds == (), br.folds
    assert len(br.covered_circles) == 1, br.covered_circles
    beta_n, m = br.covered_circles[0]
    assert m == 3 and abs(beta_n - 1.2692) < 1e-3
    # the turning point is a maximum of beta_n along the branch: at or above every computed
    # point, by at most the O(ds^2) a step can miss (a probe that slid onto the covered
    # circle's own family once put it 2.5e-4 past the branch)
    assert float(np.max(br.beta_n)) <= beta_n + 1e-9 and beta_n - float(np.max(br.beta_n)) < 1e-4
    # the branch stops there: beyond, it retraces its own shifted copy
    assert "3-covered circle" in br.end_reason and len(br.beta_n) < 80, br.end_reason
    k = int(np.argmin(np.abs(br.beta_n - beta_n) + br.I_c))
    assert abs(float(np.mean(br.beta[k])) - math.acos(math.cos(0.535) / 3)) < 1e-3


def test_circle_tangent_equals_a_central_difference():
    """`circle_tangent` (one jitted forward-mode pass) against a central difference of the
    circle's unknowns in `beta_n` (step 1e-5: truncation ~1e-10 relative on these smooth
    closed forms, round-off ~1e-11 at unknowns of size ~Kr_bar / scale)."""
    p = RingParameters(beta_n=0.3, **DEFAULT_SCENE)
    def z(b):
        q = p.replace(beta_n=b)
        return np.asarray(SH.pack(circle_nodes(q, SH), q))

    h = 1e-5
    fd = (z(0.3 + h) - z(0.3 - h)) / (2 * h)
    t = ring.circle_tangent(p, SH, 0.3)
    assert t.shape == (SH.num_unknowns + 1,) and t[-1] == 1.0
    np.testing.assert_allclose(t[:-1], fd, rtol=0, atol=1e-8 * max(1.0, np.max(np.abs(fd))))


def test_the_ring_problem_declares_the_length_of_its_residual():
    # `ring_problem` declares N (the drivers then skip tracing the residual for its
    # shape): the declared length is the traced one, on both linear-algebra routes
    import jax

    p = RingParameters(beta_n=0.3, **DEFAULT_SCENE)
    for route in ("dense", "block"):
        problem = ring.ring_problem(p, SH, "ridge", linear_solver=route)
        z = jax.numpy.zeros(SH.num_unknowns)
        out = jax.eval_shape(problem.residual, z, jax.numpy.asarray(0.3), problem.args)
        assert out.shape == (problem.residual_size,) == (SH.num_unknowns,)
