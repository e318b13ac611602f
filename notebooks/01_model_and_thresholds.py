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
# # 01 — The bistrip model and its closed-form thresholds
#
# A creased annular strip (a *bistrip*) is modelled, after Dias & Audoly ("A non-linear rod
# model for folded elastic strips"), as a Kirchhoff rod whose centerline is the ridge, whose
# material frame is the bisecting frame $(D_I, D_{II}, D_{III})$ and whose extra internal
# degree of freedom is the half ridge angle $\beta$. The ridge is an elastic hinge,
# $Q_r(2\beta) = K_r(2\beta - 2\beta_n)$, with natural half-angle $\beta_n$.
#
# Units are those of sec. 7: ring radius $r_0 = 1$, flap bending modulus $B = 1$. The
# parameters are
#
# * $\overline{K}_r = K_r r_0^2 / B$, the dimensionless ridge stiffness;
# * $\beta_0 \in (0, \pi/2)$, the half ridge angle of the circular ring (set by the removed
#   sector, `eq:planar-beta0`);
# * $\beta_n$, the natural angle of the hinge — the continuation parameter.
#
# This notebook: the prestress of the circular ring (sec. 4), the closed-form buckling
# thresholds of both families (sec. 5) for the paper's default scene
# $\overline{K}_r = 155$, $\beta_0 = 0.535$, their map over $(\overline{K}_r, \beta_0)$,
# and a look at the non-linear constitutive law (sec. 3).

# %%
import math

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import bistrip_jax  # turns on float64
from bistrip_jax.analysis import (BETA_N_MAX, centerline_threshold, ridge_threshold,
                                  threshold_map, threshold_table)
from bistrip_jax.base_state import (lambda_plus_circular, prestress_moment,
                                    transition_beta_n)
from bistrip_jax.model import constitutive_law
from bistrip_jax.plotting import plot_threshold_map

Kr_bar, beta0 = 155.0, 0.535  # default scene, sec. 7

# %% [markdown]
# ## The circular ring and its prestress (sec. 4)
#
# The circle is always an equilibrium. Its bending prestress is
# (`eq:momentPreStress-Explicit`)
# $$M_{II}^0 = 2\left(1 + \frac{Q_0}{\tan\beta_0}\right), \qquad
# Q_0 = \overline{K}_r (2\beta_0 - 2\beta_n),$$
# positive (*overcurved*) for $\beta_n$ below the transition
# $\beta_n = \beta_0 + \tan\beta_0 / (2\overline{K}_r)$ and negative (*undercurved*) above
# it. The ridge thresholds lie on the overcurved side, the centerline thresholds on the
# undercurved side.

# %%
tab = threshold_table(Kr_bar, beta0, n_max=6)
trans = tab.transition
print(f"Kr_bar = {Kr_bar:g}, beta0 = {beta0:g}")
print(f"transition (M_II^0 = 0): beta_n = {trans:.6f}   (paper: 0.537)")
print(f"{'n':>3s} {'ridge':>10s} {'centerline':>11s}")
for n, r, c in zip(tab.n, tab.ridge, tab.centerline):
    print(f"{n:3d} {r:10.6f} {c:11.6f}")
for f in tab.first:
    print(f"first as beta_n {f.direction}: {f.family} n = {f.n} at {f.beta_n:.6f}")

# %%
beta_n = np.linspace(0.0, 0.75, 400)
M0 = np.asarray(prestress_moment(Kr_bar, beta0, beta_n))

fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
ax.plot(beta_n, M0, "k", lw=1.5, label=r"$M_{II}^0(\beta_n)$")
ax.axhline(0, color="0.6", lw=0.8)
ax.axvline(trans, color="C2", ls="--", label=f"transition {trans:.4f}")
ax.axvline(beta0, color="0.4", ls=":", label=rf"$\beta_n = \beta_0$ = {beta0}")
for i, n in enumerate(tab.n):
    ax.axvline(tab.ridge[i], color="C0", lw=0.8, alpha=1 - 0.13 * i,
               label="ridge thresholds, n = 2..6" if i == 0 else None)
    ax.axvline(tab.centerline[i], color="C3", lw=0.8, alpha=1 - 0.13 * i,
               label="centerline thresholds, n = 2..6" if i == 0 else None)
ax.fill_between(beta_n, M0, 0, where=M0 > 0, color="C0", alpha=0.08)
ax.fill_between(beta_n, M0, 0, where=M0 < 0, color="C3", alpha=0.08)
ax.text(0.05, 0.1, "overcurved", transform=ax.transAxes, color="C0")
ax.text(0.8, 0.9, "undercurved", transform=ax.transAxes, color="C3")
ax.set_xlabel(r"natural half-angle $\beta_n$ (rad)")
ax.set_ylabel(r"prestress $M_{II}^0$  ($B/r_0$)")
ax.set_title(r"Circular ring, $\overline{K}_r = 155$, $\beta_0 = 0.535$")
ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 0.15));

# %% [markdown]
# ## Thresholds of both families against $n$ (sec. 5)
#
# Ridge family (`eq:RidgeModeCriterion`):
# $\overline{K}_r\,\frac{2\beta_0 - 2\beta_n}{\tan\beta_0}
# = \frac{\overline{K}_r + n^2 + \tan^2\beta_0/2}{1/2 + \tan^2\beta_0}$;
# centerline family (`eq:centerlineModeCriterion`):
# $\overline{K}_r\,\frac{2\beta_0 - 2\beta_n}{\tan\beta_0} = 1 - 2n^2$.
# Both are linear in $\beta_n$. Lowering $\beta_n$ from $\beta_0$ first meets the ridge
# threshold with $n = 2$; raising it first meets the centerline threshold with $n = 2$.
# Beyond $|\beta_n| = \pi/2$ the natural dihedral angle $\pi - 2\beta_n$ would make the
# flaps interpenetrate (sec. 7): such thresholds are not physical.

# %%
ns = np.arange(2, 13)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
for ax, K in zip(axes, (Kr_bar, 10.0)):
    r = np.asarray(ridge_threshold(K, beta0, ns))
    c = np.asarray(centerline_threshold(K, beta0, ns))
    ax.plot(ns, r, "o-", color="C0", label="ridge")
    ax.plot(ns, c, "s-", color="C3", label="centerline")
    ax.axhline(beta0, color="0.4", ls=":", label=r"$\beta_0$")
    ax.axhline(float(transition_beta_n(K, beta0)), color="C2", ls="--", label="transition")
    for s in (1, -1):
        ax.axhline(s * BETA_N_MAX, color="k", lw=0.8)
    ax.axhspan(BETA_N_MAX, max(BETA_N_MAX, c.max()) + 0.1, color="0.85", hatch="//")
    ax.set_xlabel("wavenumber n")
    ax.set_ylabel(r"threshold $\beta_n$ (rad)")
    ax.set_title(rf"$\overline{{K}}_r = {K:g}$, $\beta_0 = {beta0}$  (grey: $|\beta_n| > \pi/2$)")
    ax.legend(fontsize=8)

# %% [markdown]
# ### A discrepancy in the paper: the centerline threshold
#
# The paper (sec. 7) quotes $\beta_{n,crit}^{ridge} = 0.177$ and
# $\beta_{n,crit}^{ctl} = 2.612$ for $\overline{K}_r = 155$, $\beta_0 = 0.535$, $n = 2$.
# The ridge value agrees with `eq:RidgeModeCriterion` (0.1775). The centerline value does
# not: `eq:centerlineModeCriterion` gives
# $\beta_n = \beta_0 + 7\tan\beta_0 / (2\overline{K}_r) = 0.5484$ at $\overline{K}_r = 155$.
# The quoted 2.612 is what the same equation gives with $\overline{K}_r = 1$ (2.609). The
# package follows the equations (and the nonlinear solver decides, see the next
# notebooks).

# %%
c155 = float(centerline_threshold(155.0, beta0, 2))
c1 = float(centerline_threshold(1.0, beta0, 2))
r155 = float(ridge_threshold(155.0, beta0, 2))
print(f"ridge      n=2, Kr_bar=155: {r155:.4f}   (paper: 0.177)")
print(f"centerline n=2, Kr_bar=155: {c155:.4f}   (paper quotes 2.612)")
print(f"centerline n=2, Kr_bar=1  : {c1:.4f}   <- what the paper's 2.612 matches")
assert abs(c155 - 0.5484) < 1e-4 and abs(c1 - 2.609) < 1e-3

# %% [markdown]
# ## The threshold map over $(\overline{K}_r, \beta_0)$
#
# One jitted call evaluates both families for all $n$ on the grid (the same kernel as
# `bistrip map`, on a smaller grid here). Hatched: $|\beta_n| > \pi/2$. The star marks the
# default scene.

# %%
Kr_grid = np.geomspace(1.0, 1e4, 120)
b0_grid = np.linspace(0.02, 1.5, 120)
n_grid = np.arange(2, 7)

@jax.jit
def map_kernel(K, b0, n):
    return threshold_map(K[:, None, None], b0[None, :, None], n[None, None, :])

ridge, ctl, tr = map_kernel(jnp.asarray(Kr_grid), jnp.asarray(b0_grid), jnp.asarray(n_grid))
data = {"Kr_bar": Kr_grid, "beta0": b0_grid, "n": n_grid, "ridge": np.asarray(ridge),
        "centerline": np.asarray(ctl), "transition": np.asarray(tr)[:, :, 0]}
adm = np.abs(data["centerline"][:, :, 0]) <= BETA_N_MAX
print(f"centerline n=2 admissible on {adm.mean():.1%} of the grid")
fig = plot_threshold_map(data)

# %% [markdown]
# ## The non-linear constitutive law (sec. 3)
#
# `constitutive_law(beta, beta', Omega_II, Omega_III, Lambda_+, Lambda_-)` returns the total
# moment $M$ and the half-difference $\Delta$ in the bisecting frame
# (`eq:effectiveConstitutiveLaw`). On the circle ($\beta = \beta_0$, $\beta' = 0$,
# $\Omega_{II} = 1$, $\Omega_{III} = 0$, $\Lambda_- = 0$ and $\Lambda_+$ from the ridge
# balance) $M_{II}$ equals the prestress $M_{II}^0$ above. Twisting the ring
# ($\Omega_{III} \neq 0$) at fixed other arguments: $M_{II}$ falls off as
# $\Omega_{III}^4/\sigma^4$ through $b_1^+$, with $\sigma = \Omega_{II}\sin\beta$, and
# $M_{III}$ departs from the nearly-circular law $4\Omega_{III}$
# (`eq:linearizedFinalConstitutive`) as $\Omega_{III}^2/\sigma^2$.

# %%
beta_n0 = 0.3
Lp = lambda_plus_circular(Kr_bar, beta0, beta_n0)
Om3 = np.linspace(-0.3, 0.3, 201)
M, Delta = constitutive_law(beta0, 0.0, 1.0, Om3, Lp, 0.0)
M = np.asarray(M)
M0 = float(prestress_moment(Kr_bar, beta0, beta_n0))
i0 = np.argmin(np.abs(Om3))
print(f"M_II at Omega_III = 0: {M[i0, 1]:.6f};  prestress M_II^0: {M0:.6f}")
assert abs(M[i0, 1] - M0) < 1e-9 * abs(M0)

fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
axes[0].plot(Om3, M[:, 1] - M0, "C0")
axes[0].set_ylabel(r"$M_{II} - M_{II}^0$")
axes[0].set_title(rf"$\beta = \beta_0$, $\beta' = 0$, $\Omega_{{II}} = 1$, $\beta_n = {beta_n0}$")
axes[1].plot(Om3, M[:, 2], "C3", label="full law")
axes[1].plot(Om3, 4 * Om3, "k--", lw=0.8, label=r"nearly circular $4\Omega_{III}$")
axes[1].set_ylabel(r"$M_{III}$")
axes[1].legend(fontsize=8)
for ax in axes:
    ax.set_xlabel(r"twist $\Omega_{III}$")
    ax.axvline(0, color="0.7", lw=0.6)
