r"""Quantities read off a converged shooting solution: the state on a fine grid, the
buckling indicators `eq:auto-buckling-indicators` and the elastic energy."""

import jax
import jax.numpy as jnp
import numpy as np

from .._export_cache import export_jit
from ..base_state._params import RING_LENGTH, RingParameters
from ..model import flap_strains, omega_II_from_beta, sadowsky_energy_density
from ..model import state as st
from ._mesh import states_at
from .shooting import Shooting, ode_args


def dense_states(shooting: Shooting, nodes, params: RingParameters, points_per_segment: int):
    """The state at `M * points_per_segment` equally spaced `s` in `[0, L)` (on a
    non-uniform mesh, :attr:`Shooting.lengths`, each from the node that precedes it:
    :func:`solvers.mesh.states_at`).

    **Returns:** `(s (K,), X (K, 17))`.
    """
    h = shooting.segment_length
    if shooting.lengths is not None:
        s = jnp.arange(shooting.num_segments * points_per_segment, dtype=float) * (h / points_per_segment)
        return s, states_at(shooting, nodes, params, s)
    ts = np.arange(points_per_segment, dtype=float) * (h / points_per_segment)
    if shooting.variational:  # the segments as one stacked ODE (Shooting.integrate_segments)
        Xs = shooting.integrate_dense_segments(nodes, ode_args(params), points_per_segment)
    else:
        Xs = jax.vmap(lambda X: shooting.integrate_dense(X, ode_args(params), points_per_segment))(nodes)
    s = (jnp.arange(shooting.num_segments, dtype=float)[:, None] * h + ts[None, :]).ravel()
    return s, Xs.reshape(-1, st.STATE_SIZE)


_dense_states = export_jit(dense_states)


def solution_states(u, beta_n, params: RingParameters, shooting: Shooting, points_per_segment: int = 16):
    """`(s, X)` of one point `(u, beta_n)` of a shooting branch (`u` the unknowns of
    :class:`shooting.ShootingUnknowns`) on the uniform grid of `M * points_per_segment`
    points (:func:`dense_states`, one jitted program); host (NumPy) arrays."""
    p = params.replace(beta_n=float(beta_n))
    s, X = _dense_states(shooting, shooting.unpack(jnp.asarray(u), p).nodes, p, points_per_segment)
    return np.asarray(s), np.asarray(X)


def energy_density(X, params: RingParameters):
    r"""Flaps (`eq:bendingEnergy3` with the strains of `eq:MaterialAndBisectingFrame2`)
    plus ridge energy $U_r(\beta)$, per unit length, `B = 1`."""
    beta, bp, Om3 = X[..., st.BETA], X[..., st.BETA_P], X[..., st.OMEGA_III]
    Om2 = omega_II_from_beta(beta, params.kappa_g)
    flaps = sum(sadowsky_energy_density(flap_strains(beta, bp, Om2, Om3, e)) for e in (1.0, -1.0))
    return flaps + params.ridge.energy(beta)


def periodic_mean(f):
    """$\\langle f\\rangle = \\frac1L\\int_0^L f\\,ds$ by the trapezoid rule on a uniform
    periodic grid (spectrally accurate for smooth periodic `f`)."""
    return jnp.mean(f, axis=-1)


def indicators(X):
    r"""$I_c = \langle\Omega_{III}^2\rangle^{1/2}$, $I_r = \langle\beta'^2\rangle^{1/2}$,
    `eq:auto-buckling-indicators`, from states on a uniform periodic grid `(K, 17)`."""
    I_c = jnp.sqrt(periodic_mean(X[:, st.OMEGA_III] ** 2))
    I_r = jnp.sqrt(periodic_mean(X[:, st.BETA_P] ** 2))
    return I_r, I_c


def total_energy(X, params: RingParameters):
    """Elastic energy of the ring, $\\int_0^L$ (flaps + ridge) $ds$, `B = 1`, `r0 = 1`."""
    return RING_LENGTH * periodic_mean(energy_density(X, params))
