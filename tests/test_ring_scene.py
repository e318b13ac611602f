"""The ring scene: circle bifurcations, branch switching, buckled branches (sec. 7)."""

import numpy as np
import pytest

from bistrip_jax import analysis
from bistrip_jax.base_state import RingParameters
from bistrip_jax.model import state as st
from bistrip_jax.scenes import ring
from bistrip_jax.solvers import Shooting
from bistrip_jax.solvers.shooting import family_code, nodes_from_unknowns, shooting_residual, state_scale, unknowns_from_nodes

from .helpers import DEFAULT_SCENE, OTHER_SCENE

SH = Shooting(num_segments=32, steps_per_segment=8)
ALG = ring.default_algorithm(SH, detect_branch_points=False, max_points=6, ds=0.004, ds_max=0.004)


def _bps(scene, ns=(2, 3)):
    p = RingParameters(beta_n=scene["beta0"], **scene)
    return p, ring.circle_bifurcations(p, SH, (-0.5, 1.5), ns=ns)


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
def test_branches_leave_the_circle_at_the_closed_form_threshold(scene, family):
    """Follow the switched branch a few points and extrapolate back to zero amplitude: a
    pitchfork has beta_n - beta_c = a I^2 + b I^4, so a fit of beta_n against I^2 gives
    where the branch leaves the circle, independently of where the switch started.  It
    must equal the closed-form threshold to 1e-6.  Along the ridge branch I_c = 0 (the
    centerline stays planar: appendix B); along the centerline branch I_r / I_c^2 stays
    bounded (pure twist to first order, sec. 5.7).  mu stays ~0: true solutions."""
    p, bps = _bps(scene, ns=(2,))
    bp = next(b for b in bps if b.family == family)
    br = ring.follow_branch(bp, p, SH, ALG, amplitude=0.004)
    assert len(br.beta_n) >= 4, br.end_reason
    print(br.beta_n, br.I_r, br.I_c)
    I = br.I_r if family == "ridge" else br.I_c
    coef = np.polyfit(I**2, br.beta_n, 2)
    beta_c = float(coef[-1])
    thr = analysis.ridge_threshold if family == "ridge" else analysis.centerline_threshold
    assert abs(beta_c - float(thr(scene["Kr_bar"], scene["beta0"], 2))) < 1e-6, (beta_c, br.beta_n, I)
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
    scale = state_scale(pk)
    nodes, mu = nodes_from_unknowns(br.u[k], SH.num_segments, scale)
    nodes = np.asarray(nodes).copy()
    G = np.diag([1.0, -1.0, 1.0])
    for blk, sign in ((st.R, 1), (st.D_III, 1), (st.D_II, -1), (st.N, 1)):
        nodes[:, blk] = sign * nodes[:, blk] @ G.T
    nodes[:, st.OMEGA_III] *= -1
    nodes[:, st.LAMBDA_M] *= -1
    z = unknowns_from_nodes(nodes, scale, float(mu))
    assert np.max(np.abs(nodes[:, st.OMEGA_III])) > 1e-3  # a different solution
    res = np.asarray(shooting_residual(z, pk, SH, family_code("centerline")))
    assert np.max(np.abs(res[:-1])) < 1e-9, np.max(np.abs(res[:-1]))


@pytest.mark.slow
def test_ridge_fold_converges_as_the_discretisation_tightens(capsys):
    """The ridge fold of the default scene (paper: 0.196), located by the bordered fold
    solve, for three discretisations: the change between successive refinements must
    shrink, and the finest two agree to 1e-6."""
    folds = []
    for segs, steps in [(32, 4), (32, 8), (64, 8)]:
        sh = Shooting(num_segments=segs, steps_per_segment=steps)
        p = RingParameters(beta_n=0.535, **DEFAULT_SCENE)
        bp = next(b for b in ring.circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
        br = ring.follow_branch(bp, p, sh, ring.default_algorithm(sh, detect_branch_points=False, max_points=12))
        assert br.folds, br.end_reason
        folds.append(br.folds[0])
    changes = np.abs(np.diff(folds))
    with capsys.disabled():
        print(f"\nridge fold: {folds}, changes {changes}")
    assert changes[1] < changes[0] and changes[1] < 1e-6
    assert abs(folds[-1] - 0.196) < 5e-4  # the paper's value, to its 3 digits
