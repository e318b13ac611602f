r"""Criticality of the circle's bifurcations: the coefficient `a2` of the reduced
bifurcation equation at each branch point of the circular ring, by a Lyapunov-Schmidt
reduction of the shooting system (``docs/criticality.md``).

At a threshold $\beta_{n,c}$ of family `ridge` or `centerline` and wavenumber `n`
(`eq:RidgeModeCriterion`, `eq:centerlineModeCriterion`) the phase-conditioned shooting
residual $F(z, \beta_n)$ (:func:`solvers.shooting.shooting_residual`) has a one-dimensional
kernel $\varphi$ (the copy of the mode that satisfies the phase condition) and cokernel
$\psi$.  The buckled branch is
$z = z_0(\beta_n) + \alpha\varphi + \alpha^2 w_2 + O(\alpha^3)$,
$\beta_n - \beta_{n,c} = b_1\alpha + b_2\alpha^2 + O(\alpha^3)$, with $z_0$ the circle
(:func:`solvers.shooting.circle_unknowns`) and

- $b_1 = -\tfrac12\langle\psi, F_{zz}[\varphi,\varphi]\rangle / \langle\psi, L_1\varphi\rangle$,
  zero by symmetry (the shift by $\pi/n$ maps $\alpha$ to $-\alpha$: a pitchfork), and
  returned as a check;
- $L_0 w_2 = -\tfrac12 F_{zz}[\varphi,\varphi]$, $w_2 \perp \varphi$: one bordered solve;
- $b_2 = -\langle\psi, F_{zz}[\varphi, w_2] + \tfrac16 F_{zzz}[\varphi,\varphi,\varphi]\rangle
  / \langle\psi, L_1\varphi\rangle$,

where $L_0 = F_z$ at the branch point and $L_1 = \frac{d}{d\beta_n} F_z(z_0(\beta_n), \beta_n)$.
Every derivative is a `jax.jvp` of the residual (the two third-order terms are one
third derivative along the curve $t \mapsto z_0 + t\varphi + t^2 w_2$).

The **amplitude** `A` is measurable on any computed branch (:func:`mode_amplitude`): the
amplitude of the Fourier mode `n` of $\beta$ (ridge family) or of $\Omega_{III}$
(centerline family) along the ring, $A = \frac{2}{L}\left|\int_0^L f(s)\,e^{-ins}ds\right|$
(the DFT of the `M` shooting nodes).  With $A = c_1|\alpha| + O(\alpha^3)$, $c_1$ the
amplitude of $\varphi$'s field, the reduced equation is
$\beta_n - \beta_{n,c} = a_2 A^2 + O(A^4)$ with $a_2 = b_2 / c_1^2$.

**Sign.**  The mode `n` of the circle is stable above a ridge threshold and below a
centerline one (the prestress term of `eq:RidgeModeCriterion` grows as $\beta_n$ falls;
that of `eq:centerlineModeCriterion` must fall below $1 - 2n^2$): `stable_side` is `+1`
(ridge) or `-1` (centerline).  The bifurcation is **subcritical** when the buckled branch
leaves on the side where the circle's mode is stable, `sign(a2) == stable_side` (a
bistability window bounded by a fold), **supercritical** otherwise.

The critical $\beta_n$ is the closed-form threshold.  It is the singular point of the
shooting discretisation too, to the error of the discrete flow on the slowly varying
mode: the result records `singularity_offset`, the Newton step
$-\sigma_{min}/\langle\psi, L_1\varphi\rangle$ to the discretisation's singular point
(measured: 1e-16 for the default scene with Dopri8 32 x 8, ``docs/criticality.md``).
"""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from .._config import check_x64
from .._export_cache import export_jit
from .._validation import check_beta0, check_Kr_bar, check_n
from ..analysis import centerline_threshold, ridge_threshold
from ..base_state._params import RingParameters
from ..model import state as st
from ..solvers.shooting import (
    Shooting,
    check_dense_size,
    circle_unknowns,
    default_num_segments,
    family_code,
    ode_args,
    shooting_jacobian,
    state_scale,
)

CRITICALITY_FAMILIES = ("ridge", "centerline")

#: the side of the threshold on which the circle's mode is stable (module docstring)
STABLE_SIDE = {"ridge": 1, "centerline": -1}

#: the field whose Fourier mode `n` is the amplitude `A` of each family
AMPLITUDE_FIELD = {"ridge": st.BETA, "centerline": st.OMEGA_III}

VARY = ("Kr_bar", "beta0")


def default_criticality_shooting(Kr_bar) -> Shooting:
    """The discretisation of :func:`circle_criticality` by default: Dopri8 with 8 fixed steps
    on :func:`solvers.shooting.default_num_segments` segments (the diagram's at
    `Kr_bar = 155`: 32 segments)."""
    return Shooting(num_segments=default_num_segments(float(Kr_bar)), steps_per_segment=8, solver=diffrax.Dopri8())


def _check_family(family):
    if family not in CRITICALITY_FAMILIES:
        raise ValueError(f"family must be one of {CRITICALITY_FAMILIES}, got {family!r}.")


def _threshold(Kr_bar, beta0, family, n):
    return (ridge_threshold if family == "ridge" else centerline_threshold)(Kr_bar, beta0, n)


def _field_amplitude(field, n):
    """`(2/M) |sum_k f_k exp(-i n s_k)|` over the `M` equally spaced nodes `s_k = k L / M`."""
    M = field.shape[-1]
    angle = 2.0 * jnp.pi * n * jnp.arange(M, dtype=float) / M
    c, s = field @ jnp.cos(angle), field @ jnp.sin(angle)
    return 2.0 / M * jnp.sqrt(c**2 + s**2)


def mode_amplitude(u, params: RingParameters, shooting: Shooting, family: str, n):
    r"""The amplitude `A` of the critical mode on a computed point of a branch (module
    docstring): the amplitude of the Fourier mode `n` of $\beta$ (ridge) or
    $\Omega_{III}$ (centerline) at the `M` shooting nodes, $\beta(s) \approx
    \bar\beta + A\cos(n s + \theta)$.  To leading order it is $\sqrt2\,I_r / n$ (ridge) or
    $\sqrt2\,I_c$ (centerline), `eq:auto-buckling-indicators`.  Traced, vmappable over `u`.

    **Arguments:** `u`: shooting unknowns `(N,)` (or `(P, N)`); `params`: the ring at that
    point; `shooting`; `family`; `n`.

    **Raises:** `ValueError` for an unknown family.
    """
    _check_family(family)
    u = jnp.asarray(u)
    one = lambda z: _field_amplitude(shooting.unpack(z, params).nodes[:, AMPLITUDE_FIELD[family]], n)
    return jax.vmap(one)(u) if u.ndim == 2 else one(u)


def _ends_rows(e, scale):
    """The rows of :func:`solvers.shooting.shooting_residual` applied to tangents `e`
    `(M, 17)` of the segments' end states: the residual is affine in the end states (the
    continuity rows and the periodicity rows of `eq:auto-bcs`; the phase row holds none),
    so its derivatives of order >= 2 in the unknowns are these rows of the end states'."""
    XL = e[-1]
    per = jnp.concatenate([XL[st.R], XL[st.BETA][None], XL[st.BETA_P][None], XL[st.D_III_YZ], XL[st.D_II_Z][None]])
    return jnp.concatenate([(e[:-1] / scale[None, :]).ravel(), per, jnp.zeros(1, e.dtype)])


def _end_states(z, params: RingParameters, shooting: Shooting):
    """The segments' end states `(M, 17)` of the unknowns `z`, by `Shooting.integrate`
    (forward-mode differentiable to any order)."""
    nodes = shooting.unpack(z, params).nodes
    args = ode_args(params)
    return jax.vmap(lambda X: shooting.integrate(X, args))(nodes)


def _taylor3(f, t0):
    """The second and third derivatives at `t0` of a function of one scalar, by nested
    `jax.jvp`: `(f2, f3)`."""
    one = jnp.ones_like(t0)
    f1 = lambda t: jax.jvp(f, (t,), (one,))[1]
    f2 = lambda t: jax.jvp(f1, (t,), (one,))[1]
    return jax.jvp(f2, (t0,), (one,))


def _reduction(Kr_bar, beta0, beta_c, w, field_weights, n, shooting: Shooting):
    """The Lyapunov-Schmidt coefficients at the threshold `beta_c` (module docstring), as
    arrays: `a2, a1, c1, transversality, quadratic, singular_ratio, singularity_offset`."""
    params = lambda b: RingParameters(Kr_bar, beta0, b)
    circle = lambda b: circle_unknowns(params(b), shooting)[0]
    scale = state_scale(params(beta_c))
    rows = lambda e: _ends_rows(e, scale)
    z = circle(beta_c)
    N = z.shape[0]
    L0 = shooting_jacobian(z, params(beta_c), shooting, w)
    # bordering vectors from the SVD, held fixed: a2 does not depend on them
    U, S, Vt = jnp.linalg.svd(jax.lax.stop_gradient(L0))
    phi0, psi0 = Vt[-1], U[:, -1]
    B = jnp.block([[L0, psi0[:, None]], [phi0[None, :], jnp.zeros((1, 1))]])
    lu = jax.scipy.linalg.lu_factor(B)
    e = jnp.zeros(N + 1).at[-1].set(1.0)
    phi = jax.scipy.linalg.lu_solve(lu, e)[:N]
    psi = jax.scipy.linalg.lu_solve(lu, e, trans=1)[:N]

    # L1 phi = d/dbeta_n (F_z phi) along the circle: only the end states' part depends on
    # beta_n (the scale of the unknowns depends on Kr_bar alone)
    def dends_phi(b):
        return jax.jvp(lambda y: _end_states(y, params(b), shooting), (circle(b),), (phi,))[1]

    L1_phi = rows(jax.jvp(dends_phi, (beta_c,), (jnp.ones_like(beta_c),))[1])
    t0 = jnp.zeros_like(beta_c)
    # F_zz[phi, phi] along t -> z + t phi (its third derivative is not used)
    F2 = rows(_taylor3(lambda t: _end_states(z + t * phi, params(beta_c), shooting), t0)[0])
    w2 = jax.scipy.linalg.lu_solve(lu, jnp.concatenate([-0.5 * F2, jnp.zeros(1)]))[:N]
    # F_zzz[phi, phi, phi] + 6 F_zz[phi, w2]: the third derivative along t -> z + t phi + t^2 w2
    g3 = rows(_taylor3(lambda t: _end_states(z + t * phi + t**2 * w2, params(beta_c), shooting), t0)[1])
    den = psi @ L1_phi
    b1 = -0.5 * (psi @ F2) / den
    b2 = -(psi @ g3) / 6.0 / den
    nodes = shooting.unpack(phi, params(beta_c)).nodes
    c1 = _field_amplitude(nodes @ field_weights, n)  # the family's field: weights on the 17 components
    unit = jnp.linalg.norm(phi) * jnp.linalg.norm(psi)
    return dict(
        a2=b2 / c1**2,
        a1=b1 / c1,
        c1=c1,
        transversality=den / unit,
        quadratic=(psi @ F2) / (unit * jnp.linalg.norm(phi) * jnp.linalg.norm(F2)),
        singular_ratio=S[-1] / S[0],
        # phi0 . phi = 1: the Newton step -sigma_min / (d sigma_min / d beta_n)
        singularity_offset=-(psi0 @ (L0 @ phi0)) / (psi0 @ jax.lax.stop_gradient(L1_phi)),
    )


_reduction_program = export_jit(_reduction)


class Criticality(eqx.Module):
    r"""The criticality of one circle bifurcation (:func:`circle_criticality`; module
    docstring).

    - `family`, `n`: the branch point; `beta_n_crit`: its closed-form threshold.
    - `a2`: the coefficient of $\beta_n - \beta_{n,c} = a_2 A^2 + O(A^4)$, `A` of
      :func:`mode_amplitude`.
    - `a1`: the coefficient of the linear term, $\beta_n - \beta_{n,c} = a_1 A + a_2 A^2 + \dots$
      (from $F_{zz}[\varphi,\varphi]$), zero by symmetry (a check; measured ~1e-15); `quadratic`:
      $\langle\psi, F_{zz}[\varphi,\varphi]\rangle$ over the norms of $\psi$, $\varphi$
      (twice) and $F_{zz}[\varphi,\varphi]$.
    - `transversality`: $\langle\psi, L_1\varphi\rangle / (|\psi||\varphi|)$ (nonzero at a
      simple branch point).
    - `singular_ratio`: smallest over largest singular value of the shooting Jacobian
      at `beta_n_crit`; `singularity_offset`: the Newton step in $\beta_n$ from
      `beta_n_crit` to the discretisation's singular point.
    - `stable_side`: `+1` (ridge) or `-1` (centerline): the side of `beta_n_crit` where the
      circle's mode is stable.

    Fields are arrays (traced under `jax.jacfwd`); :attr:`criticality` needs a concrete `a2`.
    """

    family: str = eqx.field(static=True)
    n: int = eqx.field(static=True)
    beta_n_crit: jax.Array
    a2: jax.Array
    a1: jax.Array
    quadratic: jax.Array
    transversality: jax.Array
    singular_ratio: jax.Array
    singularity_offset: jax.Array

    def __check_init__(self):
        _check_family(self.family)
        check_n(self.n)

    @property
    def stable_side(self) -> int:
        return STABLE_SIDE[self.family]

    @property
    def criticality(self) -> str:
        """`"subcritical"` (the buckled branch leaves on the side where the circle's mode is
        stable), `"supercritical"`, or `"degenerate"` (`a2 == 0`).

        **Raises:** `ValueError` when `a2` is traced.
        """
        if isinstance(self.a2, jax.core.Tracer):
            raise ValueError("criticality needs a concrete a2 (it was called inside a JAX transformation).")
        a2 = float(self.a2)
        if a2 == 0.0:
            return "degenerate"
        return "subcritical" if (a2 > 0) == (self.stable_side > 0) else "supercritical"

    def to_dict(self) -> dict:
        """JSON-able: `family, n, beta_n_crit, a2, criticality` and the checks."""
        return dict(family=self.family, n=int(self.n), beta_n_crit=float(self.beta_n_crit), a2=float(self.a2),
                    criticality=self.criticality, a1=float(self.a1), transversality=float(self.transversality),
                    singular_ratio=float(self.singular_ratio), singularity_offset=float(self.singularity_offset))


def circle_criticality(params: RingParameters, family: str, n: int = 2, shooting: Shooting | None = None) -> Criticality:
    r"""The criticality of the circle's bifurcation of `family` and wavenumber `n` at
    `(params.Kr_bar, params.beta0)` (`params.beta_n` is not used): the Lyapunov-Schmidt
    coefficient `a2` on the shooting system (module docstring, ``docs/criticality.md``).
    One jitted program per discretisation (family and `n` are traced); traced in
    `(Kr_bar, beta0)`, so forward mode applies: `jax.jvp` equals central differences to
    6.4e-7 on Tsit5 16 x 8 (394 s to compile on 2 cores); with Dopri8 32 x 8 the
    `jax.jacfwd` program did not finish compiling (``docs/criticality.md``).

    **Arguments:**

    - `params`: the ring (concrete or traced `Kr_bar`, `beta0`).
    - `family`: `"ridge"` or `"centerline"`; `n`: an integer >= 2.
    - `shooting`: the discretisation (default :func:`default_criticality_shooting`).

    **Returns:** a :class:`Criticality`.

    **Raises:** `ValueError` for an unknown family, a bad `n`, `Kr_bar` or `beta0`, float64
    off, or a discretisation too large for a dense Jacobian.
    """
    check_x64()
    _check_family(family)
    check_n(n)
    check_Kr_bar(params.Kr_bar)
    check_beta0(params.beta0)
    if shooting is None:
        if isinstance(params.Kr_bar, jax.core.Tracer):
            raise ValueError("give a shooting explicitly when Kr_bar is traced (its segment count is static).")
        shooting = default_criticality_shooting(params.Kr_bar)
    check_dense_size(shooting)
    Kr_bar = jnp.asarray(params.Kr_bar, dtype=float)
    beta0 = jnp.asarray(params.beta0, dtype=float)
    beta_c = _threshold(Kr_bar, beta0, family, int(n))
    weights = jnp.zeros(st.STATE_SIZE).at[AMPLITUDE_FIELD[family]].set(1.0)
    out = _reduction_program(Kr_bar, beta0, beta_c, family_code(family), weights, jnp.asarray(float(n)), shooting)
    return Criticality(family=family, n=int(n), beta_n_crit=beta_c, a2=out["a2"], a1=out["a1"],
                       quadratic=out["quadratic"], transversality=out["transversality"],
                       singular_ratio=out["singular_ratio"], singularity_offset=out["singularity_offset"])


def _a2_at(params: RingParameters, family, n, shooting) -> float:
    return float(circle_criticality(params, family, n, shooting).a2)


def degenerate_point(params: RingParameters, family: str = "ridge", n: int = 2, vary: str = "beta0",
                     bracket=None, shooting: Shooting | None = None, xtol: float = 1e-12) -> dict:
    r"""Where the bifurcation of `family`, `n` changes criticality along its threshold curve:
    the value of `vary` at which `a2` (:func:`circle_criticality`) changes sign, the other
    parameter held at its value in `params`.  There the fold of the buckled branch merges
    into the branch point and the bistability window closes (``docs/criticality.md``).

    Brent's method (`scipy.optimize.brentq`) on `a2` over `bracket`, every evaluation one
    call of the jitted reduction (no derivative needed).

    **Arguments:** `params` (its `beta_n` is not used); `family`, `n`; `vary`: `"Kr_bar"`
    or `"beta0"`; `bracket`: `(lo, hi)` of the varied parameter; `shooting`: one
    discretisation for the whole bracket (default: :func:`default_criticality_shooting` at
    the largest `Kr_bar` of the bracket); `xtol`: Brent's tolerance on the parameter.

    **Returns:** `{"Kr_bar", "beta0", "beta_n"}` (floats): the degenerate point, `beta_n`
    its threshold.

    **Raises:** `ValueError` for an unknown `vary` or family, a bad bracket, or when `a2`
    has the same sign at both ends of the bracket (no sign change: its values are named).
    """
    if vary not in VARY:
        raise ValueError(f"vary must be one of {VARY}, got {vary!r}.")
    _check_family(family)
    check_n(n)
    if bracket is None or len(bracket) != 2 or not all(math.isfinite(float(b)) for b in bracket) or \
            not float(bracket[0]) < float(bracket[1]):
        raise ValueError(f"bracket must be two finite numbers (lo, hi) with lo < hi, got {bracket!r}.")
    lo, hi = (float(b) for b in bracket)
    (check_Kr_bar if vary == "Kr_bar" else check_beta0)(np.array([lo, hi]))
    at = lambda v: params.replace(**{vary: v})
    if shooting is None:
        shooting = default_criticality_shooting(hi if vary == "Kr_bar" else float(params.Kr_bar))
    f = lambda v: _a2_at(at(v), family, n, shooting)
    f_lo, f_hi = f(lo), f(hi)
    if not (np.isfinite(f_lo) and np.isfinite(f_hi)) or f_lo * f_hi > 0:
        raise ValueError(f"a2 of the {family} n = {n} bifurcation has no sign change in {vary} in [{lo}, {hi}]: "
                         f"a2 = {f_lo:.6g} at {lo} and {f_hi:.6g} at {hi} (a degenerate point needs a2 = 0 "
                         "between the ends of the bracket).")
    root = float(brentq(f, lo, hi, xtol=xtol, rtol=4 * np.finfo(float).eps))
    p = at(root)
    return dict(Kr_bar=float(p.Kr_bar), beta0=float(p.beta0),
                beta_n=float(_threshold(float(p.Kr_bar), float(p.beta0), family, int(n))))
