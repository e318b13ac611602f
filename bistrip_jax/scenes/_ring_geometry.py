r"""The two flaps of a ring solution as surfaces in space (sec. 3.1-3.2): pure geometry,
no plotting, so that it is testable without matplotlib (``plotting/_surfaces.py`` draws it).

Each flap $\epsilon = \pm$ is a developable surface attached to the ridge $R(s)$.  In its
material frame $(d_1, d_2, d_3)^{(\epsilon)}$ (`eq:RotationBisectingFrame`, computed by
:func:`bistrip_jax.model.flap_frame`) its second fundamental form is
`eq:kFromOmega`,

$$ k = \begin{pmatrix} -\omega_1 & \omega_3 \\ \omega_3 & k_{11} \end{pmatrix}_{(d_3, d_1)},
\qquad \omega_1 k_{11} + \omega_3^2 = 0 \quad (\text{`eq:GaussCondition`}), $$

with $\omega_1 = \epsilon\sigma$, $\sigma = \Omega_{II}\sin\beta$,
$\Omega_{II} = \kappa_g/\cos\beta$, and $\omega_3 = \Omega_{III} + \epsilon\beta'$
(`eq:MaterialAndBisectingFrame2`).  Its null direction, the generatrix (ruling), is

$$ g^{(\epsilon)} = d_1 + \frac{\omega_3}{\omega_1}\, d_3
   \;\propto\; \omega_1 d_1 + \omega_3 d_3 , $$

(`k . (omega_3/omega_1, 1) = 0` in the basis $(d_3, d_1)$), and the flap is ruled by
straight lines along $g$:
$X^{(\epsilon)}(s, v) = R(s) + v\, g^{(\epsilon)}(s)$, $0 \le v \le w$.

Along these lines the tangent plane is constant ($\partial_s X$ has no $d_2$ component:
$d_2\cdot g' = \omega_3 - (\omega_3/\omega_1)\,\omega_1 = 0$ by the kinematics
$d_i' = \omega\times d_i$), which is what makes the surface developable.

**Departure / approximation.** `v` is the distance from the ridge measured along the
in-surface normal $d_1$ of the ridge (the $d_1$ component of $v\,g$ is $v$), so the far
edge $v = w$ is the curve at normal distance `w` from the ridge in the straight-ruling
sense.  For the flat annulus of `fig:FlatBistrip` the true far edge is a circle of
geodesic curvature $\kappa_g$; the two agree to first order in `w * kappa_g`, and exactly
where $\omega_3 = 0$ (the circle).  This is a picture of the flaps, not an input of the
model (the rod model is the $w \to 0$ limit).  Where $\omega_1 \to 0$ ($\beta \to 0$, the
edge of the model's domain, sec. 4.2) the rulings become tangent to the ridge and
$\omega_3/\omega_1$ is infinite: the surface is then non-finite, like the model.
"""

import jax
import jax.numpy as jnp
import numpy as np

from .._arrays import to_device
from ..model import flap_frame, flap_strains, omega_II_from_beta
from ..model import state as st

__all__ = ["bisecting_frame", "flap_rulings", "flap_surfaces", "curvature_form", "DEFAULT_WIDTH"]

#: default flap width drawn, in units of the ring radius r0 = 1 (sec. 7)
DEFAULT_WIDTH = 0.12


def _states(X):
    X = jnp.asarray(X, dtype=float)
    if X.ndim < 1 or X.shape[-1] != st.STATE_SIZE:
        raise ValueError(
            f"X must have shape (..., {st.STATE_SIZE}) (the state of eq:auto-statevector), "
            f"got {X.shape}.")
    return X


def bisecting_frame(X):
    r"""The bisecting frame $(D_I, D_{II}, D_{III})$ of states `X` `(..., 17)`, with
    $D_I = D_{II}\times D_{III}$ (sec. 7).

    **Returns:** `(..., 3, 3)`, rows $D_I, D_{II}, D_{III}$ in the lab basis.
    """
    x = st.unpack(_states(X))
    return jnp.stack([jnp.cross(x.D_II, x.D_III), x.D_II, x.D_III], axis=-2)


def _flap(X, kappa_g, epsilon):
    """(frame (..., 3, 3), omega (..., 3)) of flap epsilon."""
    x = st.unpack(X)
    Om2 = omega_II_from_beta(x.beta, kappa_g)
    d = flap_frame(bisecting_frame(X), x.beta, epsilon)
    w = flap_strains(x.beta, x.beta_p, Om2, x.Omega_III, epsilon)
    return d, w


def curvature_form(X, kappa_g, epsilon):
    r"""Second fundamental form `eq:kFromOmega` of flap `epsilon` in the basis
    $(d_3, d_1)$, with $k_{11} = -\omega_3^2/\omega_1$ from `eq:GaussCondition`.

    **Returns:** `(..., 2, 2)`.
    """
    _, w = _flap(_states(X), kappa_g, float(epsilon))
    w1, w3 = w[..., 0], w[..., 2]
    k11 = -(w3**2) / w1
    return jnp.stack([jnp.stack([-w1, w3], axis=-1), jnp.stack([w3, k11], axis=-1)], axis=-2)


def flap_rulings(X, kappa_g):
    r"""Generatrix vectors $g^{(\pm)} = d_1 + (\omega_3/\omega_1)\, d_3$ of both flaps
    (module docstring), normalised so that their $d_1$ component is 1.

    **Arguments:** `X`: states `(..., 17)`; `kappa_g`: geodesic curvature ($\cos\beta_0$ in
    the units of sec. 7).

    **Returns:** `(g_plus, g_minus)`, each `(..., 3)` in the lab basis.

    **Raises:** `ValueError` when `X` does not end with an axis of 17.
    """
    X = _states(X)
    out = []
    for eps in (1.0, -1.0):
        d, w = _flap(X, kappa_g, eps)
        t = w[..., 2] / w[..., 0]
        out.append(d[..., 0, :] + t[..., None] * d[..., 2, :])
    return tuple(out)


def flap_surfaces(X, kappa_g, width: float = DEFAULT_WIDTH, num_v: int = 5):
    r"""Both flaps as ruled surfaces $X^{(\pm)}(s, v) = R(s) + v\,g^{(\pm)}(s)$ on the
    grid of `X` times `num_v` equally spaced `v` in `[0, width]` (module docstring).

    **Arguments:** `X`: states along the ring, `(K, 17)` (e.g. `RingSolution.X`);
    `kappa_g`: geodesic curvature; `width`: flap width `w` (units `r0 = 1`), > 0;
    `num_v`: points across the flap, >= 2 (`v = 0` is the ridge).

    **Returns:** `(surf_plus, surf_minus)`, NumPy arrays `(K, num_v, 3)`; `[:, 0]` is the
    ridge $R(s)$ for both.

    **Raises:** `ValueError` for a bad shape, a non-positive or non-finite `width`, or
    `num_v < 2`.
    """
    X = _states(X)
    if X.ndim != 2:
        raise ValueError(f"X must have shape (K, 17), got {X.shape}.")
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be a finite number > 0 (units r0 = 1), got {width!r}.")
    if not (isinstance(num_v, (int, np.integer)) and num_v >= 2):
        raise ValueError(f"num_v must be an integer >= 2, got {num_v!r}.")
    v = np.linspace(0.0, float(width), int(num_v))
    return tuple(np.asarray(S) for S in _ruled_surfaces(X, to_device(kappa_g, X.dtype), to_device(v)))


@jax.jit
def _ruled_surfaces(X, kappa_g, v):
    """:func:`flap_surfaces`' arrays as one compiled program (op by op, the first picture
    of a process loaded 27 small programs: 0.32 s against 0.01 s for the next)."""
    R = X[:, st.R]
    return tuple(R[:, None, :] + v[None, :, None] * g[:, None, :] for g in flap_rulings(X, kappa_g))
