"""Plot of a fold curve: the fold and the circle's threshold against the varied
parameter, the bistability window between them shaded, the degenerate point marked; and
of a fold fit: the fitted fold curve through the observed snap-back points."""

import matplotlib.figure
import numpy as np

from ..scenes._ring_folds import FoldCurve

__all__ = ["plot_fold_curve", "plot_fold_fit"]


def plot_fold_curve(curve: FoldCurve, ax=None) -> matplotlib.figure.Figure:
    """The fold curve `beta_n,fold` and the threshold against `curve.vary`, the window
    shaded, the folds of `curve.at` and the degenerate point marked.

    **Arguments:** `curve`: a :class:`scenes.ring_folds.FoldCurve`; `ax`: an Axes (default
    a new figure).

    **Returns:** the figure.
    """
    if ax is None:
        fig = matplotlib.figure.Figure(figsize=(6.0, 4.5))
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    x = np.asarray(getattr(curve, curve.vary))
    order = np.argsort(x)
    x, fold, thr = x[order], np.asarray(curve.beta_n)[order], np.asarray(curve.threshold)[order]
    ax.plot(x, fold, "C3-", label=f"fold ({curve.family} n = {curve.n})")
    ax.plot(x, thr, "C0--", label="threshold (circle)")
    ax.fill_between(x, thr, fold, color="C1", alpha=0.3, label="bistable window")
    at_x = np.asarray(getattr(curve, f"at_{curve.vary}"))
    if at_x.size:
        ax.plot(at_x, curve.at_beta_n, "kx", label="at")
    if curve.degenerate is not None:
        d = curve.degenerate
        ax.plot([d[curve.vary]], [d["beta_n"]], "ko", mfc="none", ms=9, label="degenerate point")
    ax.set_xlabel("Kr_bar" if curve.vary == "Kr_bar" else "beta0 (rad)")
    ax.set_ylabel("beta_n (rad)")
    ax.set_title(f"fold curve, {curve.family} n = {curve.n}")
    ax.legend(fontsize=8)
    return fig


def plot_fold_fit(curve: FoldCurve, beta0, beta_n, *, Kr_bar=None, Kr_bar_se=None, ax=None) -> matplotlib.figure.Figure:
    """The fold curve in `beta0` of the fitted `Kr_bar` (:func:`plot_fold_curve`) with the
    observed snap-back points `(beta0_i, beta_n_i)` on it.

    **Arguments:** `curve`: the fitted model's :class:`scenes.ring_folds.FoldCurve` (varied
    parameter `beta0`, e.g. `fitting.fold_fit_curve`); `beta0`, `beta_n`: the data
    (radians); `Kr_bar`, `Kr_bar_se`: the estimate, for the title; `ax`: an Axes.

    **Returns:** the figure.
    """
    fig = plot_fold_curve(curve, ax=ax)
    ax = fig.axes[0] if ax is None else ax
    ax.plot(np.asarray(beta0), np.asarray(beta_n), "ko", ms=4, label="observed snap-back")
    if Kr_bar is not None:
        se = "" if Kr_bar_se is None else f" +/- {float(Kr_bar_se):.3g}"
        ax.set_title(f"fold fit, {curve.family} n = {curve.n}: Kr_bar = {float(Kr_bar):.6g}{se}")
    ax.legend(fontsize=8)
    return fig
