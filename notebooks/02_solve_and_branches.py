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
# # 02 — Solving the ring and following its branches
#
# The closed ring of sec. 7: the 17-dimensional ODE $X' = \Phi(X)$
# (`eq:auto-differentialeq`) with the periodicity conditions `eq:auto-bcs`, solved by
# multiple shooting and Newton (`solvers/`), then continued in the natural angle $\beta_n$
# (`continuation/`, `scenes/_ring.py`). Sizes here are small (32 segments x 8 Tsit5 steps)
# so that the notebook runs in about a minute; `bistrip diagram` runs the full job.

# %%
import math
import time

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import bistrip_jax  # turns on float64
from bistrip_jax.analysis import ridge_threshold
from bistrip_jax.base_state import RingParameters
from bistrip_jax.plotting import plot_solution_3d
from bistrip_jax.scenes import MU_STOP, circle_bifurcations, default_algorithm, follow_branch
from bistrip_jax.solvers import Shooting, solution_derivatives, solve_ring

Kr_bar, beta0 = 155.0, 0.535           # the paper's default scene
shooting = Shooting(num_segments=32, steps_per_segment=8)
print("ridge threshold n = 2 (closed form):", float(ridge_threshold(Kr_bar, beta0, 2)))

# %% [markdown]
# ## One equilibrium
#
# Between the ridge threshold (0.1775) and the fold (0.196) a buckled ridge solution
# coexists with the circle. Seed Newton with the circle plus a small multiple of the
# linear ridge mode $\hat\beta = a\cos 2s$. The result carries its own checks: the scaled
# residual, the Newton steps, and the unfolding unknown $\mu$, which is 0 on every true
# solution.

# %%
params = RingParameters(Kr_bar=Kr_bar, beta0=beta0, beta_n=0.18)
t0 = time.time()
sol = solve_ring(params, seed="ridge", n=2, amplitude=0.05, shooting=shooting)
print(f"converged={sol.converged}  residual={float(sol.residual_norm):.1e}  "
      f"iterations={int(sol.iterations)}  mu={float(sol.mu):.1e}  ({time.time() - t0:.1f} s with compilation)")
print(f"I_r = {float(sol.I_r):.5f}, I_c = {float(sol.I_c):.1e} (planar centerline: appendix B)")

fig = plt.figure(figsize=(10, 3.6))
ax = fig.add_subplot(1, 2, 1)
ax.plot(sol.s, sol.beta)
ax.axhline(beta0, color="0.6", lw=0.8, ls=":")
ax.set(xlabel="arc length $s$", ylabel=r"$\beta(s)$", title=r"half ridge angle, $\beta_n = 0.18$")
plot_solution_3d(sol, ax=fig.add_subplot(1, 2, 2, projection="3d"))
plt.tight_layout()

# %% [markdown]
# ## Derivatives of a solution
#
# `solution_derivatives` differentiates any output with respect to
# $(\overline{K}_r, \beta_0, \beta_n)$ by the implicit function theorem through the Newton
# solve (forward mode). A central finite difference in $\beta_n$ is the independent check.

# %%
d = solution_derivatives(params, sol, family="ridge", shooting=shooting)
h = 1e-5
Ir = lambda bn: float(solve_ring(params.replace(beta_n=bn), sol, shooting=shooting).I_r)
fd = (Ir(0.18 + h) - Ir(0.18 - h)) / (2 * h)
print("dI_r/d(Kr_bar, beta0, beta_n) =", np.asarray(d["I_r"]))
print(f"finite difference in beta_n: {fd:.6f}  (implicit: {float(d['I_r'][2]):.6f})")

# %% [markdown]
# ## A branch, its fold, and where it stops
#
# From the circle's bifurcation point (found from the exact Jacobian of the ODE, without
# the closed form), switch onto the ridge branch and continue it by pseudo-arclength. The
# fold is located by a bordered solve. With only 8 steps per segment the branch stops
# shortly after the fold with a reason: $|\mu|$ grows past $10^{-4}$, i.e. the shooting no
# longer resolves the localising profile (the full job uses 64 steps and reaches
# $\beta \to 0$; `docs/numerics.md`).

# %%
p0 = RingParameters(Kr_bar, beta0, beta0)
bps = circle_bifurcations(p0, shooting, (0.0, 0.7), ns=(2,))
for bp in bps:
    print(f"{bp.family:10s} n={bp.n} at beta_n = {bp.beta_n:.10f}  (null dimension {bp.null_dim})")
bp = next(b for b in bps if b.family == "ridge")
alg = default_algorithm(shooting, detection=dict(branch_points=False), max_points=20)
t0 = time.time()
br = follow_branch(bp, p0, shooting, alg)
print(f"{len(br.beta_n)} points in {time.time() - t0:.0f} s; folds {br.folds}; end: {br.end_reason}")

# %%
fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
axs[0].plot(br.beta_n, br.I_r, "o-", ms=3, color="C1", label="ridge n = 2")
axs[0].plot([bp.beta_n], [0.0], "o", mfc="white", color="C1")
for f in br.folds:
    axs[0].axvline(f, color="k", lw=0.8, ls="--")
axs[0].axhline(0.0, color="0.6", lw=2, label="circle")
axs[0].set(xlabel=r"$\beta_n$", ylabel=r"$I_r$", title="ridge branch and its fold")
axs[0].legend()
axs[1].semilogy(br.beta_n, np.abs(br.mu) + 1e-17, "o-", ms=3)
axs[1].axhline(MU_STOP, color="r", lw=0.8, ls=":")
axs[1].set(xlabel=r"$\beta_n$", ylabel=r"$|\mu|$", title="the built-in check grows past the fold")
plt.tight_layout()

# %% [markdown]
# ## Failures come with reasons
#
# A seed whose amplitude exceeds $\beta_0$ crosses $\beta = 0$, the edge of the model's
# domain (sec. 4.2). The solve is flagged, never reported as a success; with
# `throw=True` (the default) it raises with the reason.

# %%
bad = solve_ring(params, seed="ridge", amplitude=0.6, shooting=shooting, throw=False)
print("converged:", bad.converged, "| reason:", bad.reason)
