r"""The right-hand side $\mathcal{X}' = \Phi(\mathcal{X})$ of the 17-dim equivalent-rod ODE,
`eq:auto-differentialeq` (sec. 7), without symbolic algebra.

Kinematics: $R' = D_{III}$, $D_\mu' = \Omega\times D_\mu$ with
$\Omega = \Omega_{II} D_{II} + \Omega_{III} D_{III}$ and $\Omega_{II} = \kappa_g/\cos\beta$
(`eq:kappaG-OmegaII`), $N' = 0$ (`eq:2Strips-BalanceOfForce`), $\beta' = \beta'$.

The constitutive law (`eq:effectiveConstitutiveLaw`) gives
$f = (M_I, M_{II}, M_{III}, \Delta_{III})$ as a function of
$q = (\beta, \beta', \Omega_{III}, \Lambda_+, \Lambda_-)$.  The moment balance
`eq:2Strips-BalanceOfMoments` in frame components reads
$M_\mu' + (\Omega\times M)_\mu + (D_{III}\times N)_\mu = 0$ and the ridge balance
`eq:ridgeEquilibriumInCoordinates` $\Delta_{III}' - \Delta_I\Omega_{II} - Q_r(2\beta) = 0$.
With $f' = \partial_q f\cdot q'$ these are four linear equations in
$u = (\beta'', \Omega_{III}', \Lambda_+', \Lambda_-')$: one `jax.jacfwd` of the law and a
4x4 solve give $u$.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ..model import constitutive_law, omega_II_from_beta
from ..model import state as st
from ..model._ridge import AbstractRidgeLaw

#: |sigma| below this is treated as the edge of the model's domain (sec. 4.2)
SIGMA_MIN = 1e-6


def _law_outputs(q, kappa_g):
    """(M_I, M_II, M_III, Delta_I, Delta_III) at q = (beta, beta', Omega_III, L+, L-)."""
    beta, beta_p, Om3, Lp, Lm = q
    law = constitutive_law(beta, beta_p, omega_II_from_beta(beta, kappa_g), Om3, Lp, Lm)
    return jnp.concatenate([law.M, law.Delta[0:1], law.Delta[2:3]])


def highest_derivatives_system(X, kappa_g, ridge: AbstractRidgeLaw):
    """The 4x4 system `A u = b` for `u = (beta'', Omega_III', Lambda_+', Lambda_-')`.

    **Returns:** `(A, b)` with shapes `(4, 4)`, `(4,)`.
    """
    x = st.unpack(X)
    q = X[st.BETA:]
    law = lambda q: _law_outputs(q, kappa_g)
    J, f = jax.jacfwd(lambda q: (law(q), law(q)), has_aux=True)(q)
    Om2 = omega_II_from_beta(x.beta, kappa_g)
    D_I = jnp.cross(x.D_II, x.D_III)
    N_f = jnp.stack([x.N @ D_I, x.N @ x.D_II, x.N @ x.D_III])
    Om_f = jnp.stack([jnp.zeros_like(Om2), Om2, x.Omega_III])
    M_f = f[:3]
    e3_cross_N = jnp.stack([-N_f[1], N_f[0], jnp.zeros_like(N_f[0])])
    dM_target = -jnp.cross(Om_f, M_f) - e3_cross_N
    dDelta3_target = f[3] * Om2 + ridge.moment(2.0 * x.beta)
    target = jnp.concatenate([dM_target, dDelta3_target[None]])
    rows = J[jnp.array([0, 1, 2, 4])]  # d(M_I, M_II, M_III, Delta_III)/dq
    # q' = (beta', u): the beta-column multiplies the known beta'
    A = rows[:, 1:]
    b = target - rows[:, 0] * x.beta_p
    return A, b


def solve_highest_derivatives(A, b):
    r"""Solve `A u = b` using the structure of the law: $M_{III}$ and $\Delta_{III}$ do not
    depend on $\Lambda_\pm$, $M_{II}$ depends on $\Lambda_+$ only through
    $2\cos\beta\,\Lambda_+$ and $M_I$ on $\Lambda_-$ only through $-2\sin\beta\,\Lambda_-$.
    So a 2x2 solve (rows $M_{III}$, $\Delta_{III}$) gives $(\beta'', \Omega_{III}')$, then
    $\Lambda_+'$ and $\Lambda_-'$ follow.  The system is singular exactly where the 2x2
    determinant, $\cos\beta$ or $\sin\beta$ vanishes.

    **Returns:** `(u, det2)`.
    """
    det2 = A[2, 0] * A[3, 1] - A[2, 1] * A[3, 0]
    u0 = (b[2] * A[3, 1] - b[3] * A[2, 1]) / det2
    u1 = (A[2, 0] * b[3] - A[3, 0] * b[2]) / det2
    u2 = (b[1] - A[1, 0] * u0 - A[1, 1] * u1) / A[1, 2]
    u3 = (b[0] - A[0, 0] * u0 - A[0, 1] * u1) / A[0, 3]
    return jnp.stack([u0, u1, u2, u3]), det2


def phi_unchecked(X, kappa_g, ridge: AbstractRidgeLaw):
    r"""$\Phi(\mathcal{X})$ without domain checks: returns inf/NaN at $\sigma = 0$ or
    $\cos\beta = 0$.  Used inside the shooting integrator, whose caller turns non-finite
    results into a failure reason (`solvers.solve`)."""
    x = st.unpack(X)
    Om2 = omega_II_from_beta(x.beta, kappa_g)
    Omega = Om2 * x.D_II + x.Omega_III * x.D_III
    A, b = highest_derivatives_system(X, kappa_g, ridge)
    u, _ = solve_highest_derivatives(A, b)
    return jnp.concatenate([
        x.D_III,
        jnp.cross(Omega, x.D_III),
        jnp.cross(Omega, x.D_II),
        jnp.zeros(3, X.dtype),
        x.beta_p[None],
        u,
    ])


def phi(X, kappa_g, ridge: AbstractRidgeLaw):
    r"""$\Phi(\mathcal{X})$, `eq:auto-differentialeq`, with the degenerate points checked.

    **Arguments:** `X`: state `(17,)` (`model.state` layout); `kappa_g`: geodesic curvature
    ($\cos\beta_0$ in the units of sec. 7); `ridge`: hinge law.

    **Returns:** $\mathcal{X}'$, `(17,)`.

    **Raises:** (at run time, through `eqx.error_if`) when $|\sigma| < 10^{-6}$ ($\beta \to 0$,
    the edge of the model's domain, sec. 4.2, where `eq:explicitAverageModuli` divides by
    $\sigma^4$), when $\cos\beta \to 0$ ($\Omega_{II} = \kappa_g/\cos\beta$ blows up), or when
    the 4x4 system is singular or gives non-finite values.
    """
    beta = X[st.BETA]
    X = eqx.error_if(X, jnp.abs(jnp.cos(beta)) < SIGMA_MIN, "cos(beta) -> 0: Omega_II = kappa_g/cos(beta) is infinite")
    sg = omega_II_from_beta(beta, kappa_g) * jnp.sin(beta)
    X = eqx.error_if(X, jnp.abs(sg) < SIGMA_MIN, "sigma = Omega_II sin(beta) -> 0: beta reached 0, the edge of the model's domain (sec. 4.2)")
    A, b = highest_derivatives_system(X, kappa_g, ridge)
    _, det2 = solve_highest_derivatives(A, b)
    scale2 = jnp.abs(A[2:, :2]).max() ** 2
    X = eqx.error_if(X, ~(jnp.abs(det2) > 1e-14 * scale2), "the 4x4 system for (beta'', Omega_III', Lambda_+', Lambda_-') is singular")
    dX = phi_unchecked(X, kappa_g, ridge)
    return eqx.error_if(dX, ~jnp.all(jnp.isfinite(dX)), "Phi returned non-finite values")
