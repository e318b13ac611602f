r"""The multipliers, the KKT residual and the second variation of the discrete energy of
:mod:`stability.energy` at a KKT point.

**Second variation**: at a KKT point ($\nabla\mathcal{E}_h + J^T\lambda = 0$, $g = 0$,
$J = \partial g/\partial x$, $\lambda$ by least squares), the second variation on the
admissible perturbations is the Hessian of the Lagrangian $\mathcal{E}_h + \lambda\cdot g$
projected on the null space of $J$ (an orthonormal basis `Z` from the SVD).  Divided by
`h` (the mass matrix of the grid is `h I`), its eigenvalues approximate those of the
continuum second variation in the metric $\int(\delta\beta^2 + \delta\Omega_{III}^2)\,ds$.
The shift along `s` is a symmetry of the continuum problem (of the discrete one only for
shifts by whole cells): its direction, the spectral derivative of the fields along `s`,
is projected out of the basis (moved to the top of the spectrum, where it is not counted)
whenever it is not negligible (on the circle it vanishes).
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..base_state._params import RING_LENGTH, RingParameters
from ._energy import EnergyGrid, closure, discrete_energy, join, lagrangian, split
from ._lagrangian_derivatives import closure_jacobian, lagrangian_derivatives

#: an eigenvalue counts as negative below -UNSTABLE_RTOL * max|eigenvalue| (module doc
#: of `stability.equilibrium`): the largest eigenvalue grows like 1/h^2, round-off on the
#: projected Hessian is ~1e-16 of it, grid and polish errors far below this relative level
UNSTABLE_RTOL = 1e-10

#: the shift direction is removed when its norm (per unit length, relative to the state's
#: own norm) exceeds this; on the circle it is ~0 and nothing is removed
SHIFT_ATOL = 1e-9


@eqx.filter_jit
def multipliers(x, params: RingParameters, grid: EnergyGrid):
    r"""$\lambda$ minimising $|\nabla\mathcal{E}_h + J^T\lambda|$ (least squares), `(6,)`."""
    gE = jax.grad(discrete_energy)(x, params, grid)
    return jnp.linalg.lstsq(closure_jacobian(x, params, grid).T, -gE)[0]


def kkt_residual(x, params: RingParameters, grid: EnergyGrid, lam=None):
    r"""`(stationarity, closure)`: $\max|\nabla\mathcal{E}_h + J^T\lambda| / h$ with the
    least-squares $\lambda$ (the discrete Euler-Lagrange residual per unit length, comparable
    across grids) and $\max|g|$; `lam`: those multipliers when already computed
    (:func:`multipliers` of the same `x`)."""
    lam = multipliers(x, params, grid) if lam is None else lam
    gL = jax.grad(lagrangian)(x, lam, params, grid)
    return jnp.max(jnp.abs(gL)) / grid.h, jnp.max(jnp.abs(closure(x, params, grid)))


def _periodic_derivative(f, length):
    n = f.shape[-1]
    k = np.fft.fftfreq(n, d=1.0 / n)
    if n % 2 == 0:
        k[n // 2] = 0.0  # the Nyquist mode has no odd derivative on the grid
    ik = jnp.asarray(1j * (2.0 * np.pi / length) * k)
    return jnp.real(jnp.fft.ifft(ik * jnp.fft.fft(f.astype(ik.dtype))))


def shift_direction(x, grid: EnergyGrid):
    r"""$d x / ds$: the spectral derivative along `s` of both sampled fields, `(2N,)` (the
    tangent of the shift symmetry)."""
    beta, Om3 = split(x, grid)
    return join(_periodic_derivative(beta, RING_LENGTH), _periodic_derivative(Om3, RING_LENGTH))


class SecondVariation(NamedTuple):
    """The projected second variation at one KKT point (arrays; see :func:`second_variation`).

    **Attributes:** `eigenvalues` `(2N - 6,)` ascending (the shift direction, when removed,
    sits at the top with a placeholder value and is excluded from `num_unstable`);
    `num_unstable`; `threshold` (the eigenvalue bound below which a direction counts as
    unstable); `shift_removed` (bool); `shift_rayleigh` (the Rayleigh quotient of the
    removed shift direction: ~0 on a branch, a check); `lam` (multipliers).
    """

    eigenvalues: jax.Array
    num_unstable: jax.Array
    threshold: jax.Array
    shift_removed: jax.Array
    shift_rayleigh: jax.Array
    lam: jax.Array


def second_variation(x, params: RingParameters, grid: EnergyGrid, lam=None, hessian=None,
                     jacobian=None) -> SecondVariation:
    """Eigenvalues of the second variation of the energy on the admissible perturbations
    at a KKT point `x` (module docstring); `lam`: the multipliers (default: least squares).
    `hessian` (the Hessian of the Lagrangian divided by `h`, `(2N, 2N)`) and `jacobian`
    (of the closure, `(6, 2N)`) may be given when already computed (the polish's KKT
    Jacobian holds both: `stability.equilibrium`); by default they are computed here.

    Unstable directions: eigenvalues below `-UNSTABLE_RTOL * max|eigenvalue|`.  The
    Hessian and `J` by default from the chain structure
    (:func:`stability.lagrangian_derivatives.lagrangian_derivatives`, equal to `jax.hessian`
    to round-off and ~20x cheaper).
    """
    if lam is None:
        lam = multipliers(x, params, grid)
    H, J = hessian, jacobian
    if H is None or J is None:
        _, H_chain, J_chain = lagrangian_derivatives(x, lam, params, grid)
        H = H_chain / grid.h if H is None else H
        J = J_chain if J is None else J
    _, _, Vt = jnp.linalg.svd(J, full_matrices=True)
    Z = Vt[J.shape[0]:].T  # (2N, 2N - 6), orthonormal basis of the null space of J
    HZ = Z.T @ H @ Z
    HZ = 0.5 * (HZ + HZ.T)
    t = Z.T @ shift_direction(x, grid)
    # norm per unit length of the shift direction vs the state's deviation scale
    tnorm = jnp.sqrt(grid.h * (t @ t))
    removed = tnorm > SHIFT_ATOL
    q = jnp.where(removed, t / jnp.where(removed, jnp.linalg.norm(t), 1.0), 0.0)
    rayleigh = q @ HZ @ q
    P = jnp.eye(HZ.shape[0], dtype=HZ.dtype) - jnp.outer(q, q)
    top = 2.0 * jnp.linalg.norm(HZ) + 1.0  # above every eigenvalue (Frobenius >= spectral)
    ev = jnp.linalg.eigvalsh(P @ HZ @ P + top * jnp.outer(q, q))
    # the largest |eigenvalue| of the projected Hessian, the shift's placeholder excluded
    scale = jnp.maximum(jnp.abs(ev[0]), jnp.abs(jnp.where(removed, ev[-2], ev[-1])))
    threshold = -UNSTABLE_RTOL * scale
    num_unstable = jnp.sum(ev < threshold)
    return SecondVariation(ev, num_unstable, threshold, removed, rayleigh, lam)
