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
The continuation passes through it with the amplitude changing sign, so it is a turning
point of the varied parameter on the fold curve, located by the continuation's own fold
location (the zero of `dp/ds`).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._export_cache import export_jit
from ..base_state import transition_beta_n
from ..base_state.params import RingParameters
from ..continuation import RESULTS, ContinuationProblem, continue_branch
from ..model import state as st
from ..solvers.shooting import Shooting, circle_unknowns, family_code, shooting_residual
from .ring import BETA_STOP, MU_STOP, RingArgs, branch_observables, default_algorithm

FOLD_PARAMETERS = ("Kr_bar", "beta0")


class FoldArgs(eqx.Module):
    """Arguments of the fold system as a continuation problem.

    - `params`: the scene (`Kr_bar`, `beta0`; its `beta_n` is unused: an unknown).
    - `family`: the relaxation weights (:func:`solvers.shooting.family_code`).
    - `shooting`: the discretisation.
    - `border_b`, `border_c` `(N,)`: the bordering vectors (module docstring).
    - `parameter`: the continued parameter, `"Kr_bar"` or `"beta0"` (static).
    """

    params: RingParameters
    family: jax.Array
    shooting: Shooting
    border_b: jax.Array
    border_c: jax.Array
    parameter: str = eqx.field(static=True, default="beta0")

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
    J, F = _jacobian_and_F(x, sh, family)
    v, g, w = _bordered(J, b, c)
    direction = jnp.concatenate([v, jnp.zeros(3, x.dtype)])
    D = jax.jvp(lambda x_: _jacobian_and_F(x_, sh, family)[0], (x,), (direction,))[1]
    dx = jnp.concatenate([dy, dtheta])
    return jnp.concatenate([F, g[None]]), jnp.concatenate([J @ dx, -(w @ D @ dx)[None]])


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
