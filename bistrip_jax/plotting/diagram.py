r"""Pictures of the bifurcation diagram (fig. `PhaseDiagram` of sec. 7)."""

import numpy as np

from . import ensure_backend

COLORS = {"ridge": "tab:orange", "centerline": "navy"}


def plot_diagram(branches, thresholds, beta_n_range, transition=None, title=None):
    r"""$I_r$ and $I_c$ (`eq:auto-buckling-indicators`) against $\beta_n$: circular branch
    (grey, both zero), buckled branches, bifurcation points (circles) and folds (crosses).

    **Arguments:** `branches`: mapping name -> dict with `beta_n`, `I_r`, `I_c`, `family`,
    `n`, `folds`, `bifurcation`; `thresholds`: list of `(beta_n, family, n)` on the circle;
    `beta_n_range`: x-limits; `transition`: over/undercurved transition, dashed.

    **Returns:** the figure.
    """
    ensure_backend()
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    for ax, key, label in zip(axes, ("I_r", "I_c"), (r"$I_r = \langle\beta'^2\rangle^{1/2}$",
                                                    r"$I_c = \langle\Omega_{III}^2\rangle^{1/2}$")):
        ax.plot(beta_n_range, [0, 0], color="0.6", lw=2, label="circle")
        for name, b in branches.items():
            if len(b["beta_n"]) == 0:
                continue
            style = "-" if b["n"] == 2 else "--"
            ax.plot(b["beta_n"], b[key], style, color=COLORS.get(b["family"], "k"), lw=1.6,
                    label=f"{b['family']} n={b['n']}")
            for f in b["folds"]:
                i = int(np.argmin(np.abs(np.asarray(b["beta_n"]) - f)))
                ax.plot([f], [b[key][i]], "kx", ms=8)
        for bn, fam, n in thresholds:
            ax.plot([bn], [0.0], "o", mfc="white", mec=COLORS.get(fam, "k"), ms=6)
        if transition is not None:
            ax.axvline(transition, color="0.5", ls=":", lw=1)
        ax.set_xlabel(r"natural ridge angle $\beta_n$")
        ax.set_ylabel(label)
        ax.set_xlim(*beta_n_range)
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title or "bifurcation diagram (o: bifurcation from the circle, x: fold)")
    fig.tight_layout()
    return fig


def plot_beta_profiles(s, beta, beta_n, count=6, title=None):
    r"""$\beta(s)$ at `count` points spread along a branch (fig. `PhaseDiagram`(c)):
    the ridge angle localises towards the end of the ridge branch."""
    ensure_backend()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    idx = np.unique(np.linspace(0, len(beta_n) - 1, count).round().astype(int))
    cmap = plt.get_cmap("viridis")
    for k, i in enumerate(idx):
        ax.plot(s, beta[i], color=cmap(k / max(1, len(idx) - 1)), label=rf"$\beta_n = {beta_n[i]:.4f}$")
    ax.set_xlabel("arc length $s$")
    ax.set_ylabel(r"$\beta(s)$")
    ax.axhline(0, color="0.7", lw=0.8)
    ax.legend(fontsize=7)
    ax.set_title(title or r"ridge angle along the ridge branch")
    fig.tight_layout()
    return fig
