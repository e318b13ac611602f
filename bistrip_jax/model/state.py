r"""Layout of the 17-component state vector, `eq:auto-statevector` (sec. 7).

$\mathcal{X} = (R, D_{III}, D_{II}, N, \beta, \beta', \Omega_{III}, \Lambda_+, \Lambda_-)$,
vectors in the fixed lab basis $(e_x, e_y, e_z)$.
"""

from typing import NamedTuple

import jax.numpy as jnp

STATE_SIZE = 17
R = slice(0, 3)
D_III = slice(3, 6)
D_II = slice(6, 9)
N = slice(9, 12)
BETA = 12
BETA_P = 13
OMEGA_III = 14
LAMBDA_P = 15
LAMBDA_M = 16

# single components of the vectors used by the periodicity conditions (`eq:auto-bcs`)
D_III_Y, D_III_Z = 4, 5
D_II_Z = 8
#: (D_III)_y, (D_III)_z
D_III_YZ = slice(D_III_Y, D_III_Z + 1)
#: R, D_III, D_II: the components fixed at s = 0 by the normalisation of `eq:auto-bcs`
FRAME = slice(0, 9)

STATE_NAMES = (
    "R_x", "R_y", "R_z",
    "D_III_x", "D_III_y", "D_III_z",
    "D_II_x", "D_II_y", "D_II_z",
    "N_x", "N_y", "N_z",
    "beta", "beta_p", "Omega_III", "Lambda_p", "Lambda_m",
)


class UnpackedState(NamedTuple):
    R: jnp.ndarray
    D_III: jnp.ndarray
    D_II: jnp.ndarray
    N: jnp.ndarray
    beta: jnp.ndarray
    beta_p: jnp.ndarray
    Omega_III: jnp.ndarray
    Lambda_p: jnp.ndarray
    Lambda_m: jnp.ndarray


def unpack(X) -> UnpackedState:
    """Split `X` `(..., 17)` into named pieces (vectors keep their last axis of 3)."""
    X = jnp.asarray(X)
    return UnpackedState(
        X[..., R], X[..., D_III], X[..., D_II], X[..., N],
        X[..., BETA], X[..., BETA_P], X[..., OMEGA_III], X[..., LAMBDA_P], X[..., LAMBDA_M],
    )


def pack(R, D_III, D_II, N, beta, beta_p, Omega_III, Lambda_p, Lambda_m):
    """Inverse of :func:`unpack`; scalars broadcast against the vectors' leading axes."""
    vecs = jnp.broadcast_arrays(*(jnp.asarray(v) for v in (R, D_III, D_II, N)))
    lead = vecs[0].shape[:-1]
    scal = [jnp.broadcast_to(jnp.asarray(x, dtype=vecs[0].dtype), lead)[..., None]
            for x in (beta, beta_p, Omega_III, Lambda_p, Lambda_m)]
    return jnp.concatenate(list(vecs) + scal, axis=-1)
