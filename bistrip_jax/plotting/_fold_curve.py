"""Plot of a fold curve: the fold and the circle's threshold against the varied
parameter, the bistability window between them shaded, the degenerate point marked."""

import matplotlib.figure
import numpy as np

from ..scenes._ring_folds import FoldCurve

__all__ = ["plot_fold_curve"]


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
