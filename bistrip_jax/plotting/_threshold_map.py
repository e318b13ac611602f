r"""Figure of the closed-form threshold map over ``(Kr_bar, beta0)`` (sec. 5).

Panels (``Kr_bar`` on a log axis, ``beta0`` linear): the ridge threshold and the
centerline threshold at ``n = 2``, the over/undercurved transition, the gaps between the
``n = 2`` and ``n = 3`` thresholds of each family (when ``n = 3`` is in the data) and the
window ``centerline - ridge`` in which the circular ring is stable.  Where
$|\beta_n| > \pi/2$ the flaps interpenetrate (sec. 7): such points are masked (grey) and
hatched.

:func:`plot_numeric_map` and :func:`plot_window_map` draw the maps of
:mod:`bistrip_jax.maps`: a point whose solve failed is drawn grey and cross-hatched and
named by its status in the legend (its value is ``NaN``: never interpolated, no contour
crosses it).
"""

import math

import numpy as np

from ._backend import ensure_backend

BETA_N_MAX = math.pi / 2
DEFAULT_SCENE = (155.0, 0.535)  # sec. 7
_BETA_LEVELS = (-1.5, -1.0, -0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)


def _levels_in(z, levels):
    z = np.asarray(z, dtype=float)
    finite = z[np.isfinite(z)]
    if finite.size == 0 or finite.min() == finite.max():
        return []
    return [v for v in levels if finite.min() < v < finite.max()]


def _hatch(ax, Kr, b0, bad):
    """Hatch the points where ``bad`` ([K, B]) is true."""
    from matplotlib.patches import Rectangle

    if not bad.any():
        return
    if bad.all():
        ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, fill=False,
                               hatch="///", edgecolor="0.35", linewidth=0))
        return
    cs = ax.contourf(Kr, b0, bad.T.astype(float), levels=[0.5, 1.5], colors="none",
                     hatches=["///"])
    cs.set_edgecolor("0.35")
    cs.set_linewidth(0)


def _panel(fig, ax, Kr, b0, z, title, cmap, norm, levels, fmt, line_color, label):
    """One map panel: `z` (masked) as colours, contours at `levels` present in it."""
    mesh = ax.pcolormesh(Kr, b0, z.T, cmap=cmap, shading="auto", norm=norm)
    lev = _levels_in(z.filled(np.nan), levels)
    if lev:
        cs = ax.contour(Kr, b0, z.T, levels=lev, colors=line_color, linewidths=0.6)
        ax.clabel(cs, fontsize=7, fmt=fmt)
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set_title(title, fontsize=10)


def _beta_panel(fig, ax, Kr, b0, z, title, cmap="viridis"):
    import matplotlib
    from matplotlib import colors

    bad = np.abs(z) > BETA_N_MAX
    cm = matplotlib.colormaps[cmap].with_extremes(bad="0.85")
    _panel(fig, ax, Kr, b0, np.ma.masked_where(bad, z), title, cm,
           colors.Normalize(-BETA_N_MAX, BETA_N_MAX), _BETA_LEVELS, "%.2f", "k", r"$\beta_n$ (rad)")
    _hatch(ax, Kr, b0, bad)


def _gap_panel(fig, ax, Kr, b0, gap, title):
    from matplotlib import colors

    g = np.ma.masked_where(~(np.asarray(gap) > 0), gap)
    lo, hi = float(g.min()), float(g.max())
    _panel(fig, ax, Kr, b0, g, title, "magma", colors.LogNorm(lo, hi) if hi > lo else None,
           [10.0**k for k in range(-8, 4)], "%.0e", "w", r"$\Delta\beta_n$ (rad)")


def plot_threshold_map(data, *, scene=DEFAULT_SCENE, figsize=None):
    r"""The threshold-map figure.

    **Arguments:** `data`: mapping with ``Kr_bar[K]``, ``beta0[B]``, ``n[N]``,
    ``ridge[K,B,N]``, ``centerline[K,B,N]``, ``transition[K,B]`` (what ``bistrip map``
    writes to its NPZ); must contain ``n = 2``.  `scene`: ``(Kr_bar, beta0)`` to mark,
    or ``None``.

    **Returns:** the :class:`matplotlib.figure.Figure` (not saved, not shown).

    **Raises:** `ValueError` when ``n = 2`` is missing or the shapes disagree.
    """
    ensure_backend()
    import matplotlib.pyplot as plt

    Kr, b0, n = (np.asarray(data[k]) for k in ("Kr_bar", "beta0", "n"))
    ridge, ctl = np.asarray(data["ridge"]), np.asarray(data["centerline"])
    trans = np.asarray(data["transition"])
    shape = (Kr.size, b0.size, n.size)
    if ridge.shape != shape or ctl.shape != shape or trans.shape != shape[:2]:
        raise ValueError(
            f"data shapes disagree: expected ridge/centerline {shape} and transition "
            f"{shape[:2]}, got {ridge.shape}, {ctl.shape}, {trans.shape}.")
    idx = {int(v): i for i, v in enumerate(n)}
    if 2 not in idx:
        raise ValueError(f"data must contain n = 2, got n = {n.tolist()}.")
    i2, i3 = idx[2], idx.get(3)

    panels = 6 if i3 is not None else 4
    ncols = 3 if panels == 6 else 2
    fig, axes = plt.subplots(2, ncols, figsize=figsize or (5.0 * ncols, 8.0),
                             sharex=True, sharey=True)
    # fixed margins: the constrained layout engine costs seconds with log axes
    fig.subplots_adjust(left=0.06, right=0.97, bottom=0.07, top=0.91, wspace=0.28,
                        hspace=0.22)
    axes = axes.ravel()
    _beta_panel(fig, axes[0], Kr, b0, ridge[:, :, i2],
                r"ridge threshold $\beta_{n,crit}^{ridge}$, $n=2$")
    _beta_panel(fig, axes[1], Kr, b0, ctl[:, :, i2],
                r"centerline threshold $\beta_{n,crit}^{ctl}$, $n=2$")
    _beta_panel(fig, axes[2], Kr, b0, trans,
                r"transition $M_{II}^0 = 0$ (over / undercurved)", cmap="cividis")
    rest = list(axes[3:])
    if i3 is not None:
        _gap_panel(fig, rest.pop(0), Kr, b0, ridge[:, :, i2] - ridge[:, :, i3],
                   r"ridge gap $\beta^{ridge}_{n=2} - \beta^{ridge}_{n=3}$")
        _gap_panel(fig, rest.pop(0), Kr, b0, ctl[:, :, i3] - ctl[:, :, i2],
                   r"centerline gap $\beta^{ctl}_{n=3} - \beta^{ctl}_{n=2}$")
    _gap_panel(fig, rest.pop(0), Kr, b0, ctl[:, :, i2] - ridge[:, :, i2],
               r"stable window $\beta^{ctl}_{2} - \beta^{ridge}_{2}$")
    for ax in axes:
        ax.set_xscale("log")
        if scene is not None and Kr.min() <= scene[0] <= Kr.max() \
                and b0.min() <= scene[1] <= b0.max():
            ax.plot(*scene, marker="*", color="r", markersize=9, linestyle="none")
    for ax in axes[-ncols:]:
        ax.set_xlabel(r"$\overline{K}_r$")
    for ax in axes[::ncols]:
        ax.set_ylabel(r"$\beta_0$ (rad)")
    fig.suptitle(r"Closed-form thresholds (sec. 5); hatched: $|\beta_n| > \pi/2$, "
                 r"flaps interpenetrate; $\star$: $\overline{K}_r = 155$, $\beta_0 = 0.535$",
                 fontsize=11)
    return fig


def _cell_edges(x, log):
    """Cell edges around the grid points (geometric midpoints on a log axis)."""
    x = np.asarray(x, dtype=float)
    v = np.log(x) if log else x
    if v.size == 1:
        e = np.array([v[0] - 0.1, v[0] + 0.1])
    else:
        mid = 0.5 * (v[1:] + v[:-1])
        e = np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
    return np.exp(e) if log else e


def _failed_panel(ax, ek, eb, status, names):
    """Grey + cross-hatched cells where `status` ([K, B]) is not 0 (solved), one legend
    entry per status present; cells of the status `supercritical` (no window: a normal
    outcome, not a failure) light blue, not hatched."""
    from matplotlib.patches import Patch, Rectangle

    handles = []
    if "supercritical" in names:
        sup = status == names.index("supercritical")
        if sup.any():
            blue = np.ma.masked_where(~sup, np.ones_like(status, dtype=float))
            ax.pcolormesh(ek, eb, blue.T, cmap="Blues", vmin=0, vmax=4, shading="flat")
            handles.append(Patch(facecolor=matplotlib_blue(), label=f"supercritical: no window ({int(sup.sum())})"))
        status = np.where(sup, 0, status)
    failed = status != 0
    if failed.any():
        grey = np.ma.masked_where(~failed, np.ones_like(status, dtype=float))
        ax.pcolormesh(ek, eb, grey.T, cmap="Greys", vmin=0, vmax=2.5, shading="flat")
        for i, j in zip(*np.nonzero(failed)):
            ax.add_patch(Rectangle((ek[i], eb[j]), ek[i + 1] - ek[i], eb[j + 1] - eb[j],
                                   fill=False, hatch="xx", edgecolor="0.3", linewidth=0))
        for code in np.unique(status[failed]):
            handles.append(Patch(facecolor="0.6", hatch="xx", edgecolor="0.3",
                                 label=f"{names[int(code)]} ({int(np.sum(status == code))})"))
    return handles


def matplotlib_blue():
    import matplotlib

    return matplotlib.colormaps["Blues"](0.25)


def _value_panel(fig, ax, Kr, b0, z, status, names, title, label, cmap="viridis", norm=None):
    import matplotlib

    z = np.where(status == 0, z, np.nan)
    cm = matplotlib.colormaps[cmap].with_extremes(bad="none")
    ek, eb = _cell_edges(Kr, True), _cell_edges(b0, False)
    mesh = ax.pcolormesh(ek, eb, np.ma.masked_invalid(z).T, cmap=cm, norm=norm, shading="flat")
    handles = _failed_panel(ax, ek, eb, status, names)
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="lower left", title="not solved", title_fontsize=7)
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set_title(title, fontsize=10)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\overline{K}_r$")
    ax.set_ylabel(r"$\beta_0$ (rad)")


def _names(data):
    if "status_names" in data:
        return [str(v) for v in np.asarray(data["status_names"])]
    from ..maps.status import NAMES  # noqa: PLC0415 - names only

    return list(NAMES)


def plot_numeric_map(data, *, figsize=None):
    r"""The numeric threshold map (``bistrip map --numeric``): ridge and centerline
    thresholds at ``n = 2`` from the exact Jacobian, and their difference from the
    closed forms (when ``closed_ridge``/``closed_centerline`` are in `data`).  Failed
    points: grey, cross-hatched, status in the legend.

    **Arguments:** `data`: what :func:`bistrip_jax.maps.numeric_threshold_map` returns
    (``Kr_bar``, ``beta0``, ``n``, ``ridge``, ``centerline``, ``*_status``).

    **Returns:** the figure.
    """
    ensure_backend()
    import matplotlib.pyplot as plt
    from matplotlib import colors

    Kr, b0, n = (np.asarray(data[k]) for k in ("Kr_bar", "beta0", "n"))
    i2 = int(np.nonzero(n == 2)[0][0]) if np.any(n == 2) else 0
    names = _names(data)
    has_closed = "closed_ridge" in data
    fig, axes = plt.subplots(2, 2 if has_closed else 1, figsize=figsize or ((11, 8) if has_closed else (6, 8)),
                             squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.96, bottom=0.07, top=0.9, wspace=0.3, hspace=0.3)
    for row, fam in enumerate(("ridge", "centerline")):
        st_ = np.asarray(data[f"{fam}_status"])[:, :, i2]
        z = np.asarray(data[fam])[:, :, i2]
        _value_panel(fig, axes[row, 0], Kr, b0, z, st_, names,
                     f"{fam} threshold, $n = {int(n[i2])}$ (exact Jacobian)", r"$\beta_n$ (rad)",
                     norm=colors.Normalize(-BETA_N_MAX, BETA_N_MAX))
        if has_closed:
            err = np.abs(z - np.asarray(data[f"closed_{fam}"])[:, :, i2])
            err = np.where(err > 0, err, 1e-17)
            _value_panel(fig, axes[row, 1], Kr, b0, err, st_, names,
                         f"|numeric - closed form|, {fam}", "rad", cmap="magma",
                         norm=colors.LogNorm(1e-16, 1e-8))
    fig.suptitle("Thresholds from the exact co-rotating Jacobian (no closed form); "
                 "grey, hatched: failed (status)", fontsize=11)
    return fig


def plot_window_map(data, *, scene=DEFAULT_SCENE, figsize=None):
    r"""The ridge bistability window (``bistrip map --window``): the threshold ``n = 2``,
    the fold of the ridge branch, and the window width ``fold - threshold``.  Failed
    points: grey, cross-hatched, status in the legend.

    **Arguments:** `data`: what :func:`bistrip_jax.maps.window_map` returns.

    **Returns:** the figure.
    """
    ensure_backend()
    import matplotlib.pyplot as plt

    Kr, b0 = np.asarray(data["Kr_bar"]), np.asarray(data["beta0"])
    status = np.asarray(data["status"])
    names = _names(data)
    fig, axes = plt.subplots(1, 3, figsize=figsize or (16, 4.8))
    fig.subplots_adjust(left=0.05, right=0.97, bottom=0.13, top=0.85, wspace=0.35)
    thr_status = np.asarray(data.get("threshold_status", np.where(np.isfinite(data["threshold"]), 0, 1)))
    _value_panel(fig, axes[0], Kr, b0, np.asarray(data["threshold"]), thr_status, names,
                 r"ridge threshold $n=2$", r"$\beta_n$ (rad)")
    _value_panel(fig, axes[1], Kr, b0, np.asarray(data["fold"]), status, names,
                 "fold of the ridge branch", r"$\beta_n$ (rad)")
    _value_panel(fig, axes[2], Kr, b0, np.asarray(data["width"]), status, names,
                 "bistability window: fold - threshold", r"$\Delta\beta_n$ (rad)", cmap="magma")
    deg = np.asarray(data.get("degenerate_beta0", np.full(Kr.size, np.nan)), float)
    for ax in axes:
        if scene is not None and Kr.min() <= scene[0] <= Kr.max() and b0.min() <= scene[1] <= b0.max():
            ax.plot(*scene, marker="*", color="r", markersize=9, linestyle="none")
        if np.isfinite(deg).any():
            ax.plot(Kr, deg, "o-", color="tab:cyan", markersize=3, linewidth=1.5,
                    label="degenerate point: the window closes")
    if np.isfinite(deg).any():
        if axes[2].get_legend() is not None:  # keep the status legend beside this one
            axes[2].add_artist(axes[2].get_legend())
        axes[2].legend(handles=axes[2].get_lines()[-1:], loc="upper right", fontsize=7)
    fig.suptitle("Ridge branch n = 2: circle and buckled ring coexist between threshold and "
                 "fold; grey, hatched: not solved (status)", fontsize=11)
    return fig
