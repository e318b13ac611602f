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
# # 03 — Maps over $(\overline{K}_r, \beta_0)$
#
# Three maps of `bistrip_jax/maps` (and `bistrip map`), from the cheapest to the most
# expensive: the closed-form thresholds of sec. 5 over a grid; the same thresholds found
# from the exact Jacobian of the full ODE without any closed form, vmapped over the grid
# (and sharded over every device); and the ridge branch's bistability window, from its
# threshold to its fold, by a fixed-shape continuation per grid point. Grids are tiny
# here; `docs/maps.md` has the measured costs.

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

import bistrip_jax  # turns on float64
from bistrip_jax import maps
from bistrip_jax.analysis import threshold_map
from bistrip_jax.plotting import plot_numeric_map

Kr = np.array([50.0, 155.0, 500.0])
b0 = np.array([0.3, 0.535, 0.9])
n = np.array([2, 3])

# %% [markdown]
# ## Numeric thresholds: no closed form, one compiled program for the grid
#
# Per grid point and wavenumber, the real test function $\det(A - i n I)$ (with $A$ the
# Jacobian of the ODE in the frame co-rotating with the circle) is scanned, bracketed and
# refined by `optimistix.Bisection`; every point carries a status code, and a failed point
# holds NaN with its reason, never a plausible number.

# %%
t0 = time.time()
num = maps.numeric_threshold_map(Kr, b0, n)
print(f"{Kr.size * b0.size} grid points x {n.size} wavenumbers in {time.time() - t0:.1f} s (compilation included)")
print("statuses:", maps.status.count_statuses(num["ridge_status"]))
ridge_cf, centerline_cf, _ = threshold_map(Kr[:, None, None], b0[None, :, None], n[None, None, :])
num["closed_ridge"], num["closed_centerline"] = np.asarray(ridge_cf), np.asarray(centerline_cf)
err = max(np.nanmax(np.abs(num["ridge"] - num["closed_ridge"])),
          np.nanmax(np.abs(num["centerline"] - num["closed_centerline"])))
print(f"largest |numeric - closed form| over the grid: {err:.1e}")

# %%
fig = plot_numeric_map(num)

# %% [markdown]
# ## The ridge bistability window
#
# Between the ridge threshold and the fold of the ridge branch, the circle and the
# buckled ring coexist: a ring there can snap between them. Per grid point,
# `maps.window_map` takes the numeric threshold, switches onto the branch, runs a fixed
# number of pseudo-arclength steps and locates the fold by bordered solves, one compiled
# program for the whole grid. Its compilation alone takes minutes on a 2-core CPU, too long
# for this notebook; run it with
#
# ```bash
# bistrip map --window --out out/window
# ```
#
# Measured for the paper's default scene (`docs/maps.md`, 32 x 8 shooting): threshold
# 0.1775094294, fold 0.19560905 (paper: 0.177 and 0.196), window width 0.0181.
