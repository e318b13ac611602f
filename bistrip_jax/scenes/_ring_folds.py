r"""Folds of the ring's buckled branches as solutions of one system, and their curves in a
second parameter (`Kr_bar` or `beta0`): the two-parameter continuation of AUTO-07p's
fold curves, for the shooting BVP of `eq:auto-BVP` (sec. 7).

**The fold system** (minimally augmented, Govaerts): unknowns `y = (z, beta_n)`, the
shooting unknowns and the natural curvature, residual

    G(y; Kr_bar, beta0) = [F(z; beta_n, Kr_bar, beta0); g(z, beta_n, Kr_bar, beta0)]

with `F` the ring's shooting residual (:func:`solvers.shooting.shooting_residual`, the
family's relaxation) and `g` the last unknown of the bordered system

    [[F_z, b], [c^T, 0]] [v; g] = [0; 1],

which vanishes exactly where `F_z` is singular (`b`, `c`: fixed border vectors, the left
and right null vectors of `F_z` at the fold the system starts from).  Its derivative is
`dg = -w^T (dF_z) v`, `w` from the transposed bordered system.  Both the Jacobian of `F`
and the second derivatives are exact forward-mode derivatives: `J = jax.jacfwd(F)` in
`x = (z, beta_n, Kr_bar, beta0)`, and `D = d/de J(x + e (v, 0, 0, 0))` (one `jax.jvp` of
the Jacobian), which by symmetry of `F_xx` gives `w^T F_xx[dx, v] = w^T D dx` for every
direction `dx` at once.  `G` is a `jax.custom_jvp` whose rule returns `[J dx; -w^T D dx]`:
`jax.jacfwd(G)` costs one Jacobian and one JVP of it, not one second derivative per
unknown, and `optimistix.root_find` differentiates the fold's location by the implicit
function theorem through the same rule.  The border vectors are constants (not
differentiated).

The circle at a branch point solves `G = 0` too (its `F_z` is singular): the fold curve
ends on that trivial curve at the **degenerate point**, where the fold's amplitude goes to
zero, the fold meets the branch point, the bistability window closes and the bifurcation
turns supercritical.  Near it `beta_n - beta_thr = a2 A^2 + a4 A^4` with `a2 -> 0`: the fold
`A^2 = -a2 / (2 a4)` has `beta_fold - beta_thr = -a2^2 / (4 a4)`, the square of the distance.
The fold curve stops where the fold's amplitude falls below `DEGENERATE_APPROACH` (next
to the crossing with the circle's curve, whose singular Jacobian stalls the corrector), and
the degenerate point is extrapolated to zero amplitude from folds solved at three fixed
amplitudes (`p` and `beta_n` are even in the amplitude of :func:`fold_amplitude`).

Measured (Dopri8 32 x 8, 2 shared CPU cores): the ridge `n = 2` curve of the default scene
in `beta0` at `Kr_bar = 155` runs from the fold 0.19560871068 at `beta0 = 0.535` (the
diagram's) down to the degenerate point `beta0 = 0.27213989`, `beta_n = 0.02439221`, whose
`beta_n` is the closed-form threshold there and whose `beta0` is the zero of `a2`
(`scenes.degenerate_point`, 0.2721398869) to 5e-9 (to 2e-9 when the curve is asked to
stop at `beta0 = 0.25`); the width at distances 2e-3 to 1.6e-2 from it grows with
exponent 2.02 (`tests/test_fold_curve.py`, slow).  The curve in `Kr_bar` at `beta0 =
0.535` ends at `Kr_bar = 44.23537391`, the zero of `a2` 44.23537387.  Towards
larger `beta0` the window widens (0.061 at `beta0 = 0.8`).  One fold solve from a
neighbour's fold (`beta0` 0.01 away) took 0.95 s warm with Tsit5 32 x 8, 4.6 s with
Dopri8 32 x 8.
"""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._export_cache import export_jit
from ..base_state._params import RingParameters
from ..continuation import (
    RESULTS,
    BroydenCorrector,
    ContinuationProblem,
    Detection,
    NewtonSettings,
    PseudoArclength,
    StepControl,
    continue_branch,
)
from ..model import state as st
from ..solvers import _postprocess as postprocess
from ..solvers.shooting import Shooting, family_code, shooting_residual
from ._criticality import _threshold as family_threshold
from ._ring import BETA_STOP, MU_STOP, circle_bifurcations, default_algorithm, follow_branch

FOLD_PARAMETERS = ("Kr_bar", "beta0")


class FoldArgs(eqx.Module):
    """Arguments of the fold system as a continuation problem.

    - `params`: the scene (`Kr_bar`, `beta0`; its `beta_n` is unused: an unknown).
    - `family`: the relaxation weights (:func:`solvers.shooting.family_code`).
    - `shooting`: the discretisation.
    - `border_b`, `border_c` `(N,)`: the bordering vectors (module docstring).
    - `parameter`: the continued parameter, `"Kr_bar"` or `"beta0"` (static).
    - `n`: the wavenumber of the branch (static): the mode of :func:`fold_amplitude`.
    """

    params: RingParameters
    family: jax.Array
    shooting: Shooting
    border_b: jax.Array
    border_c: jax.Array
    parameter: str = eqx.field(static=True, default="beta0")
    n: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        if self.parameter not in FOLD_PARAMETERS:
            raise ValueError(f"parameter must be one of {FOLD_PARAMETERS}, got {self.parameter!r}.")

    def theta(self, p):
        """`(Kr_bar, beta0)` with the continued one set to `p`."""
        if self.parameter == "Kr_bar":
            return jnp.stack([jnp.asarray(p, float), jnp.asarray(self.params.beta0, float)])
        return jnp.stack([jnp.asarray(self.params.Kr_bar, float), jnp.asarray(p, float)])


def _F_of_x(x, sh, family):
    """`F` at `x = (z, beta_n, Kr_bar, beta0)`."""
    return shooting_residual(x[:-3], RingParameters(x[-2], x[-1], x[-3]), sh, family)


def _jacobian_and_F(x, sh, family):
    return jax.jacfwd(lambda y: (_F_of_x(y, sh, family),) * 2, has_aux=True)(x)


def _bordered(J, b, c):
    """`(v, g, w)` of the bordered system with `F_z = J[:, :N]` (module docstring)."""
    n = b.shape[0]
    M = jnp.block([[J[:, :n], b[:, None]], [c[None, :], jnp.zeros((1, 1), J.dtype)]])
    e = jnp.zeros(n + 1, J.dtype).at[-1].set(1.0)
    lu = jax.scipy.linalg.lu_factor(M)
    vg = jax.scipy.linalg.lu_solve(lu, e)
    wh = jax.scipy.linalg.lu_solve(lu, e, trans=1)
    return vg[:n], vg[n], wh[:n]


def _fold_system_primal(static, y, theta, dynamic):
    sh, family, b, c = eqx.combine(dynamic, static)
    J, F = _jacobian_and_F(jnp.concatenate([y, theta]), sh, family)
    _, g, _ = _bordered(J, b, c)
    return jnp.concatenate([F, g[None]])


# the discretisation's static part is a non-differentiable argument (as solvers.shooting's
# flow); the border vectors and family weights get no tangent
_fold_system = jax.custom_jvp(_fold_system_primal, nondiff_argnums=(0,))


@_fold_system.defjvp
def _fold_system_jvp(static, primals, tangents):
    y, theta, dynamic = primals
    dy, dtheta, _ = tangents
    sh, family, b, c = eqx.combine(dynamic, static)
    x = jnp.concatenate([y, theta])
    # F's linearisation applies the segments' transition matrices block by block, so the
    # tangent costs O(M 17^2) per direction; `J @ dx` with the dense J would make every
    # materialisation of the fold Jacobian (a batch of N + 1 directions) a dense matmul
    F, F_lin = jax.linearize(lambda x_: _F_of_x(x_, sh, family), x)
    J = jax.vmap(F_lin, out_axes=1)(jnp.eye(x.shape[0], dtype=x.dtype))
    v, g, w = _bordered(J, b, c)
    direction = jnp.concatenate([v, jnp.zeros(3, x.dtype)])
    D = jax.jvp(lambda x_: _jacobian_and_F(x_, sh, family)[0], (x,), (direction,))[1]
    g_row = w @ D  # w^T F_xx[v, .]: one row, contracted once, not per direction
    dx = jnp.concatenate([dy, dtheta])
    return jnp.concatenate([F, g[None]]), jnp.concatenate([F_lin(dx), -(g_row @ dx)[None]])


def fold_system(y, theta, args: FoldArgs):
    r"""The fold system `G(y; theta)` (module docstring), `y = (z, beta_n)` `(N + 1,)`,
    `theta = (Kr_bar, beta0)`; shape `(N + 1,)`.  Differentiable in `y` and `theta`
    (forward mode, exact: a custom JVP rule); not in the border vectors."""
    dynamic, static = eqx.partition((args.shooting, args.family, jax.lax.stop_gradient(args.border_b),
                                     jax.lax.stop_gradient(args.border_c)), eqx.is_array)
    return _fold_system(static, y, theta, dynamic)


def fold_residual(u, p, args: FoldArgs):
    """The fold system as a continuation residual `G(u, p)`: `u = (z, beta_n)`, `p` the
    continued parameter (`args.parameter`)."""
    return fold_system(u, args.theta(p), args)


def fold_args(params: RingParameters, shooting: Shooting, family: str, y, parameter: str = "beta0",
              n: int = 2) -> FoldArgs:
    """The :class:`FoldArgs` whose border vectors are the left and right null vectors of
    `F_z` at `y = (z, beta_n)` (a fold, or a point near one: host SVD, once), for the branch
    of wavenumber `n`."""
    fam = family_code(family)
    x = jnp.concatenate([jnp.asarray(y), jnp.stack([jnp.asarray(params.Kr_bar, float),
                                                     jnp.asarray(params.beta0, float)])])
    J = np.asarray(_jacobian(x, shooting, fam))
    U, _, Vt = np.linalg.svd(J[:, :-3])
    return FoldArgs(params=params, family=fam, shooting=shooting, border_b=jnp.asarray(U[:, -1]),
                    border_c=jnp.asarray(Vt[-1]), parameter=parameter, n=int(n))


_jacobian = export_jit(lambda x, sh, family: _jacobian_and_F(x, sh, family)[0])

#: Newton tolerances of a fold solve: the fold system is regular at a fold, its iterates
#: settle to ~1e-13 (measured on the default scene, Dopri8 32 x 8: 4 steps)
FOLD_NEWTON_TOL = 1e-11


def newton_fold(theta, y0, args: FoldArgs, tol: float = FOLD_NEWTON_TOL, max_steps: int = 20):
    """:func:`solve_fold` with its tolerance (`rtol = atol = tol`, Cauchy termination) and
    the number of Newton steps: `(y, ok, num_steps)` (traced, not jitted)."""
    sol = optx.root_find(lambda y, th: fold_system(y, th, args), optx.Newton(rtol=tol, atol=tol), y0,
                         args=theta, max_steps=max_steps, throw=False)
    ok = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.isfinite(sol.value))
    return sol.value, ok, sol.stats["num_steps"]


@eqx.filter_jit
def solve_fold(theta, y0, args: FoldArgs, max_steps: int = 20):
    """The fold at `theta = (Kr_bar, beta0)` by `optimistix.Newton` on :func:`fold_system`
    from `y0 = (z, beta_n)` (traced; vmappable; differentiable in `theta` by the implicit
    function theorem: `optimistix`'s implicit adjoint through the exact JVP rule).

    **Returns:** `(y, ok)`: the solution `(z, beta_n)` and whether Newton converged.
    """
    y, ok, _ = newton_fold(theta, y0, args, FOLD_NEWTON_TOL, max_steps)
    return y, ok


def fold_beta_n(Kr_bar, beta0, y0, args: FoldArgs):
    """`beta_n` of the fold at `(Kr_bar, beta0)` from the guess `y0` (:func:`solve_fold`):
    `jax.jacfwd(fold_beta_n, argnums=(0, 1))` is `d beta_fold / d(Kr_bar, beta0)`."""
    return solve_fold(jnp.stack([jnp.asarray(Kr_bar, float), jnp.asarray(beta0, float)]), y0, args)[0][-1]


def fold_amplitude(y, theta, args: FoldArgs):
    r"""Signed amplitude of the buckled shape at a point of the fold system: the cosine
    coefficient of the mode `args.n` of `beta` over the `M` segment starts,
    $A = \frac{2}{M}\sum_k \beta_k \cos(n s_k)$ (0 on the circle; positive on the ridge
    branch, which has `s = 0` at a maximum of `beta`, :func:`scenes.ring.switch_amplitude`).

    It is an odd function of the branch's amplitude `alpha`: the shift of the ring by
    `L / (2 n)` maps the branch's `alpha` to `-alpha` and `cos(n s)` to `-cos(n s)` (on the
    nodes exactly when `2 n` divides `M`), so the parameters of the fold are even functions
    of `A`, with no `A^3` term (which `beta(0) - mean(beta)`, the even harmonics included,
    has): the degenerate point's extrapolation in `A^2` (:func:`locate_degenerate`) errs by
    `O(A^6)`."""
    params = RingParameters(theta[0], theta[1], y[-1])
    beta = args.shooting.unpack(y[:-1], params).nodes[:, st.BETA]
    M = beta.shape[0]
    return 2.0 / M * beta @ jnp.cos(2.0 * jnp.pi * args.n * jnp.arange(M, dtype=beta.dtype) / M)


#: the fold curve stops where the fold's amplitude (:func:`fold_amplitude`) falls below
#: this: the degenerate point is next, located from fold solves at fixed amplitudes
#: (:func:`locate_degenerate`).  The fold system has a second solution curve there (the
#: circle at its threshold), which the continuation's corrector meets: on the default
#: scene's beta0 curve its steps stalled at amplitude ~3e-4 (measured)
DEGENERATE_APPROACH = 1e-2

#: the amplitudes, as fractions of the last point's, of the fixed-amplitude fold solves
#: from which the degenerate point is extrapolated (`p` and `beta_n` are even in the
#: amplitude `A`: a quadratic in `A^2` through three solves leaves an error `O(A^6)`)
DEGENERATE_FRACTIONS = (0.8, 0.6, 0.4)


def _unresolved(u, p, args: FoldArgs):
    """The fold curve's stops: the model's edge (`beta` near 0, sec. 4.2, or `|mu|` past
    `MU_STOP`: the discretisation no longer resolves the fold), or the amplitude below
    :data:`DEGENERATE_APPROACH` (the degenerate point is next)."""
    th = args.theta(p)
    x = args.shooting.unpack(u[:-1], RingParameters(th[0], th[1], u[-1]))
    small = jnp.abs(fold_amplitude(u, th, args)) < DEGENERATE_APPROACH
    return (jnp.min(x.nodes[:, st.BETA]) < BETA_STOP) | (jnp.abs(x.mu) > MU_STOP) | small


@eqx.filter_jit
def solve_fold_at_amplitude(amplitude, y0, p0, args: FoldArgs, max_steps: int = 30):
    """The fold of signed amplitude `amplitude` (:func:`fold_amplitude`) on the fold
    curve: the fold system plus `fold_amplitude = amplitude`, in `(y, p)` with `p` the
    varied parameter, by `optimistix.Newton` from `(y0, p0)` (regular for `amplitude != 0`,
    where the fold curve is; at 0 it meets the circle's curve).

    A root is also one where Newton's step criterion did not trigger but the residual is
    below :data:`FOLD_NEWTON_TOL`: near the degenerate point `p` is ill-determined
    (measured on the default scene's curve in `Kr_bar`, at `A = 3.6e-3`: iterates of
    residual ~2e-15 whose `p` differ by ~1e-9 from one solve to the next, above the step
    criterion's `1e-11 |p|`, so that the solve ran out of steps at a root).

    **Returns:** `(y, p, ok)`.
    """
    x, ok = _solve_fold_at_amplitude(jnp.asarray(amplitude), jnp.asarray(y0), jnp.asarray(p0, float), args,
                                     max_steps)
    return x[:-1], x[-1], ok


@eqx.filter_jit
def _solve_fold_at_amplitude(amplitude, y0, p0, args: FoldArgs, max_steps: int):
    def residual(x, a):
        y, p = x[:-1], x[-1]
        th = args.theta(p)
        return jnp.concatenate([fold_system(y, th, args), (fold_amplitude(y, th, args) - a)[None]])

    x0 = jnp.concatenate([y0, p0[None]])
    sol = optx.root_find(residual, optx.Newton(rtol=FOLD_NEWTON_TOL, atol=FOLD_NEWTON_TOL), x0, args=amplitude,
                         max_steps=max_steps, throw=False)
    finite = jnp.all(jnp.isfinite(sol.value))
    small = jnp.max(jnp.abs(residual(sol.value, amplitude))) <= FOLD_NEWTON_TOL
    return sol.value, finite & ((sol.result == optx.RESULTS.successful) | small)


def locate_degenerate(y, p, args: FoldArgs):
    """The degenerate point next to the fold `(y, p)` of small amplitude `A0`: folds solved
    at the amplitudes :data:`DEGENERATE_FRACTIONS` `x A0` (:func:`solve_fold_at_amplitude`),
    then `p` and `beta_n` extrapolated to `A = 0` by a quadratic in `A^2` (both are even in
    `A`: the shapes of `A` and `-A` are shifted copies).

    **Returns:** `(p_star, beta_n_star, ys, ps, ok)`: the degenerate point and the solved
    folds (`ys` `(3, N + 1)`, `ps` `(3,)`).
    """
    A0 = float(fold_amplitude(jnp.asarray(y), args.theta(p), args))
    ys, ps, amps, ok = [], [], [], True
    yk, pk = jnp.asarray(y), jnp.asarray(float(p))
    for f in DEGENERATE_FRACTIONS:
        yk, pk, okk = solve_fold_at_amplitude(jnp.asarray(f * A0), yk, pk, args)
        ok = ok and bool(okk)
        ys.append(np.asarray(yk))
        ps.append(float(pk))
        amps.append(f * A0)
    a2 = np.asarray(amps) ** 2
    p_star = float(np.polyval(np.polyfit(a2, ps, 2), 0.0))
    bn_star = float(np.polyval(np.polyfit(a2, [yk_[-1] for yk_ in ys], 2), 0.0))
    return p_star, bn_star, np.stack(ys), np.asarray(ps), ok


def _turned(u, p, args):
    """Stop at every turning point of the varied parameter (a cusp of folds)."""
    return jnp.array(True)


def fold_problem(args: FoldArgs) -> ContinuationProblem:
    """The fold curve as a continuation problem in `(u, p) = ((z, beta_n), args.parameter)`."""
    return ContinuationProblem(fold_residual, args, stop_condition=_unresolved, stop_at_turn=_turned)


@export_jit
def _observables(y, theta, sh: Shooting):
    def one(a):
        yi, th = a
        params = RingParameters(th[0], th[1], yi[-1])
        _, X = postprocess.dense_states(sh, sh.unpack(yi[:-1], params).nodes, params, 8)
        return postprocess.indicators(X)[0]

    return jax.lax.map(one, (y, theta))


def _frozen(x) -> np.ndarray:
    a = np.array(x, dtype=float)
    a.setflags(write=False)
    return a


class FoldCurve(eqx.Module):
    """A fold curve of the ring (read-only host arrays, one row per point `P`).

    - `family`, `n`: the branch whose fold it is; `vary`: the varied parameter.
    - `Kr_bar`, `beta0`, `beta_n`, `I_r` `(P,)`: the folds along the curve
      (`I_r`: `eq:auto-buckling-indicators` of the fold's shape); `threshold` `(P,)`: the
      circle's threshold of the family there (`analysis.ridge_threshold` or
      `centerline_threshold`, closed forms), so that
      `beta_n - threshold` is the bistability window's width; `u` `(P, N + 1)`: the fold
      system's unknowns `(z, beta_n)`.
    - `at_Kr_bar`, `at_beta0`, `at_beta_n`, `at_I_r`: the fold solved exactly at each
      requested value of the varied parameter (`NaN` where the curve does not reach it).
    - `degenerate`: `{Kr_bar, beta0, beta_n}` where the fold meets the branch point (the
      window closes), or `None`; `end_reason`.
    """

    family: str
    n: int
    vary: str
    Kr_bar: np.ndarray = eqx.field(converter=_frozen)
    beta0: np.ndarray = eqx.field(converter=_frozen)
    beta_n: np.ndarray = eqx.field(converter=_frozen)
    I_r: np.ndarray = eqx.field(converter=_frozen)
    threshold: np.ndarray = eqx.field(converter=_frozen)
    u: np.ndarray = eqx.field(converter=_frozen)
    at_Kr_bar: np.ndarray = eqx.field(converter=_frozen)
    at_beta0: np.ndarray = eqx.field(converter=_frozen)
    at_beta_n: np.ndarray = eqx.field(converter=_frozen)
    at_I_r: np.ndarray = eqx.field(converter=_frozen)
    degenerate: dict | None
    end_reason: str

    def points(self) -> list:
        """The points as a list of `{Kr_bar, beta0, beta_n, I_r}` (JSON-able)."""
        return _records(self.Kr_bar, self.beta0, self.beta_n, self.I_r)

    def at(self) -> list:
        """The requested folds as a list of `{Kr_bar, beta0, beta_n, I_r}` (`None` where the
        curve does not reach the value)."""
        return _records(self.at_Kr_bar, self.at_beta0, self.at_beta_n, self.at_I_r)


def _records(K, b0, bn, I_r):
    fin = lambda x: float(x) if np.isfinite(x) else None
    return [dict(Kr_bar=fin(k), beta0=fin(b), beta_n=fin(n), I_r=fin(i)) for k, b, n, i in zip(K, b0, bn, I_r)]


def default_fold_shooting() -> Shooting:
    """The diagram's coarse discretisation (Dopri8, 32 segments x 8 steps), so that the
    fold curve passes through the diagram's folds."""
    return Shooting(num_segments=32, steps_per_segment=8, solver=diffrax.Dopri8())


def fold_algorithm(shooting: Shooting, span: float, max_points: int = 200) -> PseudoArclength:
    """Pseudo-arclength settings of a fold curve: the weighted norm averages the shooting
    unknowns over the segments (as `scenes.ring.default_algorithm`), weighs `beta_n` by 1
    and the varied parameter by `1 / span^2`, so that the requested span is an arclength
    of about 1.  The corrector and predictor of the diagram's branches (Broyden from the
    last point's Jacobian, the quadratic predictor): `bistrip fold-curve --vary beta0
    --to 0.3` warm in 27.5 / 27.1 s (16 points) against 34.3 / 35.5 s with the chord and
    the tangent predictor (22 points), the fold at `beta0 = 0.3` the same to 2e-13
    (2-core AMD EPYC, ``docs/numerics.md``)."""
    n = shooting.num_unknowns
    w = np.full(n + 2, 1.0 / shooting.num_segments)
    w[-2], w[-1] = 1.0, 1.0 / span**2
    return PseudoArclength(
        corrector=BroydenCorrector(max_steps=15),
        newton=NewtonSettings(rtol=1e-9, atol=1e-9, max_steps=12, residual_tol=1e-8),
        steps=StepControl(ds=0.02, ds_min=1e-6, ds_max=0.1, easy_newton_steps=8, predictor="quadratic"),
        detection=Detection(branch_points=False, locate_atol=1e-7),
        weights=jnp.asarray(w), max_points=max_points)


def _check_range(vary, p0, to):
    lo, hi = {"Kr_bar": (0.0, math.inf), "beta0": (0.0, math.pi / 2)}[vary]
    if not (lo < to < hi):
        raise ValueError(f"--to / to for {vary} must lie in ({lo:g}, {hi:g}) (the model's domain), got {to!r}.")
    if to == p0:
        raise ValueError(f"to must differ from the start value of {vary} ({p0!r}), got {to!r}.")


def start_fold(params: RingParameters, shooting: Shooting, family: str = "ridge", n: int = 2):
    """The first fold of the `family`, `n` branch at `params`, from a branch continuation
    (`scenes.ring.follow_branch`: the diagram's route), refined by :func:`solve_fold`.

    **Returns:** `(y, args)`: the fold's `(z, beta_n)` and its :class:`FoldArgs`.

    **Raises:** `ValueError` when the branch has no fold (a supercritical bifurcation: no
    bistability window) or the circle has no such branch point.
    """
    bps = [b for b in circle_bifurcations(params, shooting, (-math.pi / 2, math.pi / 2), ns=(n,),
                                          families=(family,)) if b.family == family and b.n == n]
    if not bps:
        raise ValueError(f"the circle at Kr_bar = {float(params.Kr_bar):g}, beta0 = {float(params.beta0):g} "
                         f"has no {family} branch point n = {n}: no fold to follow.")
    # the fold along the branch to the arclength tolerance alone (Detection.locate_ptol off):
    # the fold curves' steps depend on their start to round-off, and with the 1e-12 tolerance
    # in beta_n (a start 1.7e-13 away) the curve in Kr_bar down from the default scene stopped
    # before its degenerate point (the slow test of that point; docs/numerics.md)
    algorithm = default_algorithm(shooting, detection=dict(branch_points=False, locate_ptol=0.0))
    br = follow_branch(bps[0], params, shooting, algorithm)
    if not br.folds:
        # a branch that ran to the model's edge without a fold is supercritical; one that
        # the discretisation stopped first (|mu|) may have a fold further on
        unresolved = "discretisation" in br.end_reason
        why = ("the discretisation stopped the branch before any fold: more segments or steps may reach it"
               if unresolved else f"the bifurcation at beta_n = {bps[0].beta_n:.6f} is supercritical: no "
               "bistability window")
        raise ValueError(
            f"the {family} branch n = {n} at Kr_bar = {float(params.Kr_bar):g}, beta0 = {float(params.beta0):g} "
            f"has no fold ({why}; branch end: {br.end_reason}).")
    i = int(np.argmin(np.abs(br.beta_n - br.folds[0])))
    y0 = np.concatenate([br.u[i], [br.folds[0]]])
    args = fold_args(params, shooting, family, y0, n=n)
    theta = jnp.asarray([float(params.Kr_bar), float(params.beta0)])
    y, ok = solve_fold(theta, jnp.asarray(y0), args)
    if not bool(ok):
        raise ValueError(f"the fold system did not converge from the branch's fold at beta_n = {br.folds[0]:.8f}.")
    return np.asarray(y), fold_args(params, shooting, family, y, n=n)


def _solve_at(curve_u, curve_p, value, args: FoldArgs):
    """The fold at the varied parameter `value`, from the curve's points bracketing it
    (linear interpolation as the guess); `None` where no segment brackets it."""
    for k in range(len(curve_p) - 1):
        a, b = curve_p[k], curve_p[k + 1]
        if min(a, b) <= value <= max(a, b) and a != b:
            t = (value - a) / (b - a)
            y0 = (1 - t) * curve_u[k] + t * curve_u[k + 1]
            y, ok = solve_fold(args.theta(value), jnp.asarray(y0), args)
            if bool(ok):
                return np.asarray(y)
    return None


def fold_curve(params: RingParameters, family: str = "ridge", n: int = 2, vary: str = "beta0", to: float = 0.6,
               at=(), shooting: Shooting | None = None, max_points: int = 200, start=None) -> FoldCurve:
    r"""The fold curve of the `family`, `n` branch from the scene `params` to `vary = to`
    (module docstring), by pseudo-arclength on the fold system in `((z, beta_n), vary)`.

    **Arguments:** `params`: the start scene (its `beta_n` unused); `family`, `n`: the
    branch; `vary`: `"Kr_bar"` or `"beta0"`; `to`: the end value of `vary`; `at`: values
    of `vary` at which the fold is solved exactly; `shooting`: the discretisation (default
    :func:`default_fold_shooting`); `max_points`; `start`: `(y, args)` of
    :func:`start_fold` when already known.

    **Returns:** a :class:`FoldCurve`.  It ends at `to` ("reached to = ..."), at the
    model's edge (`beta` -> 0 or `|mu|` past `MU_STOP`), at the degenerate point (located:
    `degenerate`), or where the continuation failed (its message).

    **Raises:** `ValueError` for an unknown `vary`, `to` equal to the start or outside the
    model's domain (`Kr_bar > 0`, `0 < beta0 < pi/2`), or a branch without a fold
    (:func:`start_fold`).
    """
    if vary not in FOLD_PARAMETERS:
        raise ValueError(f"vary must be one of {FOLD_PARAMETERS}, got {vary!r}.")
    p0 = float(getattr(params, vary))
    to = float(to)
    _check_range(vary, p0, to)
    sh = default_fold_shooting() if shooting is None else shooting
    y0, args = start_fold(params, sh, family, n) if start is None else start
    args = FoldArgs(params=args.params, family=args.family, shooting=args.shooting, border_b=args.border_b,
                    border_c=args.border_c, parameter=vary, n=args.n)
    problem = fold_problem(args)
    span = abs(to - p0)
    alg = fold_algorithm(sh, span, max_points)
    direction = 1 if to > p0 else -1
    # the start side's bound lies one span behind the start, so the start is inside
    bounds = (min(to, p0 - span), max(to, p0 + span)) if vary == "beta0" else (
        max(min(to, p0 - span), 1e-6), max(to, p0 + span))
    if vary == "beta0":
        bounds = (max(bounds[0], 1e-6), min(bounds[1], math.pi / 2 - 1e-6))
    br = continue_branch(problem, jnp.asarray(y0), p0, alg, direction=direction, p_bounds=bounds)
    U, P = np.asarray(br.u), np.asarray(br.p)
    degenerate = None
    end = br.message
    turns = [f for f in br.folds() if f.located]
    last_small = len(P) > 0 and abs(float(fold_amplitude(jnp.asarray(U[-1]), args.theta(P[-1]), args))) \
        < DEGENERATE_APPROACH
    if br.result == RESULTS.stop_condition and last_small:
        p_star, bn_star, ys, ps, ok = locate_degenerate(U[-1], P[-1], args)
        if ok:
            th = np.asarray(args.theta(p_star))
            degenerate = dict(Kr_bar=float(th[0]), beta0=float(th[1]), beta_n=bn_star)
            end = (f"degenerate point at {vary} = {p_star:.8f}: the fold meets the branch point "
                   "(amplitude 0), the bistability window closes and the bifurcation turns supercritical")
            U, P = np.concatenate([U, ys]), np.concatenate([P, ps])
        else:
            end = "the fold's amplitude fell to 0 but the fixed-amplitude solves next to it did not converge"
    elif turns:
        f = turns[0]
        amp = float(fold_amplitude(jnp.asarray(f.u), args.theta(f.p), args))
        end = f"turning point of {vary} at {float(f.p):.8f} (a cusp of folds, amplitude {amp:.3g})"
        keep = np.arange(len(P)) <= f.index
        U, P = U[keep], P[keep]
    elif br.result == RESULTS.p_bound and abs(P[-1] - to) < 1e-12:
        end = f"reached {vary} = {to:g}"
    elif br.result == RESULTS.stop_condition:
        end = "the model's edge: beta reached 0 or |mu| > MU_STOP (the discretisation no longer resolves the fold)"
    theta = np.stack([np.asarray(args.theta(p)) for p in P]) if len(P) else np.zeros((0, 2))
    I_r = np.asarray(_observables(jnp.asarray(U), jnp.asarray(theta), sh)) if len(P) else np.zeros(0)
    at = [float(a) for a in np.atleast_1d(np.asarray(at, dtype=float))]
    at_y = [_solve_at(U, P, a, args) for a in at]
    at_th = np.stack([np.asarray(args.theta(a)) for a in at]) if at else np.zeros((0, 2))
    at_bn = np.array([np.nan if y is None else y[-1] for y in at_y])
    ok = [k for k, y in enumerate(at_y) if y is not None]
    at_I = np.full(len(at), np.nan)
    if ok:
        at_I[ok] = np.asarray(_observables(jnp.asarray(np.stack([at_y[k] for k in ok])),
                                           jnp.asarray(at_th[ok]), sh))
    thr = np.asarray(family_threshold(theta[:, 0], theta[:, 1], family, n)) if len(P) else np.zeros(0)
    return FoldCurve(family=family, n=int(n), vary=vary, Kr_bar=theta[:, 0], beta0=theta[:, 1],
                     beta_n=U[:, -1] if len(P) else np.zeros(0), I_r=I_r, threshold=thr, u=U, at_Kr_bar=at_th[:, 0], at_beta0=at_th[:, 1],
                     at_beta_n=at_bn, at_I_r=at_I, degenerate=degenerate, end_reason=end)
