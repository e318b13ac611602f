r"""Pictures of the bifurcation diagram (fig. `PhaseDiagram` of sec. 7)."""

from collections.abc import Mapping

import numpy as np

from ._backend import ensure_backend

COLORS = {"ridge": "tab:orange", "centerline": "navy"}


def _get(obj, key, default=None):
    """`obj.key` of a result (`scenes.ring.RingBranch`, `CoveredCircle`), or `obj[key]` of a
    mapping with the same keys (a toy branch)."""
    if isinstance(obj, Mapping):
        return obj.get(key, default)
    return getattr(obj, key, default)


def _runs(stable):
    """Maximal runs `(i, j, flag)` of equal values in a boolean array (`j` exclusive)."""
    stable = np.asarray(stable, dtype=bool)
    cuts = np.nonzero(stable[1:] != stable[:-1])[0] + 1
    edges = np.concatenate([[0], cuts, [len(stable)]])
    return [(int(a), int(b), bool(stable[a])) for a, b in zip(edges[:-1], edges[1:])]


def _plot_by_stability(ax, x, y, stable, **kw):
    """Solid where `stable`, dashed where not (fig. `PhaseDiagram`(b)); each run is drawn up
    to the first point of the next one, so the curve stays connected (the segment where
    stability changes takes the style of the run before it)."""
    x, y = np.asarray(x), np.asarray(y)
    for i, j, flag in _runs(stable):
        k = min(j + 1, len(x))
        ax.plot(x[i:k], y[i:k], "-" if flag else "--", **kw)


def _plot_circle(ax, beta_n_range, interval):
    """The circular branch (grey, `I = 0`): solid on its stable interval `(lo, hi)`,
    dashed outside, or solid throughout when `interval` is `None` (not computed)."""
    a, b = beta_n_range
    if interval is None:
        ax.plot([a, b], [0, 0], color="0.6", lw=2, label="circle")
        return
    lo, hi = max(a, interval[0]), min(b, interval[1])
    kw = dict(color="0.6", lw=2)
    if lo < hi:
        ax.plot([lo, hi], [0, 0], "-", label="circle (stable)", **kw)
    for u, v in ((a, min(b, interval[0])), (max(a, interval[1]), b)):
        if u < v:
            ax.plot([u, v], [0, 0], "--", **kw)


def plot_diagram(branches, thresholds, beta_n_range, transition=None, title=None, stability=None,
                 unresolved=None):
    r"""$I_r$ and $I_c$ (`eq:auto-buckling-indicators`) against $\beta_n$: circular branch
    (grey, both zero), buckled branches, bifurcation points (circles) and folds (crosses).

    **Arguments:** `branches`: mapping name -> :class:`scenes.ring.RingBranch` (or a
    mapping with its keys `beta_n`, `I_r`, `I_c`, `family`, `n`, `folds` and optionally
    `covered_circles`, each with `beta_n` and `m`: where the branch passes through the
    `m`-times covered circle, drawn as a diamond at `I = 0`); `thresholds`: list of
    `(beta_n, family, n)` on the circle; `beta_n_range`: x-limits; `transition`: over/undercurved transition, dotted;
    `stability` (optional): mapping branch name -> boolean array `stable`, one per point
    of that branch (e.g. `stability.branch_stability(...).stable`), and optionally
    `"circle"` -> `(lo, hi)`, the circle's stable interval
    (`stability.circle_stable_interval`).  Branches with an entry are drawn solid where
    stable and dashed where unstable (fig. `PhaseDiagram`(b)), the others as before
    (solid for `n = 2`, dashed otherwise).  `unresolved` (optional): mapping branch name ->
    boolean array, one per point, true where the stability verdict is unresolved
    (`scenes.ring_diagram.resolved_points`): those points are marked by grey open squares.

    **Returns:** the figure.

    **Raises:** `ValueError` when a `stable` or `unresolved` array does not match its
    branch's length.
    """
    stability, unresolved = dict(stability or {}), dict(unresolved or {})
    for label, arrays in (("stability", stability), ("unresolved", unresolved)):
        for name, st in arrays.items():
            if name != "circle" and name in branches and len(np.asarray(st)) != len(_get(branches[name], "beta_n")):
                raise ValueError(f"{label}[{name!r}] has {len(np.asarray(st))} values for "
                                 f"{len(_get(branches[name], 'beta_n'))} points of that branch.")
    ensure_backend()
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True, layout="tight")
    for ax, key, label in zip(axes, ("I_r", "I_c"), (r"$I_r = \langle\beta'^2\rangle^{1/2}$",
                                                    r"$I_c = \langle\Omega_{III}^2\rangle^{1/2}$")):
        _plot_circle(ax, beta_n_range, stability.get("circle"))
        for name, b in branches.items():
            bn, y, family, n = (np.asarray(_get(b, "beta_n")), np.asarray(_get(b, key)), _get(b, "family"),
                                _get(b, "n"))
            if len(bn) == 0:
                continue
            color = COLORS.get(family, "k")
            if name in stability:
                lw = 1.6 if n == 2 else 1.0
                _plot_by_stability(ax, bn, y, stability[name], color=color, lw=lw)
                ax.plot([], [], "-", color=color, lw=lw, label=f"{family} n={n}")
            else:
                style = "-" if n == 2 else "--"
                ax.plot(bn, y, style, color=color, lw=1.6, label=f"{family} n={n}")
            mark = np.asarray(unresolved.get(name, np.zeros(len(bn), bool)), dtype=bool)
            if mark.any():
                ax.plot(bn[mark], y[mark], "s", mfc="none", mec="0.45", ms=5, zorder=3)
            for f in _get(b, "folds"):
                i = int(np.argmin(np.abs(bn - f)))
                ax.plot([f], [y[i]], "kx", ms=8)
            for c in _get(b, "covered_circles", ()):  # the branch meets an m-covered circle (I = 0)
                c_bn, m = _get(c, "beta_n"), _get(c, "m")
                ax.plot([c_bn], [0.0], "D", mfc="white", mec="k", ms=6)
                ax.annotate(f"{m}-covered circle", (c_bn, 0.0), fontsize=7,
                            xytext=(-4, 8), textcoords="offset points", ha="right")
        for bn, fam, n in thresholds:
            ax.plot([bn], [0.0], "o", mfc="white", mec=COLORS.get(fam, "k"), ms=6)
        if transition is not None:
            ax.axvline(transition, color="0.5", ls=":", lw=1)
        ax.set_xlabel(r"natural ridge angle $\beta_n$")
        ax.set_ylabel(label)
        ax.set_xlim(*beta_n_range)
    if stability:
        axes[0].plot([], [], "k-", lw=1, label="stable")
        axes[0].plot([], [], "k--", lw=1, label="unstable")
    if any(np.asarray(m, dtype=bool).any() for m in unresolved.values()):
        axes[0].plot([], [], "s", mfc="none", mec="0.45", ms=5, label="stability unresolved")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title or "bifurcation diagram (o: bifurcation from the circle, x: fold, "
                 "diamond: crossing of a covered circle)")
    return fig


def plot_ring_diagram(diagram):
    r""":func:`plot_diagram` of a :class:`scenes.ring_diagram.RingDiagram`: every branch,
    drawn by stability where it was computed (its unresolved verdicts marked), the
    circle's bifurcation points and stable interval, the over/undercurved transition;
    `beta_n` from the lower bound of the continuation to a little past the last point,
    bifurcation and `beta0`.

    **Returns:** the figure.
    """
    lo, hi = diagram.settings.beta_n_bounds
    ends = [float(np.max(b.beta_n)) for b in diagram.branches if len(b.beta_n)]
    ends += [float(bp.beta_n) for bp in diagram.bifurcations] + [float(diagram.params.beta0)]
    stable = {b.name: np.asarray(st.stable, dtype=bool) for b, st in zip(diagram.branches, diagram.stability)
              if st is not None}
    unresolved = {b.name: ~np.asarray(st.resolved, dtype=bool) for b, st in zip(diagram.branches, diagram.stability)
                  if st is not None}
    if diagram.circle_stable_interval is not None:
        stable["circle"] = tuple(diagram.circle_stable_interval)
    p = diagram.params
    thresholds = [(bp.beta_n, bp.family, bp.n) for bp in diagram.bifurcations]
    return plot_diagram({b.name: b for b in diagram.branches}, thresholds, (lo, min(hi, max(ends) + 0.05)),
                        transition=diagram.transition,
                        title=rf"$\bar K_r = {float(p.Kr_bar):g}$, $\beta_0 = {float(p.beta0):g}$",
                        stability=stable or None, unresolved=unresolved)


def plot_beta_profiles(s, beta, beta_n, count=6, title=None):
    r"""$\beta(s)$ at `count` points spread along a branch (fig. `PhaseDiagram`(c)):
    the ridge angle localises towards the end of the ridge branch."""
    ensure_backend()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), layout="tight")
    idx = np.unique(np.linspace(0, len(beta_n) - 1, count).round().astype(int))
    cmap = plt.get_cmap("viridis")
    for k, i in enumerate(idx):
        ax.plot(s, beta[i], color=cmap(k / max(1, len(idx) - 1)), label=rf"$\beta_n = {beta_n[i]:.4f}$")
    ax.set_xlabel("arc length $s$")
    ax.set_ylabel(r"$\beta(s)$")
    ax.axhline(0, color="0.7", lw=0.8)
    ax.legend(fontsize=7)
    ax.set_title(title or r"ridge angle along the ridge branch")
    return fig
