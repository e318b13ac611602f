"""Draw ``docs/figures/pinch_geometry.png``: the pinch-test geometry of ``docs/pinch.md``.

Run from the repository root: ``.venv/bin/python docs/make_pinch_figure.py``.  The flap
shapes are real equilibria of :mod:`bistrip_jax.scenes._pinch` (Kr_hat = 3, beta_n = 0.45,
f_hat = 1.2).
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import bistrip_jax  # noqa: E402,F401
from bistrip_jax.model._ridge import LinearRidge  # noqa: E402
from bistrip_jax.scenes._pinch import pinch_shape, solve_pinch  # noqa: E402

Kr_hat, beta_n, f_hat = 3.0, 0.45, 1.2
law = LinearRidge(Kr=Kr_hat, beta_n=beta_n)
sol = solve_pinch(law, f_hat)
xy = np.asarray(pinch_shape(law, f_hat, 101))
rest = np.asarray(pinch_shape(law, 0.0, 2))
theta0, phi = float(sol.theta0), float(sol.phi)
X, Y = xy[-1]

fig, ax = plt.subplots(figsize=(6.4, 5.0))
ax.axhline(0, color="0.7", lw=0.8, ls="-.")
ax.text(0.55, -0.08, "symmetry plane", color="0.5", fontsize=8)
for sgn in (1, -1):
    ax.plot(rest[:, 0], sgn * rest[:, 1], color="0.75", lw=1.5, ls="--")
    ax.plot(xy[:, 0], sgn * xy[:, 1], color="C0", lw=3)
    ax.plot([0, X], [0, sgn * Y], color="C2", lw=1, ls=":")
    ax.annotate("", xy=(X, sgn * (Y - 0.25)), xytext=(X, sgn * Y),
                arrowprops=dict(arrowstyle="-|>", color="C3", lw=2))
ax.text(X + 0.03, Y - 0.2, r"$f$", color="C3", fontsize=13)
ax.text(X + 0.03, -Y + 0.15, r"$f$", color="C3", fontsize=13)
ax.plot(0, 0, "ko", ms=6)
ax.text(-0.12, -0.07, "ridge\n(hinge $Q_r$)", fontsize=8, ha="right")
r1, r2 = 0.28, 0.45
t = np.linspace(0, theta0, 30)
ax.plot(r1 * np.cos(t), r1 * np.sin(t), "k", lw=1)
ax.text(r1 * np.cos(theta0 / 2) + 0.02, r1 * np.sin(theta0 / 2), r"$\theta_0$", fontsize=12)
t = np.linspace(-phi / 2, phi / 2, 30)
ax.plot(r2 * np.cos(t), r2 * np.sin(t), "C2", lw=1)
ax.text(r2 + 0.02, -0.06, r"$\phi$", color="C2", fontsize=12)
ax.annotate("", xy=(1.25, 0), xytext=(1.05, 0), arrowprops=dict(arrowstyle="->"))
ax.text(1.2, 0.05, r"$x$ (bisector)", fontsize=8)
ax.text(0.45, 0.85, r"flap: $\theta'' = \hat f \cos\theta$, $S\in[0,1]$", fontsize=9)
ax.text(-0.5, 0.55, r"$\theta_0 = \pi/2-\beta$" "\n" r"dihedral $=2\theta_0=\pi-2\beta$",
        fontsize=9)
ax.text(0.3, -0.95, "dashed: rest shape ($f=0$, $\\theta_0=\\pi/2-\\beta_n$)", fontsize=8,
        color="0.5")
ax.set_aspect("equal")
ax.set_xlim(-0.6, 1.35)
ax.set_ylim(-1.05, 1.05)
ax.set_xticks([])
ax.set_yticks([])
ax.set_title(rf"pinch test (sec. 6.2): $\hat K_r={Kr_hat:g}$, $\beta_n={beta_n:g}$, "
             rf"$\hat f={f_hat:g}$")
out = Path(__file__).resolve().parent / "figures" / "pinch_geometry.png"
out.parent.mkdir(parents=True, exist_ok=True)
fig.savefig(out, dpi=130, bbox_inches="tight")
print(f"wrote {out}: theta0 = {theta0:.4f}, phi = {phi:.4f}")
