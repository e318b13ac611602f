r"""The closed ring scene: branches of equilibria in a parameter, their special points,
and the bifurcation diagram of sec. 7 (fig. `PhaseDiagram`).

Model: the full 17-dim system (`solvers/`), continued by the physics-free
`continuation/` layer.  Three formulations of the same BVP are used (``docs/numerics.md``):

- the circular branch: the plain BVP (all 17 conditions of `eq:auto-bcs`, no phase
  condition, family ``"none"``).  It is regular on the circle away from thresholds, and at
  a threshold its Jacobian has a two-dimensional null space (the O(2) double point: a
  mode and its shifted copy), found by the smallest singular value, not by a determinant
  sign.  Adding the phase condition on the circle, where it is not needed, creates
  spurious singular points (e.g. `beta_n ~ 0.5423` for the default scene with the
  centerline relaxation), which is why it is left out there.
- the buckled branches: the phase condition $\beta'(0) + \Omega_{III}(0) = 0$ balanced by
  the unfolding unknown $\mu$ (the family's relaxed periodicity condition).

The family and wavenumber of a branch point are read off its null vectors: a ridge mode
moves $\beta$ and leaves $\Omega_{III} = 0$, a centerline mode the reverse (sec. 5.6-5.7);
`n` is the dominant Fourier index of that field along the ring.
"""

import dataclasses
import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._arrays import to_device
from .._export_cache import export_jit
from ..base_state._params import RingParameters
from ..continuation import (
    RESULTS,
    AbstractCorrector,
    BlockJacobian,
    Branch,
    BroydenCorrector,
    ContinuationProblem,
    DenseJacobian,
    Detection,
    NewtonSettings,
    PseudoArclength,
    StepControl,
    continue_branch,
    jacobian_at,
    switch_branch,
)
from ..continuation._problem import host_wnorm
from ..model import state as st
from ..solvers import _postprocess as postprocess
from ..solvers._mesh import (
    MeshAdaptation,
    adapted_lengths,
    transfer_point,
    uniform_lengths,
    with_lengths,
)
from ..solvers._postprocess import solution_states as solution_states
from ..solvers.shooting import (
    FREE0,
    Shooting,
    ShootingUnknowns,
    check_dense_size,
    circle_unknowns,
    family_code,
    jacobian_svd,
    shooting_residual,
)
from ..solvers._block_linear import shooting_null_space
from ..solvers._solve import BETA_EDGE, linear_route
from ..stability import numeric_thresholds

CONTINUATION_PARAMETERS = ("beta_n", "Kr_bar", "beta0")

#: a ridge branch on the uniform mesh stops where a node's beta falls below this, short of
#: the model's edge `BETA_EDGE` (sec. 4.2, sec. 7): there the uniform segments no longer
#: resolve the localising profile; `follow_branch(mesh=...)` goes on to `BETA_EDGE`
BETA_STOP = 2e-2


class RingArgs(eqx.Module):
    """Arguments of the ring residual as a continuation problem: the fixed parameters,
    which one is continued (static), the discretisation (static), the family weights."""

    params: RingParameters
    family: jax.Array
    shooting: Shooting  # its `pieces` is traced (solvers.shooting.Shooting)
    parameter: str = eqx.field(static=True, default="beta_n")
    mu_stop: jax.Array | None = None  # traced: a new value does not recompile
    beta_stop: jax.Array | None = None  # traced; None: BETA_STOP


def _with(args: RingArgs, p) -> RingParameters:
    values = dict(Kr_bar=args.params.Kr_bar, beta0=args.params.beta0, beta_n=args.params.beta_n)
    values[args.parameter] = p
    return RingParameters(**values)


def ring_residual(u, p, args: RingArgs):
    """`F(u, p)`: the shooting residual with the continued parameter set to `p`."""
    return shooting_residual(u, _with(args, p), args.shooting, args.family)


#: |mu| above this: the discretisation does not resolve the solution (mu = 0 on true
#: solutions, so mu measures the shooting's error); the branch stops with that reason
MU_STOP = 1e-4

#: the switch's basin, measured on the ridge branch n = 2 (beta0 = 0.535): amplitude 0.05
#: converges at the default scene's Kr_bar = 155, and the basin shrinks like 1 / Kr_bar
#: (0.001 converges at 1e4 and 0.01 does not; 1e-5 at 1e6 and 1e-4 .. 2e-3 do not; 0.0031
#: at 2500, where 0.05 does not): :func:`basin_amplitude`
BASIN_AMPLITUDE, BASIN_KR_BAR = 0.05, 155.0

#: |mu| above this on a coarse discretisation hands the branch to the finer one
#: (`follow_branch(refine=...)`): the largest |mu| along the default scene's ridge branch
#: with Tsit5 32 x 64, down to beta -> 0, was 1.2e-6 (measured)
MU_REFINE = 1e-6


def _mu_stop(args):
    return MU_STOP if args.mu_stop is None else args.mu_stop


def _beta_stop(args):
    return BETA_STOP if args.beta_stop is None else args.beta_stop


def _edge_or_unresolved(u, p, args):
    x = args.shooting.unpack(u, _with(args, p))
    return (jnp.min(x.nodes[:, st.BETA]) < _beta_stop(args)) | (jnp.abs(x.mu) > _mu_stop(args))


#: a turning point in the continued parameter whose neighbouring point has beta this
#: uniform and kappa_g / cos(mean beta) this close to an integer m >= 2 is taken for the
#: m-covered circle (measured on the default scene's centerline branch n = 2: spread 2e-3
#: and m = 2.99 six points before it, spread 0.38 and m = 0.99 at the ridge fold)
TURN_SPREAD_TOL, TURN_COVERING_TOL = 5e-2, 0.1


def near_covered_circle(u, p, args):
    """The stop at a turning point: the branch came back from the `m`-covered circle
    (:func:`covered_circle_multiplicity`), and beyond it retraces its own shifted copy."""
    params = _with(args, p)
    beta = args.shooting.unpack(u, params).nodes[:, st.BETA]
    m = params.kappa_g / jnp.cos(jnp.mean(beta))
    return ((jnp.max(beta) - jnp.min(beta)) < TURN_SPREAD_TOL) & (jnp.round(m) >= 2) & (
        jnp.abs(m - jnp.round(m)) < TURN_COVERING_TOL)


def ring_problem(params: RingParameters, shooting: Shooting, family: str, parameter: str = "beta_n",
                 mu_stop: float = MU_STOP, beta_stop: float | None = None, linear_solver: str = "auto"):
    """The continuation problem of the ring for one formulation (module docstring); the
    branch stops where the smallest node `beta` falls below `beta_stop` (`None`:
    :data:`BETA_STOP`) or `|mu| > mu_stop`.

    `linear_solver`: `"dense"` (`continuation.DenseJacobian`: LU, SVDs), `"block"`
    (`continuation.BlockJacobian`: the structured QR of the shooting Jacobian, `O(M)`,
    no size limit; folds and branch points are detected on it too) or `"auto"` (block above
    :data:`solvers.BLOCK_FROM_SEGMENTS` segments, as the Newton solve of `solve_ring`).

    **Raises:** `ValueError` for an unknown parameter, family or `linear_solver`, or a
    discretisation too large for a dense Jacobian on the dense route
    (:func:`solvers.shooting.check_dense_size`).
    """
    if parameter not in CONTINUATION_PARAMETERS:
        raise ValueError(f"parameter must be one of {CONTINUATION_PARAMETERS}, got {parameter!r}.")
    block = _on_blocks(linear_solver, shooting)
    if not block:
        check_dense_size(shooting)
    args = RingArgs(params=params, family=family_code(family), shooting=shooting, parameter=parameter,
                    mu_stop=to_device(mu_stop, float),
                    beta_stop=None if beta_stop is None else to_device(beta_stop, float))
    return ContinuationProblem(ring_residual, args, stop_condition=_edge_or_unresolved,
                               stop_at_turn=near_covered_circle,
                               linear_algebra=BlockJacobian(shooting.num_segments, FREE0.size)
                               if block else DenseJacobian(), residual_size=shooting.num_unknowns)


def default_algorithm(shooting: Shooting, *, max_points: int = 400,
                      corrector: AbstractCorrector | None = None, newton: dict | None = None,
                      steps: dict | None = None, detection: dict | None = None) -> PseudoArclength:
    """Pseudo-arclength settings measured to work on the ring: the weighted norm averages
    the (scaled) unknowns over the segments, so that the parameter is not swamped by the
    `17 M` node values.

    **Arguments:** `shooting`: the discretisation (it sets the weights' shape);
    `max_points`; `corrector`: replaces the default `BroydenCorrector(max_steps=15)`
    (`ChordCorrector(max_steps=15)` is the linear method from the same matrix);
    `newton`, `steps`, `detection`: fields that replace those of the ring's
    `NewtonSettings`, `StepControl` and `Detection`, e.g.
    `default_algorithm(sh, max_points=12, detection=dict(branch_points=False))`.

    **Raises:** `ValueError` from the settings' checks (an unknown field: `TypeError`).
    """
    n = shooting.num_unknowns
    w = np.full(n + 1, 1.0 / shooting.num_segments)
    w[-1] = 1.0
    # Newton's step criterion at 1e-8: near folds the bordered Jacobian's condition number
    # (~1e7 measured) puts round-off jitter of ~1e-9 on the iterates, and a 1e-10 criterion
    # then never triggers (measured: 9-12 iterations, then step collapse); the residual
    # itself is still checked at residual_tol.
    # The Broyden corrector: one Jacobian (151 ms at 32 x 64 Tsit5 steps) per point instead
    # of one per Newton step, each step one residual (7 ms), as the chord, with rank-one
    # secant updates that make it superlinear; with the quadratic predictor the default
    # diagram has 56 points in 646 corrector steps against the chord's 86 in 1016 from the
    # tangent predictor, the same folds, thresholds and covered circle (docs/numerics.md).
    # Turning points are located to 1e-6 in arclength, or to the first probe whose dp/ds
    # puts it within 1e-12 in beta_n of the turn (p(s) is quadratic there; the fold's
    # discretisation error is ~2e-10 against AUTO-07p NTST = 100; docs/numerics.md).
    ring_newton = NewtonSettings(rtol=1e-8, atol=1e-8, max_steps=12, residual_tol=1e-8)
    ring_steps = StepControl(ds=0.02, ds_min=1e-5, ds_max=0.3, easy_newton_steps=12, predictor="quadratic")
    ring_detection = Detection(null_rtol=1e-4, locate_atol=1e-6, locate_ptol=1e-12)
    return PseudoArclength(
        corrector=BroydenCorrector(max_steps=15) if corrector is None else corrector,
        newton=dataclasses.replace(ring_newton, **(newton or {})),
        steps=dataclasses.replace(ring_steps, **(steps or {})),
        detection=dataclasses.replace(ring_detection, **(detection or {})),
        weights=to_device(w),
        max_points=max_points,
    )


class BranchPointInfo(NamedTuple):
    """A branch point of the circular branch, identified from its null vectors."""

    beta_n: float
    family: str
    n: int
    null_dim: int
    u: np.ndarray
    tangent: np.ndarray
    null_vectors: np.ndarray


def identify_mode(null_vectors, shooting: Shooting, params: RingParameters):
    """Family and wavenumber of a null space at a circle bifurcation (module docstring).

    **Arguments:** `null_vectors`: `(N, k)` right null vectors in shooting unknowns.

    **Returns:** `(family, n)`.
    """
    amp_beta, amp_om3, spectrum = 0.0, 0.0, 0.0
    for v in np.asarray(null_vectors).T:
        dnodes = np.asarray(_nodes(shooting, jnp.asarray(v), params))
        # the fixed part of node 0 is not an unknown: its perturbation is zero by construction
        db, dw = dnodes[:, st.BETA], dnodes[:, st.OMEGA_III]
        amp_beta += float(np.sum(db**2))
        amp_om3 += float(np.sum(dw**2))
        field = db if np.sum(db**2) > np.sum(dw**2) else dw
        spectrum = spectrum + np.abs(np.fft.rfft(field))
    family = "ridge" if amp_beta > amp_om3 else "centerline"
    spectrum[0] = 0.0  # n >= 2 (eq:n-larger-than-2)
    return family, int(np.argmax(spectrum))


def _on_blocks(linear_solver: str, shooting: Shooting) -> bool:
    """Whether `linear_solver` (`"dense"`, `"block"`, `"auto"`) puts this discretisation on
    the structured route (:func:`solvers._solve.linear_route`)."""
    return linear_route(linear_solver, shooting.num_segments) == "block"


def _dense_svd(u, p, shooting, family, algorithm):
    """`(S, Vt)` of the dense shooting Jacobian `F_u` at `u` for `family`: from the
    continuation step's program (:func:`continuation._step.jacobian_at` with `algorithm`,
    the SVD in NumPy) where an `algorithm` is given, so that a job that continues
    branches compiles or loads no program for it; else the program of
    :func:`solvers.shooting.jacobian_svd`."""
    if algorithm is None:
        return tuple(np.asarray(a) for a in _jacobian_svd(to_device(u), p, shooting, family_code(family)))
    x = np.concatenate([np.asarray(u, dtype=float), [float(p.beta_n)]])
    J = np.asarray(jacobian_at(ring_problem(p, shooting, family, linear_solver="dense"), algorithm, x))
    _, S, Vt = np.linalg.svd(J[:, :-1])
    return S, Vt


def _circle_null_space(beta_n, params, shooting, k=2, linear_solver="auto", algorithm=None):
    p = params.replace(beta_n=beta_n)
    z, _ = _circle_unknowns(p, shooting)
    if _on_blocks(linear_solver, shooting):
        S, V = _block_null_space(z, p, shooting, family_code("none"), k)
        return np.asarray(z), np.asarray(S), np.asarray(V)
    S, Vt = _dense_svd(z, p, shooting, "none", algorithm)
    return np.asarray(z), S / S[0], Vt[-k:].T


#: the dense null spaces, of the plain BVP here and of each family's at the switch
#: (`augmented_null_vector`): one program, compiled once, in the circle's phase
_jacobian_svd = export_jit(jacobian_svd)
#: one program (evaluated op by op, the circle's unknowns compiled ~50 small programs)
_circle_unknowns = export_jit(circle_unknowns)
_block_null_space = export_jit(shooting_null_space)


@export_jit
def _nodes(shooting: Shooting, z, params: RingParameters):
    """`shooting.unpack(z, params).nodes` as one exported program, for host code (op by op,
    the unpacking and its state scale are ~30 small programs, each loaded in a new process;
    jitted, it is lowered again in each)."""
    return shooting.unpack(z, params).nodes


#: :func:`near_covered_circle` as one exported program, for host code
_near_covered_circle = export_jit(near_covered_circle)


def circle_tangent(params: RingParameters, shooting: Shooting, beta_n):
    """Tangent `(du/dbeta_n, 1)` of the circular branch (exact: the circle is known)."""
    _, dz = _circle_unknowns(params.replace(beta_n=float(beta_n)), shooting)
    return np.concatenate([np.asarray(dz), [1.0]])


def circle_bifurcations(params: RingParameters, shooting: Shooting, beta_n_bounds, ns=(2,),
                        families=("ridge", "centerline"), null_tol=1e-6, linear_solver: str = "auto",
                        algorithm=None):
    r"""Bifurcation points of the circular branch within `beta_n_bounds`, without the
    closed forms: detected and located from the exact Jacobian of the ODE in the frame
    co-rotating with the circle, one wavenumber at a time
    (:func:`stability.numeric_thresholds`), family from its null vector.  Each point is
    then checked in the shooting discretisation: the plain BVP's Jacobian must have a
    two-dimensional null space there (the O(2) double point; its dimension is recorded).
    `linear_solver` (as for :func:`ring_problem`): the null space from the SVD of the
    dense Jacobian, or by inverse iteration with its structured QR
    (:func:`solvers.block_linear.shooting_null_space`: the three smallest singular values).
    `algorithm`: the `PseudoArclength` the branches will be continued with; given, the
    dense Jacobian comes from the continuation step's program (compiled or loaded for
    the branches anyway) and its SVD from NumPy, instead of a program of its own.

    **Returns:** list of :class:`BranchPointInfo` sorted by `beta_n`.
    """
    return circle_branch_points(circle_thresholds(params, beta_n_bounds, ns, families), params, shooting, null_tol,
                                linear_solver, algorithm)


def circle_thresholds(params: RingParameters, beta_n_bounds, ns=(2,), families=("ridge", "centerline")):
    """The first half of :func:`circle_bifurcations`: `[(beta_n, family, n)]` of the
    circle's bifurcation points from the co-rotating Jacobian (no shooting)."""
    return [(bn, fam, int(n)) for n in ns for bn, fam in numeric_thresholds(params.Kr_bar, params.beta0, n, beta_n_bounds)
            if fam in families]


def circle_branch_points(thresholds, params: RingParameters, shooting: Shooting, null_tol=1e-6,
                         linear_solver: str = "auto", algorithm=None):
    """The second half of :func:`circle_bifurcations`: each of `thresholds`
    (:func:`circle_thresholds`) checked in the shooting discretisation, as a
    :class:`BranchPointInfo`, sorted by `beta_n`.  The thresholds on threads of their own
    (their dense SVDs, ~0.1 s each for `536 x 536` on one core, run in LAPACK without the
    GIL): the same points as one after the other."""

    def point(threshold):
        bn, fam, n = threshold
        z, S, V = _circle_null_space(bn, params, shooting, linear_solver=linear_solver, algorithm=algorithm)
        return BranchPointInfo(bn, fam, n, int(np.sum(S < null_tol)), z, circle_tangent(params, shooting, bn), V)

    if len(thresholds) > 1:
        with ThreadPoolExecutor(max_workers=min(len(thresholds), os.cpu_count() or 1),
                                thread_name_prefix="circle") as pool:
            found = list(pool.map(point, thresholds))
    else:
        found = [point(th) for th in thresholds]
    found.sort(key=lambda b: b.beta_n)
    return found


#: below this, the phase condition picks no direction of the plain null space (both of its
#: unit vectors satisfy it to round-off, or they are parallel: :func:`family_null_vector`)
PHASE_DEGENERATE = 1e-8


def family_null_vector(bp: BranchPointInfo, params: RingParameters, shooting: Shooting):
    r"""The null vector of the phase-conditioned Jacobian at a circle branch point, `(N,)`
    unit, from the plain BVP's null space `bp.null_vectors` (:func:`circle_branch_points`)
    without a Jacobian or an SVD, or `None` where that space does not determine it.

    The family's residual differs from the plain one only in two rows (module docstring):
    the relaxed periodicity condition `g - mu` (plain: `g`) and the phase condition
    $\beta'(0) + \Omega_{III}(0)$ (plain: `mu`).  A plain null vector has `dmu = 0` and
    `g' v = 0`, so it is a null vector of the family's Jacobian exactly where it satisfies
    the linearised phase condition: in the two-dimensional null space `(v_1, v_2)` of the
    O(2) double point that is $v = \phi(v_2) v_1 - \phi(v_1) v_2$, with $\phi(v)$ the
    phase condition of the direction `v` (the same vector as :func:`augmented_null_vector`'s
    SVD to 1e-13 - 6e-11 on the diagram's Dopri8 32 x 8 at the default scene's branch
    points for `n = 2, 3` and at `Kr_bar = 1000` and `50`; both are null vectors only to
    the discretisation's error at the closed-form threshold, ``tests``).  `None` where the
    plain null space has fewer than two directions, or where the combination is below
    :data:`PHASE_DEGENERATE` (both satisfy the phase condition, or they are parallel):
    then the family's null space is not one direction of it.
    """
    V = np.asarray(bp.null_vectors, dtype=float)
    if bp.null_dim < 2 or V.ndim != 2 or V.shape[1] < 2:
        return None
    p = params.replace(beta_n=bp.beta_n)

    def phase(v):  # beta' and Omega_III of node 0 are free, unscaled unknowns: linear in z
        node0 = np.asarray(_nodes(shooting, to_device(v), p))[0]
        return float(node0[st.BETA_P] + node0[st.OMEGA_III])

    f1, f2 = phase(V[:, -2]), phase(V[:, -1])
    v = f2 * V[:, -2] - f1 * V[:, -1]
    size = float(np.linalg.norm(v))  # hypot(f1, f2) for orthonormal null vectors
    if not size >= PHASE_DEGENERATE:
        return None
    return v / size


def augmented_null_vector(bp: BranchPointInfo, params: RingParameters, shooting: Shooting, family: str,
                          linear_solver: str = "auto", algorithm=None):
    """The null vector of the phase-conditioned Jacobian at a circle branch point (the
    copy of the mode that satisfies the phase condition), `(N,)`, and singular values
    (dense route: all, descending; block route: the two smallest over the largest,
    :func:`solvers.block_linear.shooting_null_space`); `algorithm` as for
    :func:`circle_bifurcations`."""
    u, p = jnp.asarray(bp.u), params.replace(beta_n=bp.beta_n)
    if _on_blocks(linear_solver, shooting):
        S, V = _block_null_space(u, p, shooting, family_code(family), 1)
        return np.asarray(V[:, -1]), np.asarray(S)
    S, Vt = _dense_svd(u, p, shooting, family, algorithm)
    return Vt[-1], S


#: branch_observables works in chunks of this many points (the last one padded), so that
#: branches of every length share one compilation
OBSERVABLE_CHUNK = 16


def branch_observables(u, p, args: RingArgs, points_per_segment: int = 8):
    """`I_r, I_c` (`eq:auto-buckling-indicators`), energy, `mu`, min beta and the
    `beta(s)` profile of each point of a branch, `u` `(P, N)`, `p` `(P,)`."""
    # the padding and the chunks in NumPy (op by op in JAX, each is a small program)
    u, p = np.asarray(u, dtype=np.float64), np.asarray(p, dtype=np.float64)
    P = u.shape[0]
    pad = -P % OBSERVABLE_CHUNK
    u = np.concatenate([u, np.repeat(u[-1:], pad, axis=0)])
    p = np.concatenate([p, np.repeat(p[-1:], pad, axis=0)])
    chunks = [_branch_observables(u[i:i + OBSERVABLE_CHUNK], p[i:i + OBSERVABLE_CHUNK], args, points_per_segment)
              for i in range(0, P + pad, OBSERVABLE_CHUNK)]
    return {k: np.concatenate([np.asarray(c[k]) for c in chunks])[:P] for k in chunks[0]}


@export_jit
def _branch_observables(u, p, args: RingArgs, points_per_segment: int):

    def one(u, p):
        params = _with(args, p)
        x = args.shooting.unpack(u, params)
        s, X = postprocess.dense_states(args.shooting, x.nodes, params, points_per_segment)
        I_r, I_c = postprocess.indicators(X)
        return dict(I_r=I_r, I_c=I_c, energy=postprocess.total_energy(X, params), mu=x.mu,
                    beta_min=jnp.minimum(jnp.min(X[:, st.BETA]), jnp.min(x.nodes[:, st.BETA])),
                    beta=X[:, st.BETA], s=s)

    return jax.lax.map(lambda a: one(*a), (u, p))


def _frozen(x) -> np.ndarray:
    """A read-only host copy of `x` (results are immutable)."""
    a = np.array(x)
    a.setflags(write=False)
    return a


class CoveredCircle(NamedTuple):
    """Where a branch passes through the `m`-times covered circle
    (:func:`covered_circle_multiplicity`): the turning point's `beta_n`."""

    beta_n: float
    m: int


def _branch_name(family: str, n) -> str:
    """`"<family>_n<n>"`: the name of a branch, and of its pieces in a diagram's store."""
    return f"{family}_n{int(n)}"


class RingBranch(eqx.Module):
    """A buckled branch of the ring with its observables (read-only host NumPy arrays,
    one row per point `P`).

    - `family`, `n`, `bifurcation`: the branch point on the circle it was switched from.
    - `beta_n` `(P,)`, `u` `(P, num_unknowns)`: the points (shooting unknowns).
    - `I_r`, `I_c` (`eq:auto-buckling-indicators`), `energy`, `beta_min`, `mu` `(P,)`;
      `beta` `(P, len(s))`: the profile $\\beta(s)$ on the grid `s`.
    - `folds`: located folds in `beta_n`; `covered_circles`: located turning points that
      are crossings of an `m`-covered circle, reported apart from folds.
    - `end_reason`, `newton_steps` `(P,)`, `refined` `(P,)` bool: computed with
      `follow_branch`'s `refine`.
    - `lengths` `(P, M)` or `None`: each point's mesh (:attr:`solvers.Shooting.lengths`)
      where the branch was followed with an adaptive mesh; `None` on the uniform mesh.

    :meth:`to_record` / :meth:`from_record` convert it to and from NumPy arrays and a
    JSON-able dict (an NPZ + JSON pair in the CLI's folder).
    """

    family: str
    n: int = eqx.field(converter=int)
    bifurcation: float = eqx.field(converter=float)
    beta_n: np.ndarray = eqx.field(converter=_frozen)
    u: np.ndarray = eqx.field(converter=_frozen)
    I_r: np.ndarray = eqx.field(converter=_frozen)
    I_c: np.ndarray = eqx.field(converter=_frozen)
    energy: np.ndarray = eqx.field(converter=_frozen)
    beta_min: np.ndarray = eqx.field(converter=_frozen)
    mu: np.ndarray = eqx.field(converter=_frozen)
    s: np.ndarray = eqx.field(converter=_frozen)
    beta: np.ndarray = eqx.field(converter=_frozen)
    folds: tuple[float, ...] = eqx.field(converter=lambda f: tuple(float(x) for x in f))
    end_reason: str
    newton_steps: np.ndarray = eqx.field(converter=_frozen)
    covered_circles: tuple[CoveredCircle, ...] = eqx.field(
        converter=lambda c: tuple(CoveredCircle(float(bn), int(m)) for bn, m in c))
    refined: np.ndarray = eqx.field(converter=lambda r: _frozen(np.asarray(r, dtype=bool)))
    lengths: np.ndarray | None = eqx.field(default=None, converter=lambda x: None if x is None else _frozen(x))

    #: the arrays of :meth:`to_record`, in this order
    ARRAYS = ("beta_n", "u", "I_r", "I_c", "energy", "beta_min", "mu", "s", "beta", "folds", "newton_steps",
              "refined")

    @property
    def name(self) -> str:
        """:func:`_branch_name` of its family and `n`, e.g. `"ridge_n2"`."""
        return _branch_name(self.family, self.n)

    def shooting_of(self, k: int, shooting: Shooting, refine: Shooting | None = None) -> Shooting:
        """The discretisation of point `k`: `refine` where it was refined, on its mesh."""
        sh = refine if bool(self.refined[k]) and refine is not None else shooting
        return sh if self.lengths is None else with_lengths(sh, self.lengths[k])

    def to_record(self):
        """`(arrays, meta)`: a dict of NumPy arrays (:data:`ARRAYS`, and `lengths` where
        there is a mesh) and a JSON-able dict (`family, n, bifurcation, folds,
        covered_circles` as `[{"beta_n", "m"}]`, `end_reason, num_points`)."""
        arrays = {k: np.asarray(self.folds, dtype=float) if k == "folds" else getattr(self, k)
                  for k in self.ARRAYS}
        if self.lengths is not None:
            arrays["lengths"] = self.lengths
        meta = dict(family=self.family, n=int(self.n), bifurcation=float(self.bifurcation), folds=list(self.folds),
                    covered_circles=[c._asdict() for c in self.covered_circles], end_reason=self.end_reason,
                    num_points=len(self.beta_n))
        return arrays, meta

    @classmethod
    def from_record(cls, arrays, meta) -> "RingBranch":
        """The branch of :meth:`to_record`'s `(arrays, meta)`.

        **Raises:** `ValueError` when an array or a key is missing.
        """
        missing = [k for k in cls.ARRAYS if k not in arrays] + [
            k for k in ("family", "n", "bifurcation", "folds", "end_reason") if k not in meta]
        if missing:
            raise ValueError(f"a RingBranch record needs {missing}, got arrays {sorted(arrays)} "
                             f"and meta {sorted(meta)}.")
        fields = {k: arrays[k] for k in cls.ARRAYS if k != "folds"}
        return cls(family=meta["family"], n=int(meta["n"]), bifurcation=float(meta["bifurcation"]),
                   folds=meta["folds"], end_reason=meta["end_reason"],
                   covered_circles=[(c["beta_n"], c["m"]) for c in meta.get("covered_circles", [])],
                   lengths=arrays["lengths"] if "lengths" in arrays else None, **fields)


#: a located turning point whose beta varies by less than this along the ring, and whose
#: mean sits this close to arccos(kappa_g / m), is an m-times covered circle
COVERED_CIRCLE_TOL = 1e-3


def covered_circle_multiplicity(u, p, args: RingArgs, tol: float = COVERED_CIRCLE_TOL) -> int:
    r"""`m >= 2` when the point `(u, p)` of a branch is the circle covered `m` times, else 0.

    Such a circle has uniform $\beta = \beta_m$ with $\Omega_{II} = m$, i.e.
    $\cos\beta_m = \kappa_g / m$ (`eq:kappaG-OmegaII`), no twist, and solves the BVP
    for every natural angle, like the simple circle (sec. 4).  A buckled branch that
    reaches it meets that second circular branch at one of its bifurcation points: the
    turning point in `beta_n` there is where the branch passes through the covered circle
    and comes back as its own shifted copy (measured on the default scene's centerline
    branch n = 2: beta spread 9e-6 and mean 1.27994 = arccos(kappa_g/3) - 2e-5 at the point
    nearest the turn), not a fold of the solution set, and is reported apart from folds.
    """
    params = _with(args, p)
    beta = np.asarray(_nodes(args.shooting, to_device(u), params))[:, st.BETA]
    if np.ptp(beta) > tol:
        return 0
    kappa_g = math.cos(float(params.beta0))  # params.kappa_g on the host
    m = kappa_g / math.cos(float(np.mean(beta)))
    k = int(round(m))
    if k >= 2 and abs(float(np.mean(beta)) - math.acos(kappa_g / k)) < tol:
        return k
    return 0


def end_reason(branch: Branch, mu_last: float, covered=(), args: RingArgs | None = None,
               beta_min: float | None = None) -> str:
    """A specific reason for the end of a buckled branch (which stop condition fired),
    with the last point's `beta_n` and `beta_min` (`beta_min`: the smallest `beta` of the
    last point, dense states and nodes; `None`: its nodes')."""
    if branch.num_points == 0:
        return branch.message
    u, p = to_device(branch.u[-1]), float(branch.p[-1])
    if beta_min is None and args is not None:
        beta_min = float(np.min(np.asarray(_nodes(args.shooting, u, _with(args, p)))[:, st.BETA]))
    at = f"beta_n = {p:.6f}" + ("" if beta_min is None else f", beta_min = {beta_min:.4g}")
    if branch.result != RESULTS.stop_condition:
        return f"{branch.message} (last point: {at})"
    tp = np.asarray(branch.tangents)[:, -1]
    turned = len(tp) >= 2 and tp[-1] * tp[-2] < 0
    if turned and args is not None and bool(_near_covered_circle(u, to_device(p), args)):
        if covered:
            cp, m = covered[-1]
            return (f"passed through the {m}-covered circle at beta_n = {cp:.6f}: beyond it the branch "
                    "retraces its own shifted copy")
        return ("stopped at a turning point next to a covered circle, but the located turning point "
                "is not one (see folds)")
    mu_stop = MU_STOP if args is None else float(_mu_stop(args))
    if abs(mu_last) > mu_stop:
        return (f"|mu| = {abs(mu_last):.1e} > {mu_stop:g} at {at}: the discretisation no longer resolves "
                "the solution (more steps per segment or more segments needed)")
    beta_stop = BETA_STOP if args is None else float(_beta_stop(args))
    if beta_stop <= BETA_EDGE:
        return f"beta reached the model's edge (a node's beta < BETA_EDGE = {BETA_EDGE:g}, sec. 4.2) at {at}"
    return (f"a node's beta < {beta_stop:g} (the uniform mesh's stop, short of the model's edge "
            f"BETA_EDGE = {BETA_EDGE:g}; follow_branch(mesh=...) goes on) at {at}")


def switch_amplitude(null_vector, bp: BranchPointInfo, params: RingParameters, shooting: Shooting,
                     amplitude: float) -> float:
    r"""The signed switching amplitude that puts the solution's phase where the
    continuation stays well conditioned: `|amplitude|` with the sign that makes the mode
    grow $\beta(0)$ (ridge family: $s = 0$ at a *maximum* of $\beta$) or
    $\Omega_{III}$ just after $s = 0$ (centerline family).  The null vector's sign from an
    SVD is arbitrary, and both signs give shifted copies of one branch, but not equally
    good ones: with $s = 0$ at a minimum of $\beta$ on the ridge branch, the pinned node
    sits where $\beta$ localises towards 0 after the fold, and the branch stalls there
    (measured: the smallest singular value of the weighted Jacobian drops from 5e-4 to
    3e-7 at the fold, then the steps collapse; ``docs/numerics.md``)."""
    dnodes = np.asarray(_nodes(shooting, to_device(null_vector), params.replace(beta_n=bp.beta_n)))
    lead = dnodes[0, st.BETA] if bp.family == "ridge" else dnodes[1, st.OMEGA_III]
    return abs(float(amplitude)) * (1.0 if lead >= 0 else -1.0)


def basin_amplitude(Kr_bar) -> float:
    """The switching amplitude measured to converge at `Kr_bar`:
    `BASIN_AMPLITUDE * min(1, BASIN_KR_BAR / Kr_bar)` (:data:`BASIN_AMPLITUDE`)."""
    return BASIN_AMPLITUDE * min(1.0, BASIN_KR_BAR / float(Kr_bar))


def _switch(problem, bp: BranchPointInfo, v, algorithm, amplitude: float, params: RingParameters,
            long_first_step: bool = True, **kwargs):
    """`switch_branch` at `amplitude`, and again at :func:`basin_amplitude` (same sign)
    where the first solve did not start the branch (no convergence, or a non-finite
    guess) and that amplitude is smaller.

    With `long_first_step`, the first step after the switched point is as long as the
    switch (`|amplitude|`, within the algorithm's `[ds, ds_max]`): the corrector has just
    converged over that distance, and the steps need not grow again from `steps.ds`
    (default diagram, with the refined piece started from the coarse piece's last step:
    50 points in 619 corrector steps against 56 in 646, the same folds, covered circle and
    stability changes, ``docs/numerics.md``); else `steps.ds`.

    **Returns:** `(branch, amplitudes tried)`."""
    steps = algorithm.steps

    def first(a):
        return min(float(steps.ds_max), max(float(steps.ds), abs(float(a)))) if long_first_step else None

    br = switch_branch(problem, bp.u, bp.beta_n, v, algorithm, amplitude, tangent_old=bp.tangent,
                       ds0=first(amplitude), **kwargs)
    tried = [amplitude]
    smaller = basin_amplitude(params.Kr_bar)
    if br.num_points == 0 and _did_not_start(br) and smaller < abs(amplitude):
        tried.append(math.copysign(smaller, amplitude))
        br = switch_branch(problem, bp.u, bp.beta_n, v, algorithm, tried[-1], tangent_old=bp.tangent,
                           ds0=first(tried[-1]), **kwargs)
    return br, tried


def _did_not_start(br: Branch) -> bool:
    return bool(br.result == RESULTS.initial_point_failed or br.result == RESULTS.nonfinite)


def follow_branch(bp: BranchPointInfo, params: RingParameters, shooting: Shooting, algorithm=None,
                  amplitude=0.05, beta_n_bounds=(-math.pi / 2, math.pi / 2), callback=None,
                  refine: Shooting | None = None, mesh: MeshAdaptation | None = None,
                  linear_solver: str = "auto") -> RingBranch:
    """Switch onto the buckled family at `bp` and continue it (stops: parameter bound,
    beta -> 0, |mu| growing past :data:`MU_STOP`, step too small, max points); folds are
    located by the bordered solve of `continuation/`.  The sign of `amplitude` is chosen
    by :func:`switch_amplitude` (only its size is used).  A switch that does not start at
    `amplitude` (its first solve diverges: the basin shrinks like `1 / Kr_bar`) is tried
    once more at :func:`basin_amplitude` where that is smaller (the stiff rings: 0.0031 at
    `Kr_bar = 2500`); if that fails too, the branch is empty and its end reason names both
    amplitudes and the scaling.

    `refine`: a finer discretisation with the same segments (so the same unknowns).  The
    branch is then followed with `shooting` while `|mu| <=` :data:`MU_REFINE`, and from the
    first point past it with `refine` (its start solve corrects that point onto the finer
    discretisation, on the hyperplane normal to its tangent, by the algorithm's corrector
    from the coarse Jacobian at that point, `Branch.last_jacobian`, with Newton as the
    fallback; its first step the coarse piece's last on the uniform mesh), to the usual
    stops.  The
    ridge branch needs fine steps only where `beta` localises towards 0 after its fold
    (``docs/numerics.md``).  `RingBranch.refined` marks the points computed with `refine`;
    `max_points` counts all points.

    `mesh`: `None` (the uniform mesh) or a :class:`solvers.MeshAdaptation`: the mesh
    follows the solution (:mod:`solvers.mesh`).  The branch is continued `mesh.every`
    points at a time; after each stretch the segment lengths are equidistributed from its
    last point, which is carried over to the new mesh with its tangent (when some length
    changes by more than `mesh.min_change`) and continued from there (its first point
    corrects the carried-over one; each stretch, the first included, starts from the
    algorithm's `steps.ds`).
    The branch then runs until a node's `beta` falls below `BETA_EDGE` (the model's edge)
    instead of :data:`BETA_STOP`, or another stop; `RingBranch.lengths` holds each
    point's mesh.

    `linear_solver`: the route of every linear solve (:func:`ring_problem`).  The
    switching direction is :func:`family_null_vector` (from `bp`'s null space, no solve)
    on the uniform mesh, else, or where that is `None`, :func:`augmented_null_vector` on
    the same route.

    **Raises:** `ValueError` if `refine` has another segment count.
    """
    if refine is not None and refine.num_segments != shooting.num_segments:
        raise ValueError(f"refine must have the same num_segments as shooting ({shooting.num_segments}), "
                         f"got {refine.num_segments}.")
    algorithm = algorithm or default_algorithm(shooting, detection=dict(branch_points=False))
    # the adaptive mesh's re-meshing takes other paths at round-off: with this direction
    # (1e-13 from the SVD's) one point of the n = 3 ridge branch ended unpolished
    v = family_null_vector(bp, params, shooting) if mesh is None else None
    if v is None:
        # on the uniform mesh the step's program gives the Jacobian (the adaptive mesh
        # continues on meshes of its own)
        v, _ = augmented_null_vector(bp, params, shooting, bp.family, linear_solver,
                                     algorithm=algorithm if mesh is None else None)
    amplitude = switch_amplitude(v, bp, params, shooting, amplitude)
    if mesh is not None:
        return _follow_adaptive(bp, params, shooting, refine, algorithm, v, amplitude, beta_n_bounds, callback, mesh,
                                linear_solver)
    problem = _first_piece_problem(params, shooting, bp.family, refine, linear_solver)
    br, tried = _switch(problem, bp, v, algorithm, amplitude, params, p_bounds=beta_n_bounds, callback=callback)
    if br.num_points == 0:
        return _empty_branch(bp, _switch_failure(br, tried, params))
    pieces = [(problem, br)]
    mu_last = float(ShootingUnknowns.mu_of(br.u[-1]))
    room = algorithm.max_points - br.num_points + 1  # the hand-over point is computed again
    if refine is not None and br.result == RESULTS.stop_condition and abs(mu_last) > MU_REFINE and room > 1:
        fine = ring_problem(params, refine, bp.family, linear_solver=linear_solver)
        offset = br.num_points - 1
        tick = None if callback is None else (lambda i, u, p: callback(offset + i, u, p))
        br_fine = continue_branch(fine, br.u[-1], br.p[-1], algorithm, p_bounds=beta_n_bounds,
                                  tangent0=br.tangents[-1], callback=tick, max_points=room,
                                  ds0=_last_step(br), jacobian0=br.last_jacobian)
        if br_fine.num_points:
            pieces = [(problem, _drop_last(br)), (fine, br_fine)]
    return _ring_branch(bp, [(prob, b, i > 0) for i, (prob, b) in enumerate(pieces)])


def _last_step(br: Branch):
    """The step that reached `br`'s last point, or `None` (`steps.ds`) where that is the
    start point (step 0: a piece of one point)."""
    ds = float(br.ds[-1])
    return ds if ds > 0 else None


def _first_piece_problem(params, shooting, family, refine, linear_solver):
    """The problem of :func:`follow_branch`'s first piece on the uniform mesh (stopped
    where `|mu|` passes :data:`MU_REFINE` when a `refine` takes over)."""
    return ring_problem(params, shooting, family, mu_stop=MU_STOP if refine is None else MU_REFINE,
                        linear_solver=linear_solver)


def prepare_continuation(params: RingParameters, shooting: Shooting, algorithm, refine: Shooting | None = None,
                         linear_solver: str = "auto") -> None:
    """Compile (or load) the continuation step that :func:`follow_branch` (uniform mesh)
    runs with these settings, by a start solve on the circle at `params.beta_n` (a point
    of the trivial branch: it converges at once).  The step's program does not depend on
    the family, the point or the refined discretisation's `pieces` (all traced), so a
    caller can compile it beside other work: the diagram does it while it finds the
    circle's bifurcation points (``docs/profile.md``)."""
    problem = _first_piece_problem(params, shooting, "ridge", refine, linear_solver)
    z, dz = _circle_unknowns(params, shooting)
    continue_branch(problem, z, params.beta_n, algorithm, tangent0=np.concatenate([np.asarray(dz), [1.0]]),
                    max_points=1)


def _switch_failure(br: Branch, amplitudes, params: RingParameters) -> str:
    """The end reason of a branch that did not start; where the switch's first solve did not
    converge or its guess was not finite, with the amplitudes tried and the measured
    scaling of the switch's basin (:data:`BASIN_AMPLITUDE`)."""
    if not _did_not_start(br):
        return br.message
    tried = ", then ".join(f"{abs(a):g}" for a in amplitudes)
    return (f"{br.message} (switching amplitude {tried} at Kr_bar = {float(params.Kr_bar):g}: the "
            "switch's basin shrinks like 1 / Kr_bar; measured to converge: 0.05 at Kr_bar = 155, 0.001 at 1e4, "
            "1e-5 at 1e6 with steps of that size; pass a smaller amplitude)")


def _empty_branch(bp: BranchPointInfo, reason: str) -> RingBranch:
    empty = np.zeros((0,))
    return RingBranch(family=bp.family, n=bp.n, bifurcation=bp.beta_n, beta_n=empty, u=np.zeros((0, len(bp.u))),
                      I_r=empty, I_c=empty, energy=empty, beta_min=empty, mu=empty, s=empty,
                      beta=np.zeros((0, 0)), folds=(), end_reason=reason, newton_steps=empty,
                      covered_circles=(), refined=np.zeros((0,), bool))


def _follow_adaptive(bp, params, shooting, refine, algorithm, v, amplitude, beta_n_bounds, callback,
                     adaptation: MeshAdaptation, linear_solver: str) -> RingBranch:
    """:func:`follow_branch` with `mesh=adaptation`: stretches of `adaptation.every` points,
    re-meshed in between (its docstring)."""
    M = shooting.num_segments
    current = [with_lengths(shooting, uniform_lengths(M)), None if refine is None else with_lengths(refine, uniform_lengths(M))]
    fine = False  # on `refine`, from the first point past MU_REFINE on `shooting`

    def problem_for():
        mu_stop = MU_REFINE if refine is not None and not fine else MU_STOP
        return ring_problem(params, current[fine], bp.family, mu_stop=mu_stop, beta_stop=BETA_EDGE,
                            linear_solver=linear_solver)

    chunk = adaptation.every + 1  # the first point of a stretch is the last of the one before
    w = np.asarray(algorithm.weights_for(len(bp.u) + 1, jnp.float64))
    done, pieces, reason = 0, [], None

    def tick():
        offset = done
        return None if callback is None else (lambda i, u, p: callback(offset + i, u, p))

    problem = problem_for()
    # every stretch from `steps.ds`, the first one included: it decides where the mesh is
    # first adapted, and with the switch's step (0.05) the points before the fold on the
    # adapted meshes agreed with a solve on the uniform mesh to 2.8e-8 in I_r, against 1e-8
    br, tried = _switch(problem, bp, v, algorithm, amplitude, params, long_first_step=False,
                        p_bounds=beta_n_bounds, callback=tick(), max_points=min(chunk, algorithm.max_points))
    if br.num_points == 0:
        return _empty_branch(bp, _switch_failure(br, tried, params))
    while True:
        room = algorithm.max_points - done - br.num_points + 1  # the stretch's last point is computed again
        mu_last = float(ShootingUnknowns.mu_of(br.u[-1]))
        full = br.result == RESULTS.max_points and br.num_points == chunk
        to_fine = (refine is not None and not fine and br.result == RESULTS.stop_condition
                   and abs(mu_last) > MU_REFINE)
        if room <= 1 or not (full or to_fine):
            pieces.append((problem, br, fine))
            break
        u0, p, t0 = br.u[-1], br.p[-1], br.tangents[-1]
        old = current[fine]
        meshes = [np.asarray(old.lengths)]  # the mesh to go on with, last the one it has
        if to_fine:
            fine = True
            current[1] = with_lengths(current[1], old.lengths)
        else:
            ell = np.asarray(adapted_lengths(jnp.asarray(u0), _with(problem.args, p), old, adaptation))
            if np.all(np.isfinite(ell)) and np.max(np.abs(np.log(ell / meshes[0]))) > math.log(adaptation.min_change):
                # the new mesh, and, should its carried-over point not converge, halfway to it
                half = np.sqrt(ell * meshes[0])
                meshes = [ell, half * (M / np.sum(half))] + meshes
        pieces.append((problem, _drop_last(br), fine and not to_fine))
        done += br.num_points - 1
        for ell in meshes:
            u, t = jnp.asarray(u0), t0
            if ell is not meshes[-1]:
                new = with_lengths(old, ell)
                u, du = transfer_point(u, jnp.asarray(p), jnp.asarray(t0[:-1]), jnp.asarray(t0[-1]),
                                       problem.args.params, problem.args.parameter, old, new)
                t = np.concatenate([np.asarray(du), t0[-1:]])
                t = t / host_wnorm(w, t)
            current = [None if c is None else with_lengths(c, ell) for c in current]
            problem_next = problem_for()
            nxt = continue_branch(problem_next, np.asarray(u), p, algorithm, p_bounds=beta_n_bounds, tangent0=t,
                                  callback=tick(), max_points=min(chunk, room))
            if nxt.num_points:
                break
        if nxt.num_points == 0:  # not even on the old mesh: the stretch before is the end
            pieces[-1] = (pieces[-1][0], br, pieces[-1][2])
            reason = end_reason(br, mu_last, (), problem.args) + f"; then: {nxt.message}"
            break
        problem, br = problem_next, nxt
    return _ring_branch(bp, pieces, reason)


def _drop_last(br: Branch) -> Branch:
    """`br` without its last point (the special points are kept: they lie before it)."""
    fields = ("u", "p", "tangents", "ds", "newton_steps", "residual_norm", "sigma_min", "det_sign", "valid")
    return eqx.tree_at(lambda b: tuple(getattr(b, f) for f in fields), br,
                       tuple(np.asarray(getattr(br, f))[:-1] for f in fields))


def _ring_branch(bp: BranchPointInfo, pieces, reason: str | None = None) -> RingBranch:
    """The :class:`RingBranch` of consecutive pieces `[(problem, Branch, refined)]` of one
    branch (observables of each piece with its own discretisation); `reason` replaces
    :func:`end_reason`."""
    obs, folds, covered, refined, lengths = [], [], [], [], []
    pieces = [(flag, problem, br) for problem, br, flag in pieces if br.num_points]
    meshed = any(problem.args.shooting.lengths is not None for _, problem, _ in pieces)
    for flag, problem, br in pieces:
        obs.append(branch_observables(br.u, br.p, problem.args))
        refined.append(np.full(br.num_points, bool(flag)))
        if meshed:
            ell = problem.args.shooting.lengths
            ell = np.ones(problem.args.shooting.num_segments) if ell is None else np.asarray(ell)
            lengths.append(np.repeat(ell[None], br.num_points, axis=0))
        for f in br.folds():
            if not f.located:
                continue
            m = covered_circle_multiplicity(f.u, f.p, problem.args)
            if m:
                covered.append((float(f.p), m))
            else:
                folds.append(float(f.p))
    cat = lambda k: np.concatenate([o[k] for o in obs])
    _, problem, last = pieces[-1]
    return RingBranch(
        family=bp.family, n=bp.n, bifurcation=bp.beta_n,
        beta_n=np.concatenate([np.asarray(b.p) for _, _, b in pieces]),
        u=np.concatenate([np.asarray(b.u) for _, _, b in pieces]),
        I_r=cat("I_r"), I_c=cat("I_c"), energy=cat("energy"), beta_min=cat("beta_min"), mu=cat("mu"),
        s=obs[0]["s"][0], beta=cat("beta"), folds=folds,
        end_reason=reason or end_reason(last, float(obs[-1]["mu"][-1]), covered, problem.args,
                                        float(obs[-1]["beta_min"][-1])),
        newton_steps=np.concatenate([np.asarray(b.newton_steps) for _, _, b in pieces]),
        covered_circles=covered, refined=np.concatenate(refined),
        lengths=np.concatenate(lengths) if meshed else None,
    )
