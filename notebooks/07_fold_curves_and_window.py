# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 — Fold curves and the bistability window
#
# On the default scene ($\overline{K}_r = 155$, $\beta_0 = 0.535$) the ridge branch
# $n = 2$ leaves the circle at its threshold and turns back at a fold: between the two the
# circle and the buckled ring coexist (fig. `PhaseDiagram`).  Here the fold is followed as
# the solution of one system (the shooting BVP plus a fold condition,
# `bistrip_jax.scenes.fold_system`) in a second parameter, down to the **degenerate
# point** where it meets the branch point and the window closes; then the window is
# mapped over $(\overline{K}_r, \beta_0)$ by continuing the fold along the grid
# (`bistrip_jax.maps.fold_window_map`).  Sizes are small; `docs/maps.md` has the measured
# costs of the full maps.

# %%
import time

import jax
import matplotlib.pyplot as plt
import numpy as np

import bistrip_jax  # turns on float64
from bistrip_jax import maps
from bistrip_jax.base_state import RingParameters
from bistrip_jax.plotting import plot_fold_curve, plot_window_map
from bistrip_jax.scenes import fold_beta_n, fold_curve, start_fold
from bistrip_jax.solvers import Shooting

# the window map's discretisation (32 segments x 8 Tsit5 steps): the folds of both
# routes below are folds of the same discrete problem
sh = Shooting()
scene = RingParameters(155.0, 0.535, 0.0)

# %% [markdown]
# ## The fold curve in $\beta_0$
#
# One branch continuation finds the fold at the scene (`start_fold`, the diagram's
# route); the fold system then carries it to smaller $\beta_0$.  The curve stops at the
# degenerate point, located from folds solved at fixed small amplitudes.

# %%
t0 = time.perf_counter()
start = start_fold(scene, sh, "ridge", 2)
curve = fold_curve(scene, "ridge", 2, vary="beta0", to=0.2, at=[0.4, 0.5], shooting=sh, start=start)
print(f"{len(curve.beta0)} points in {time.perf_counter() - t0:.0f} s; fold at beta0 = 0.535: "
      f"{start[0][-1]:.8f}")
print("end:", curve.end_reason)
print("degenerate point:", curve.degenerate)
for b, bn in zip(curve.at_beta0, curve.at_beta_n):
    print(f"fold at beta0 = {b:.2f}: beta_n = {bn:.8f}")

# %%
fig, ax = plt.subplots(figsize=(6, 4.5))
plot_fold_curve(curve, ax=ax)
plt.show()

# %% [markdown]
# Next to the degenerate point the window's width grows like the square of the
# distance to it (`beta_fold - beta_thr = -a2^2 / (4 a4)` with `a2` linear in the
# distance): a straight line of slope 2 in log-log axes.

# %%
b_star = curve.degenerate["beta0"]
width = curve.beta_n - curve.threshold
near = (curve.beta0 - b_star > 2e-3) & (curve.beta0 - b_star < 5e-2) & (width > 0)
slope = np.polyfit(np.log(curve.beta0[near] - b_star), np.log(width[near]), 1)[0]
print(f"width exponent near the degenerate point: {slope:.2f}")
fig, ax = plt.subplots(figsize=(5, 3.6))
ax.loglog(curve.beta0[near] - b_star, width[near], "o-")
ax.set_xlabel(r"$\beta_0 - \beta_0^*$")
ax.set_ylabel("window width (rad)")
ax.set_title(f"measured exponent {slope:.2f}")
plt.show()

# %% [markdown]
# ## The fold's derivative
#
# `fold_beta_n` is differentiable: `jax.jacfwd` gives $\partial\beta_{n,\mathrm{fold}} /
# \partial(\overline{K}_r, \beta_0)$ by the implicit function theorem through the fold
# system's exact derivative, here beside central differences.

# %%
y0, args = start
d_auto = jax.jacfwd(fold_beta_n, argnums=(0, 1))(155.0, 0.535, y0, args)
h = (1e-3, 1e-5)
d_fd = [(fold_beta_n(155.0 + h[0], 0.535, y0, args) - fold_beta_n(155.0 - h[0], 0.535, y0, args)) / (2 * h[0]),
        (fold_beta_n(155.0, 0.535 + h[1], y0, args) - fold_beta_n(155.0, 0.535 - h[1], y0, args)) / (2 * h[1])]
for name, a, f in zip(("Kr_bar", "beta0"), d_auto, d_fd):
    print(f"d beta_fold / d {name}: jacfwd {float(a):.10f}, central differences {float(f):.10f}")

# %% [markdown]
# ## The window map from fold curves
#
# The fold is continued along the grid: one branch continuation for the seed at
# (smallest $\overline{K}_r$, largest $\beta_0$), then the seed column in
# $\overline{K}_r$ and every row in $\beta_0$, each row predicted from the one before.
# Points past the degenerate point are `supercritical` (no window; light blue), and the
# degenerate curve is drawn.

# %%
Kr = np.geomspace(100.0, 220.0, 4)
b0 = np.linspace(0.3, 0.55, 6)
t0 = time.perf_counter()
wm = maps.fold_window_map(Kr, b0, maps.FoldWindowSettings(shooting=sh))
print(f"{Kr.size * b0.size} points in {time.perf_counter() - t0:.0f} s (compile included)")
print("statuses:", maps.status.count_statuses(wm["status"]))
print("degenerate beta0 per row:", np.round(wm["degenerate_beta0"], 4))
print("Newton steps per point:", wm["newton_steps"].mean())

# %%
plot_window_map({**wm, "status_names": np.asarray(maps.status.NAMES)})
plt.show()
