"""Figure of the stable-state map (sec. 6, fig. `OverUnderCurv`): at one `Kr_bar`, over
`beta0` (or the removed sector `gamma`) and `beta_n`, the regions where the circle, the
ridge `n = 2` branch and the centerline `n = 2` branch are stable, and where two are.

Panel (a): the whole map, regions coloured, the closed-form thresholds, the fold of the
ridge branch, the over/undercurved transition and the centerline branch's end drawn, the
degenerate point marked.  Panel (b): the ridge side magnified as the distance from the
ridge threshold, `beta_n - beta_n,crit^ridge`, where the bistability window (circle and
ridge both stable) is visible (it is 0.018 wide at the default scene).
"""

import matplotlib.figure
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..analysis import centerline_threshold, ridge_threshold
from ..base_state import transition_beta_n
from ..scenes._phase_map import CENTERLINE, CIRCLE, RIDGE, UNKNOWN, PhaseMap, centerline_end

__all__ = ["plot_phase_map", "REGION_COLOURS"]

#: colour of each region (the paper's fig. `PhaseDiagram`: grey circle, orange ridge, dark
#: blue centerline; bistable regions in between)
REGION_COLOURS = {0: "#ffffff", CIRCLE: "#d9d9d9", RIDGE: "#f4a261", CENTERLINE: "#8fb3de",
                  CIRCLE | RIDGE: "#c0392b", CIRCLE | CENTERLINE: "#6a3d9a", RIDGE | CENTERLINE: "#2a9d8f",
                  CIRCLE | RIDGE | CENTERLINE: "#000000"}

_RIDGE_LINE, _CTL_LINE = "#a04000", "#1f3f8f"

#: the default scene's beta0 (sec. 7, fig. `PhaseDiagram`): marked where in range
_SCENE_BETA0 = 0.535

_LEGEND = {0: "none of the three", CIRCLE: "circle", RIDGE: "ridge n = 2", CENTERLINE: "centerline n = 2",
           CIRCLE | RIDGE: "bistable: circle + ridge", CIRCLE | CENTERLINE: "bistable: circle + centerline",
           RIDGE | CENTERLINE: "bistable: ridge + centerline", CIRCLE | RIDGE | CENTERLINE: "all three"}


def _x(pm: PhaseMap, beta0):
    if pm.axis == "gamma":
        return 2 * np.pi * (1 - np.cos(np.asarray(beta0, dtype=float)))
    return np.asarray(beta0, dtype=float)


def _regions(ax, pm, x, y, labels):
    cmap = ListedColormap([REGION_COLOURS[k] for k in range(8)])
    ax.pcolormesh(x, y, labels & 7, cmap=cmap, vmin=-0.5, vmax=7.5, shading="nearest", rasterized=True)
    unknown = (labels & UNKNOWN) > 0  # hatched: a family's boundary not determined there
    if unknown.any():
        ax.contourf(x, y, unknown.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
    return sorted(set(np.unique(labels & 7).tolist())), bool(unknown.any())


def plot_phase_map(pm: PhaseMap, num_beta0: int = 400, num_beta_n: int = 800) -> matplotlib.figure.Figure:
    """The two-panel figure (module docstring) of a :class:`scenes.phase_map.PhaseMap`,
    its regions evaluated on a `num_beta_n x num_beta0` grid from the map's boundaries
    (:meth:`PhaseMap.labels_at`).

    **Returns:** the figure.
    """
    fig = matplotlib.figure.Figure(figsize=(12.0, 6.4))
    ax, bx = fig.subplots(1, 2, gridspec_kw=dict(width_ratios=(1.25, 1.0)))
    K = pm.Kr_bar
    if pm.axis == "gamma":
        g = np.linspace(pm.gamma[0], pm.gamma[-1], num_beta0)
        b0 = np.arccos(1 - g / (2 * np.pi))
        b0[0], b0[-1] = pm.beta0[0], pm.beta0[-1]
    else:
        b0 = np.linspace(pm.beta0[0], pm.beta0[-1], num_beta0)
    x = _x(pm, b0)
    bn = np.linspace(pm.beta_n[0], pm.beta_n[-1], num_beta_n)
    present, unknown = _regions(ax, pm, x, bn, pm.labels_at(b0, bn))
    thr_r, thr_c = np.asarray(ridge_threshold(K, b0, 2)), np.asarray(centerline_threshold(K, b0, 2))
    e_r = pm.ridge.edge(K, b0, thr_r)
    ylim = (pm.beta_n[0], pm.beta_n[-1])
    ax.plot(x, thr_r, color=_RIDGE_LINE, lw=1.4, label="ridge threshold n = 2")
    ax.plot(x, thr_c, color=_CTL_LINE, lw=1.4, label="centerline threshold n = 2")
    ax.plot(x, np.asarray(transition_beta_n(K, b0)), color="0.3", ls="--", lw=0.9, label="over/undercurved")
    sub = np.isfinite(e_r) & (np.abs(e_r - thr_r) > 0)
    if sub.any():
        ax.plot(np.where(sub, x, np.nan), e_r, color="C3", lw=1.4, label="ridge fold")
    e_c = pm.centerline.edge(K, b0, thr_c)
    if pm.centerline.subcritical is not None:
        ax.plot(x, e_c, color="C4", lw=1.4, label="centerline fold")
    ax.plot(x, centerline_end(K, b0), color=_CTL_LINE, ls=":", lw=1.4,
            label="centerline branch end (3-covered circle)")
    for d in list(pm.ridge.degenerate) + list(pm.centerline.degenerate):
        ax.plot(_x(pm, d["beta0"]), d["beta_n"], "ko", mfc="none", ms=8)
    if pm.beta0[0] <= _SCENE_BETA0 <= pm.beta0[-1]:
        for a in (ax, bx):
            a.axvline(float(_x(pm, _SCENE_BETA0)), color="k", lw=0.7, ls="-.",
                      label="beta0 = 0.535 (fig. PhaseDiagram)" if a is ax else None)
    ax.set_ylim(*ylim)
    ax.set_xlim(x[0], x[-1])
    xlabel = "gamma, removed sector (rad)" if pm.axis == "gamma" else "beta0 (rad)"
    ax.set_xlabel(xlabel)
    ax.set_ylabel("beta_n (rad)")
    ax.set_title(f"(a) stable states, Kr_bar = {K:g}")
    handles = [Patch(facecolor=REGION_COLOURS[k], edgecolor="0.5", label=_LEGEND[k]) for k in present]
    if unknown:
        handles.append(Patch(facecolor="none", hatch="///", edgecolor="0.3", label="not determined"))
    if pm.ridge.degenerate or pm.centerline.degenerate:
        handles.append(Line2D([], [], marker="o", mfc="none", color="k", ls="", label="degenerate point"))
    lines, _ = ax.get_legend_handles_labels()

    # (b): the ridge window, beta_n measured from the ridge threshold
    width = np.where(np.isfinite(e_r), e_r - thr_r, np.nan)
    wmax = np.nanmax(width) if np.isfinite(width).any() else 0.0
    span = max(wmax, 0.01) * 1.6
    d = np.linspace(-0.6 * span, span, num_beta_n)
    grid = pm.labels_at(b0, thr_r[None, :] + d[:, None])  # each column shifted by its threshold
    inside = (thr_r[None, :] + d[:, None] >= ylim[0]) & (thr_r[None, :] + d[:, None] <= ylim[1])
    _regions(bx, pm, x, d, grid)
    if not inside.all():  # outside the map's beta_n range: no claim
        bx.contourf(x, d, (~inside).astype(float), levels=[0.5, 1.5], colors="white", hatches=[".."])
        handles.append(Patch(facecolor="white", hatch="..", edgecolor="0.4", label="outside the beta_n range"))
    bx.axhline(0.0, color=_RIDGE_LINE, lw=1.4, label="ridge threshold n = 2")
    if sub.any():
        bx.plot(np.where(sub, x, np.nan), width, color="C3", lw=1.4, label="ridge fold")
    for dd in pm.ridge.degenerate:
        bx.plot(_x(pm, dd["beta0"]), 0.0, "ko", mfc="none", ms=8, label="degenerate point")
    bx.set_xlim(x[0], x[-1])
    bx.set_ylim(d[0], d[-1])
    bx.set_xlabel(xlabel)
    bx.set_ylabel("beta_n - beta_n,crit^ridge (rad)")
    bx.set_title("(b) the ridge side: bistability window")
    fig.legend(handles=handles + lines, fontsize=8, loc="lower center", ncol=4, framealpha=0.9)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    return fig
