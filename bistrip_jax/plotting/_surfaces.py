r"""3-D picture of a ring solution: the ridge $R(s)$ and both flaps as ruled surfaces
(sec. 3.1-3.2).  The geometry is :func:`bistrip_jax.scenes._ring_geometry.flap_surfaces`;
this module only draws it.  The figure is returned, never saved (saving is the CLI's job),
and is built with :class:`matplotlib.figure.Figure` (no pyplot), so any backend works.
"""

import matplotlib.figure
import numpy as np

from ..scenes._ring_geometry import DEFAULT_WIDTH, flap_surfaces

__all__ = ["plot_solution_3d", "solution_arrays"]

#: face colours of the outer (+) and inner (-) flaps, and the ridge
COLOR_PLUS, COLOR_MINUS, COLOR_RIDGE = "tab:orange", "tab:blue", "k"


def solution_arrays(sol_or_arrays):
    """`(X (K, 17), kappa_g, title)` from a `RingSolution`, a mapping with `X` and
    `kappa_g` (or `beta0`), or a pair `(X, kappa_g)`.

    **Raises:** `ValueError` for anything else.
    """
    if hasattr(sol_or_arrays, "X") and hasattr(sol_or_arrays, "params"):
        p = sol_or_arrays.params
        title = (rf"$\bar K_r = {float(p.Kr_bar):g}$, $\beta_0 = {float(p.beta0):g}$, "
                 rf"$\beta_n = {float(p.beta_n):g}$")
        return np.asarray(sol_or_arrays.X), float(p.kappa_g), title
    if isinstance(sol_or_arrays, dict):
        X = np.asarray(sol_or_arrays["X"])
        if "kappa_g" in sol_or_arrays:
            kappa_g = float(np.asarray(sol_or_arrays["kappa_g"]))
        elif "beta0" in sol_or_arrays:
            kappa_g = float(np.cos(np.asarray(sol_or_arrays["beta0"])))
        else:
            raise ValueError("a dict given to plot_solution_3d needs 'X' and 'kappa_g' (or 'beta0').")
        return X, kappa_g, None
    if isinstance(sol_or_arrays, (tuple, list)) and len(sol_or_arrays) == 2:
        X, kappa_g = sol_or_arrays
        return np.asarray(X), float(np.asarray(kappa_g)), None
    raise ValueError(
        "plot_solution_3d takes a RingSolution, a dict with 'X' and 'kappa_g', or a pair "
        f"(X, kappa_g); got {type(sol_or_arrays).__name__}.")


def _closed(a):
    """Append the first row: the grid is periodic on [0, 2 pi), so this closes the ring."""
    return np.concatenate([a, a[:1]], axis=0)


def plot_solution_3d(sol_or_arrays, width: float = DEFAULT_WIDTH, ax=None, *, num_v: int = 4):
    r"""The ridge and both flaps of a solution in 3-D, equal aspect (units `r0 = 1`).

    **Arguments:** `sol_or_arrays`: a :class:`bistrip_jax.solvers.RingSolution`, a dict
    with `X` `(K, 17)` and `kappa_g` (or `beta0`), or a pair `(X, kappa_g)`, states on a
    uniform periodic grid of `[0, 2 pi)`; `width`: flap width `w` (default 0.12); `ax`: an
    existing 3-D Axes (default: a new figure); `num_v`: points across each flap.

    **Returns:** the figure.  Outer flap (+) orange, inner flap (-) blue, ridge black.

    **Raises:** `ValueError` for an input it cannot read, or a bad `width`/`num_v`.
    """
    X, kappa_g, title = solution_arrays(sol_or_arrays)
    plus, minus = flap_surfaces(X, kappa_g, width, num_v)
    if ax is None:
        fig = matplotlib.figure.Figure(figsize=(6.0, 5.0))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    for surf, color, label in ((plus, COLOR_PLUS, "outer flap (+)"),
                               (minus, COLOR_MINUS, "inner flap (-)")):
        S = _closed(surf)
        ax.plot_surface(S[..., 0], S[..., 1], S[..., 2], color=color, alpha=0.75,
                        linewidth=0, shade=True, label=label)
    R = _closed(X[:, 0:3])
    ax.plot(R[:, 0], R[:, 1], R[:, 2], color=COLOR_RIDGE, lw=1.5, label="ridge R(s)")
    pts = np.concatenate([plus.reshape(-1, 3), minus.reshape(-1, 3)])
    finite = pts[np.all(np.isfinite(pts), axis=1)]
    if finite.size:
        lo, hi = finite.min(axis=0), finite.max(axis=0)
        mid, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) or 1.0
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(loc="upper left", fontsize="small")
    if title:
        ax.set_title(title, fontsize="medium")
    return fig
