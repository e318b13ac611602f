r"""Plots of the pinch test, sec. 6.2: measured `(theta0, phi)` over model curves.

Only this folder imports matplotlib; the figures are returned, never saved (saving is the
CLI's job).  Figures are built with
:class:`matplotlib.figure.Figure` (no pyplot), so any backend, Agg included, works.
"""

import jax.numpy as jnp
import matplotlib.figure
import numpy as np
import optimistix as optx

from ..fitting._pinch_fit import PinchFit
from ..scenes._pinch import pinch_curve

__all__ = ["plot_pinch_fit", "plot_pinch_curves"]


def _curve(Kr_hat, beta_n, forces):
    th, ph, res = pinch_curve(Kr_hat, beta_n, forces)
    ok = np.asarray(res == optx.RESULTS.successful)
    th, ph = np.asarray(th), np.asarray(ph)
    return np.where(ok, th, np.nan), np.where(ok, ph, np.nan)


def plot_pinch_curves(
    Kr_hats, beta_n, forces, ax=None, *, styles=None
) -> matplotlib.figure.Figure:
    r"""Model curves `f -> (theta0, phi)` (sec. 6.2) for several `Kr_hat`, in degrees.

    **Arguments:** `Kr_hats`: iterable of `Kr_hat > 0`; `beta_n`: radians; `forces`: 1-d
    array of `f_hat`; `ax`: an existing Axes (default: a new figure); `styles`: optional
    list of keyword dicts for `ax.plot`, one per curve.

    **Returns:** the figure.
    """
    if ax is None:
        fig = matplotlib.figure.Figure(figsize=(5.5, 4.5))
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    forces = jnp.asarray(forces, dtype=float)
    for k, Kr in enumerate(Kr_hats):
        th, ph = _curve(float(Kr), beta_n, forces)
        style = dict(color="0.6", lw=1.0, ls="--")
        if styles is not None:
            style.update(styles[k])
        ax.plot(np.degrees(th), np.degrees(ph), label=rf"$\hat K_r = {float(Kr):.3g}$", **style)
    ax.set_xlabel(r"$\theta_0 = \pi/2 - \beta$ (deg)")
    ax.set_ylabel(r"$\phi$ (deg)")
    return fig


def plot_pinch_fit(
    fit: PinchFit,
    theta0,
    phi,
    *,
    other_Kr_hat=None,
    num_forces: int = 64,
    ax=None,
) -> matplotlib.figure.Figure:
    r"""Measured points and the fitted curve, with curves for other `Kr_hat` for context.

    The fitted curve spans the fitted loads (with a 20 % margin) at the fitted `beta_n`.

    **Arguments:** `fit`: a :class:`~bistrip_jax.fitting._pinch_fit.PinchFit`; `theta0`,
    `phi`: the data, radians; `other_Kr_hat`: `Kr_hat` values for context curves (default
    `fit.Kr_hat` times 0.1, 0.3, 3, 10); `num_forces`: points per curve; `ax`: optional Axes.

    **Returns:** the figure.
    """
    if ax is None:
        fig = matplotlib.figure.Figure(figsize=(5.5, 4.5))
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    Kr = float(fit.Kr_hat)
    beta_n = float(fit.beta_n)
    f = np.asarray(fit.forces)
    lo, hi = min(0.0, f.min()), max(0.0, f.max())
    span = hi - lo if hi > lo else 1.0
    forces = np.linspace(lo - 0.2 * span if lo < 0 else 0.0, hi + 0.2 * span, num_forces)
    if other_Kr_hat is None:
        other_Kr_hat = [Kr * c for c in (0.1, 0.3, 3.0, 10.0)]
    greys = np.linspace(0.75, 0.35, len(other_Kr_hat))
    plot_pinch_curves(
        other_Kr_hat, beta_n, forces, ax,
        styles=[dict(color=str(g), lw=1.0, ls="--") for g in greys],
    )
    th, ph = _curve(Kr, beta_n, jnp.asarray(forces))
    label = rf"fit: $\hat K_r = {Kr:.4g} \pm {float(fit.Kr_hat_se):.2g}$"
    if not bool(fit.converged):
        label += " (NOT converged)"
    ax.plot(np.degrees(th), np.degrees(ph), color="C3", lw=2.0, label=label)
    ax.plot(np.degrees(theta0), np.degrees(phi), "o", color="C0", ms=5, label="data")
    ax.set_title(rf"pinch test, $\beta_n = {np.degrees(beta_n):.2f}^\circ$")
    ax.legend(fontsize=8, loc="best")
    return fig
