r"""Closed-form buckling thresholds of the circular ring, sec. 5.

Both families depend on $(\overline{K}_r, \beta_0, n)$ only and are solved for the natural
angle $\beta_n$ in closed form.  Everything broadcasts over arrays of the three arguments
(`n` may be an integer array).

Where the paper's quoted numbers and its equations disagree (the centerline threshold of
the default scene), these functions follow the equations; see ``docs/discrepancies.md``.
"""

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._validation import check_beta0, check_Kr_bar, check_n
from ..base_state import transition_beta_n

#: the flaps interpenetrate when the dihedral angle pi - 2 beta_n leaves [0, 2 pi] (sec. 7)
BETA_N_MAX = math.pi / 2


def _checked(Kr_bar, beta0, n):
    check_Kr_bar(Kr_bar)
    check_beta0(beta0)
    check_n(n)
    return jnp.asarray(Kr_bar, dtype=float), jnp.asarray(beta0, dtype=float), jnp.asarray(n, dtype=float)


def ridge_threshold(Kr_bar, beta0, n):
    r"""$\beta_{n,crit}^{ridge}$ from `eq:RidgeModeCriterion`:
    $\overline{K}_r\,\frac{2\beta_0 - 2\beta_n}{\tan\beta_0}
    = \frac{\overline{K}_r + n^2 + \tan^2\beta_0 / 2}{1/2 + \tan^2\beta_0}$.

    Always below $\beta_0$ (overcurved side), decreasing with `n`.

    **Arguments:** `Kr_bar > 0`, `beta0` in `(0, pi/2)`, integer `n >= 2`; broadcast.

    **Raises:** `ValueError` on out-of-range concrete input.
    """
    K, b0, n = _checked(Kr_bar, beta0, n)
    t = jnp.tan(b0)
    rhs = (K + n**2 + 0.5 * t**2) / (0.5 + t**2)
    return b0 - 0.5 * t * rhs / K


def centerline_threshold(Kr_bar, beta0, n):
    r"""$\beta_{n,crit}^{ctl}$ from `eq:centerlineModeCriterion`:
    $\overline{K}_r\,\frac{2\beta_0 - 2\beta_n}{\tan\beta_0} = 1 - 2n^2$, i.e.
    $\beta_n = \beta_0 + (2n^2 - 1)\tan\beta_0 / (2\overline{K}_r)$.

    Always above the transition (undercurved side), increasing with `n`.
    """
    K, b0, n = _checked(Kr_bar, beta0, n)
    return b0 + (2.0 * n**2 - 1.0) * jnp.tan(b0) / (2.0 * K)


def is_admissible(beta_n):
    r"""`True` where $|\beta_n| \le \pi/2$: beyond, the natural dihedral angle
    $\pi - 2\beta_n$ makes the flaps interpenetrate (sec. 7)."""
    return jnp.abs(beta_n) <= BETA_N_MAX


class FirstInstability(NamedTuple):
    """The first threshold met as `beta_n` moves from `beta0` in one direction."""

    direction: str  # "decreasing" or "increasing" beta_n
    family: str  # "ridge" or "centerline" ("none" when no threshold that way)
    n: int
    beta_n: float
    admissible: bool


class ThresholdTable(NamedTuple):
    """Thresholds of both families for `n = 2..n_max` at one `(Kr_bar, beta0)`."""

    Kr_bar: float
    beta0: float
    n: np.ndarray
    ridge: np.ndarray
    centerline: np.ndarray
    ridge_admissible: np.ndarray
    centerline_admissible: np.ndarray
    transition: float
    first: tuple  # (FirstInstability decreasing, FirstInstability increasing)


def _first(direction, beta0, families):
    best = None
    for family, ns, values in families:
        for n, v in zip(ns, values):
            gap = (beta0 - v) if direction == "decreasing" else (v - beta0)
            if gap > 0 and (best is None or gap < best[0]):
                best = (gap, family, int(n), float(v))
    if best is None:
        return FirstInstability(direction, "none", 0, float("nan"), False)
    _, family, n, v = best
    return FirstInstability(direction, family, n, v, bool(is_admissible(v)))


def threshold_table(Kr_bar, beta0, n_max=6) -> ThresholdTable:
    """Closed-form thresholds of both families for `n = 2..n_max`, the over/undercurved
    transition, and which family and `n` come first as `beta_n` decreases from `beta0`
    (ridge family, overcurved) and as it increases (centerline family, undercurved).

    **Arguments:** scalars `Kr_bar`, `beta0`; integer `n_max >= 2`.
    """
    check_n(n_max)
    ns = np.arange(2, int(n_max) + 1)
    ridge = np.asarray(ridge_threshold(Kr_bar, beta0, ns))
    ctl = np.asarray(centerline_threshold(Kr_bar, beta0, ns))
    fams = [("ridge", ns, ridge), ("centerline", ns, ctl)]
    b0 = float(beta0)
    return ThresholdTable(
        Kr_bar=float(Kr_bar), beta0=b0, n=ns, ridge=ridge, centerline=ctl,
        ridge_admissible=np.asarray(is_admissible(ridge)),
        centerline_admissible=np.asarray(is_admissible(ctl)),
        transition=float(transition_beta_n(Kr_bar, beta0)),
        first=(_first("decreasing", b0, fams), _first("increasing", b0, fams)),
    )


def threshold_map(Kr_bar, beta0, n):
    """Both families on a grid: arrays broadcast from `Kr_bar[:, None, None]`,
    `beta0[None, :, None]`, `n[None, None, :]` (any broadcastable shapes).  Jittable: use
    on traced arrays inside `jax.jit` (the range checks then only run on concrete input).

    **Returns:** `(ridge, centerline, transition)`.
    """
    K, b0, nf = _checked(Kr_bar, beta0, n)
    t = jnp.tan(b0)
    ridge = b0 - 0.5 * t * (K + nf**2 + 0.5 * t**2) / ((0.5 + t**2) * K)
    ctl = b0 + (2.0 * nf**2 - 1.0) * t / (2.0 * K)
    return ridge, ctl, b0 + t / (2.0 * K)
