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
# # 06 — Ring: fitting the ridge stiffness to buckling onsets
#
# **What is fitted.** The ridge of a bistrip is a crease with a linear constitutive law
# $Q_r(2\beta) = K_r\,(2\beta - 2\beta_n)$ (`eq:linearRidgeConstitutiveLaw`): a natural half
# angle $\beta_n$ and a stiffness $K_r$. On the ring the stiffness enters only through the
# dimensionless $\overline{K}_r = r_0^2 K_r / B$ (`eq:dimensionlessRidgeStiffness`; the code
# writes `Kr_bar`, units of sec. 7: $r_0 = 1$, $B = 1$). The paper estimates
# $\overline{K}_r = 155$ for its paper models from a pinch test (sec. 6.2, notebook 04).
# Here the same number is fitted from rings instead.
#
# **From what data.** A ring cut from an annulus with a removed sector $\gamma$ closes into a
# circle with the uniform ridge angle $\beta_0 = \arccos(1 - \gamma / 2\pi)$
# (`eq:planar-beta0`). It stays circular as long as the crease's natural angle $\beta_n$ stays
# above the ridge threshold $\beta_{n,\mathrm{crit}}^{\mathrm{ridge}}(\overline{K}_r, \beta_0, n)$
# of `eq:RidgeModeCriterion` (sec. 5). Below it, the ridge buckles into a mode with $n$ waves.
# So each ring observed *at its onset* gives one pair $(\beta_{0,i}, \beta_{n,i})$, and
# $\overline{K}_r$ is the value that puts the threshold curve through those points:
#
# $$\min_{\log \overline{K}_r}\ \tfrac12 \sum_i \big(\beta_n^*(\overline{K}_r, \beta_{0,i})
# - \beta_{n,i}\big)^2 .$$
#
# `fitting.fit_onset` solves this problem by Levenberg–Marquardt in $\log\overline{K}_r$,
# which keeps it positive, and reports a standard error. The model $\beta_n^*$ is **not** the
# closed form: it is the root of $\operatorname{Im}\det(A - i n I)$, where $A$ is the exact
# Jacobian of the full 17-dimensional ODE in the frame co-rotating with the circle. That root
# is found by Newton (optimistix) and differentiated by the implicit function theorem
# (`docs/fitting_ring.md`). The closed form serves only as Newton's initial guess, and below
# to draw curves, once checked against the numeric thresholds.
#
# Sizes are small so that the notebook runs in the test suite: 8 rings, $n = 2$. Nearly all
# of its time goes into compiling the onset evaluation once. The fit itself takes about a
# second.

# %%
import csv
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import bistrip_jax  # turns on float64
from bistrip_jax.analysis import ridge_threshold
from bistrip_jax.cli.fit import read_onset_csv
from bistrip_jax.fitting import fit_onset, onset_fit_objective, ridge_onset

T_START = time.time()

# %% [markdown]
# ## 1. Synthetic measurements
#
# The true stiffness is the paper's $\overline{K}_r = 155$. There are eight rings with
# $\beta_0$ from 0.3 to 1.1 rad (removed sectors $\gamma$ from 0.28 to 3.47 rad), each
# observed at its $n = 2$ ridge onset. A Gaussian error of $10^{-4}$ rad (seed 0) is added to
# each onset $\beta_n$. `ridge_onset` also returns the implicit derivatives. The column
# $\partial\beta_n^*/\partial\log\overline{K}_r$ is the fit's Jacobian: it shows how much
# each ring tells about the stiffness.

# %%
KR_TRUE, N, SIGMA, SEED = 155.0, 2, 1e-4, 0
beta0 = np.linspace(0.3, 1.1, 8)
gamma = 2 * np.pi * (1 - np.cos(beta0))  # eq:planar-beta0, inverted

t0 = time.time()
onset, ok, d_Kr, d_beta0 = (np.asarray(a) for a in ridge_onset(KR_TRUE, beta0, N, derivatives=True))
print(f"onsets from the exact Jacobian: {time.time() - t0:.1f} s (compilation included)")
assert ok.all()  # every Newton solve converged on a ridge mode (not the centerline one)

# independent route: the closed form eq:RidgeModeCriterion. docs/fitting_ring.md measured
# differences <= 2e-16 over Kr_bar = 3..1e4; 1e-9 is the tolerance of tests/test_ring_fit.py
closed = np.asarray(ridge_threshold(KR_TRUE, beta0, N))
print(f"max |numeric - closed form| = {np.max(np.abs(onset - closed)):.1e} rad")
assert np.max(np.abs(onset - closed)) < 1e-9

rng = np.random.default_rng(SEED)
beta_n = onset + SIGMA * rng.standard_normal(beta0.size)

print(f"\n{'ring':>4} {'gamma':>8} {'beta0':>7} {'true onset':>11} {'measured':>11} "
      f"{'d beta_n*/d log Kr':>19}")
for i in range(beta0.size):
    print(f"{i:4d} {gamma[i]:8.4f} {beta0[i]:7.4f} {onset[i]:11.7f} {beta_n[i]:11.7f} "
          f"{d_Kr[i] * KR_TRUE:19.3e}")

# %% [markdown]
# The same data as the CSV file that `bistrip fit onset` reads: a header row and the columns
# `beta_n` and either `beta0` or `gamma`, in radians. It is written to a temporary folder and
# read back with the CLI's own reader. On the command line the fit is
# `bistrip fit onset onsets.csv --n 2 --json`, and it writes `onset_fit.json`. It is not run
# here, because a new process would compile everything again.

# %%
with tempfile.TemporaryDirectory() as tmp:
    path = Path(tmp) / "onsets.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["beta_n", "gamma"])
        w.writerows(zip(beta_n.tolist(), gamma.tolist()))
    print(path.read_text().splitlines()[:3], "...")
    back = read_onset_csv(path)
# the CSV round trip loses nothing (repr of a float64 is exact)
assert np.array_equal(back["beta_n"], beta_n) and np.array_equal(back["gamma"], gamma)

# %% [markdown]
# ## 2. The fit
#
# `fit_onset` starts from the closed form. That form is linear in $1/\overline{K}_r$
# (`eq:RidgeModeCriterion` rearranged as $\beta_n^* = a(\beta_0) - c(\beta_0, n) /
# \overline{K}_r$), so its linear least-squares solution serves as the start. The standard
# error is $\sqrt{\sigma^2 (J^T J)^{-1}}$ with $\sigma^2 = \mathrm{RSS}/(m-1)$, propagated
# from $\log\overline{K}_r$ to $\overline{K}_r$ by the delta method. The data are given as
# $\gamma$, as a measurement would give them. They are converted by `eq:planar-beta0`.

# %%
t0 = time.time()
fit = fit_onset(beta_n, gamma=gamma, n=N)
print(f"fit: {time.time() - t0:.1f} s, {int(fit.num_steps)} Levenberg-Marquardt steps, {fit.reason}")
print(f"Kr_bar = {float(fit.Kr_bar):.3f} +/- {float(fit.Kr_bar_se):.3f}   (true {KR_TRUE})")
print(f"       = {(float(fit.Kr_bar) - KR_TRUE) / float(fit.Kr_bar_se):+.2f} standard errors from the truth")
print(f"sigma  = {float(fit.sigma):.2e} rad (true noise {SIGMA:.0e}), {fit.dof} degrees of freedom")

assert bool(fit.converged)
# the fitted beta0 are the data's, through eq:planar-beta0 (arccos(cos x) = x to rounding)
assert np.allclose(np.asarray(fit.beta0), beta0, rtol=0, atol=1e-12)
# Gaussian noise and a model that is exact at the truth: the estimate lies within 3 standard
# errors of the truth with probability 99.7 %; with the seed fixed this is deterministic, and
# it fails if the thresholds, their derivatives or the standard error are wrong
assert abs(float(fit.Kr_bar) - KR_TRUE) < 3 * float(fit.Kr_bar_se)
# sigma^2 * dof / SIGMA^2 is chi^2 with 7 dof: below 0.25 SIGMA^2 with probability 2.8 %, above
# 4 SIGMA^2 with 0.02 % (deterministic with the seed fixed; measured 0.6 SIGMA); fails if the
# residuals are not the noise (a wrong model) or if dof is miscounted by a lot
assert 0.5 * SIGMA < float(fit.sigma) < 2 * SIGMA
# the fitted thresholds are the closed form at the fitted Kr_bar (same route as above)
assert np.max(np.abs(np.asarray(fit.beta_n_model)
                     - np.asarray(ridge_threshold(float(fit.Kr_bar), beta0, N)))) < 1e-9

# %% [markdown]
# ### Data, fitted and true onset curves
#
# The curves come from the closed form, which the cell above checked against the numeric
# thresholds to $10^{-9}$ at the data. The curves for the fitted and the true stiffness fall
# on top of each other at the scale of the left panel. The right panel subtracts the true curve.
# It shows the data (error bars: the true noise) and the fitted curve, in units of $10^{-4}$
# rad, with the band that one standard error of $\overline{K}_r$ gives.

# %%
b0_grid = np.linspace(0.25, 1.15, 200)
curve = lambda K: np.asarray(ridge_threshold(float(K), b0_grid, N))  # noqa: E731
Kf, Kse = float(fit.Kr_bar), float(fit.Kr_bar_se)

fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
a1.plot(b0_grid, b0_grid, color="0.7", lw=1, label=r"$\beta_n = \beta_0$")
a1.plot(b0_grid, curve(KR_TRUE), "k--", lw=1.5, label=rf"true $\overline{{K}}_r = {KR_TRUE:g}$")
a1.plot(b0_grid, curve(Kf), "C1", lw=1, label=rf"fit $\overline{{K}}_r = {Kf:.1f}$")
a1.plot(beta0, beta_n, "o", color="C0", label="onsets (data)")
a1.set(xlabel=r"$\beta_0$ (rad)", ylabel=r"$\beta_n$ at the ridge onset, $n=2$ (rad)",
       title="rings at their ridge buckling onset")
a1.legend(fontsize=8)

ref = curve(KR_TRUE)
a2.axhline(0, color="k", ls="--", lw=1, label="true curve")
a2.fill_between(b0_grid, (curve(Kf - Kse) - ref) / 1e-4, (curve(Kf + Kse) - ref) / 1e-4,
                color="C1", alpha=0.25, label=r"fit $\pm$ 1 s.e.")
a2.plot(b0_grid, (curve(Kf) - ref) / 1e-4, "C1", label="fit")
a2.errorbar(beta0, (beta_n - onset) / 1e-4, yerr=SIGMA / 1e-4, fmt="o", color="C0", label="data")
a2.set(xlabel=r"$\beta_0$ (rad)", ylabel=r"$\beta_n$ - true onset ($10^{-4}$ rad)",
       title="difference from the true curve")
a2.legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# How much each ring tells about the stiffness follows from the closed form,
# $\beta_n^* = a(\beta_0) - c(\beta_0, n)/\overline{K}_r$: the threshold depends on the
# stiffness only through $c/\overline{K}_r$. The table's column
# $\partial\beta_n^*/\partial\log\overline{K}_r$ is this $c/\overline{K}_r$. Here it varies
# only between $6.8\times10^{-3}$ and $9.7\times10^{-3}$ (largest near $\beta_0 \approx 0.65$),
# so all eight rings count about equally. For the same reason a stiffer ridge is harder to
# identify from onsets: the relative error grows roughly like $\overline{K}_r\,\sigma / c$.
#
# ## 3. What a gradient fit sees: the objective against $\overline{K}_r$
#
# `onset_fit_objective(log_Kr_bar, beta_n, beta0)` is the traceable form of the fit's
# objective $\tfrac12\sum_i r_i^2$. The grid below uses the fit's own compiled function,
# `ridge_onset`, which gives the thresholds and their implicit derivatives together. That
# function is already compiled, so 62 values of $\overline{K}_r$ cost well under a second.
# `onset_fit_objective`, compiled separately, is checked against the grid at the optimum and
# at $\pm 2$ standard errors. The slope
# $\sum_i r_i\,\partial\beta_n^*/\partial\log\overline{K}_r$ is what Levenberg–Marquardt
# receives. It is checked against central differences of the objective on the grid. Near the optimum the Gauss–Newton model
# $\tfrac12\mathrm{RSS} + \tfrac12 J^TJ\,(u - u^*)^2$ is the parabola that the fit fits.

# %%
u_star = float(fit.log_Kr_bar)
u_wide = np.log(np.geomspace(20.0, 5000.0, 41))
u_near = u_star + float(fit.log_Kr_bar_se) * np.linspace(-4, 4, 21)
u_all = np.concatenate([u_wide, u_near])

def objective_and_slope(u):
    # thresholds and d/d Kr_bar from the fit's compiled function (implicit derivatives)
    b, ok, dK, _ = (np.asarray(a) for a in ridge_onset(float(np.exp(u)), beta0, N, derivatives=True))
    assert ok.all()  # a ridge threshold exists and was found at every Kr_bar of the grid
    r = b - beta_n
    return 0.5 * float(np.sum(r**2)), float(np.sum(r * dK) * np.exp(u))

t0 = time.time()
FG = np.array([objective_and_slope(u) for u in u_all])
F, G = FG[:, 0], FG[:, 1]
F_wide, F_near, G_near = F[:u_wide.size], F[u_wide.size:], G[u_wide.size:]
print(f"objective and slope at {u_all.size} values of Kr_bar: {time.time() - t0:.1f} s")

t0 = time.time()
objective = jax.jit(onset_fit_objective, static_argnums=3)
F_check = np.array([float(objective(jnp.asarray(u_near[i]), jnp.asarray(beta_n), jnp.asarray(beta0), N))
                    for i in (5, 10, 15)])  # u* - 2 s.e., u*, u* + 2 s.e.
print(f"onset_fit_objective at 3 points: {time.time() - t0:.1f} s (compilation included)")
# the traceable objective against the grid: the same thresholds by another compilation;
# Newton's tolerance 1e-12 on residuals ~1e-4 allows ~1e-8 relative; tolerance 1e-6
print(f"max relative difference onset_fit_objective vs grid: {np.max(np.abs(F_check / F_near[[5, 10, 15]] - 1)):.1e}")
assert np.allclose(F_check, F_near[[5, 10, 15]], rtol=1e-6, atol=0)

JtJ = float(np.sum(np.asarray(fit.jacobian) ** 2))
gauss_newton = 0.5 * float(fit.rss) + 0.5 * JtJ * (u_near - u_star) ** 2

# the objective at the optimum is half the fit's RSS (same function, same point)
assert abs(F_near[10] - 0.5 * float(fit.rss)) < 1e-9 * float(fit.rss)
# the optimum is the smallest value on the close-up grid, and the middle of the wide one
assert np.argmin(F_near) == 10 and np.min(F_wide) >= F_near[10]
# one valley on the wide grid: the objective falls, then rises (a single sign change of the slope)
assert np.count_nonzero(np.diff(np.sign(np.diff(F_wide)))) == 1
# the implicit slope against central differences of the objective on the close-up grid:
# F is nearly quadratic over +-4 s.e., so the truncation error O(h^2 d3F/du3) with
# h = 0.4 s.e. is small: measured 5e-5 of the largest slope on the grid; tolerance 1e-3 of it
cd = (F_near[2:] - F_near[:-2]) / (u_near[2:] - u_near[:-2])
print(f"max |implicit - central difference| = {np.max(np.abs(G_near[1:-1] - cd)):.2e}, "
      f"largest slope {np.max(np.abs(G_near)):.2e}")
assert np.max(np.abs(G_near[1:-1] - cd)) < 1e-3 * np.max(np.abs(G_near))
# Gauss-Newton's parabola is the objective within 1 standard error: the neglected term
# sum r_i d2 beta_n*/du2 is small with residuals ~1e-4 rad (measured 0.12 % of the rise over
# 1 s.e.); tolerance 1 % of that rise
within = np.abs(u_near - u_star) <= float(fit.log_Kr_bar_se) * (1 + 1e-9)
rise = 0.5 * JtJ * float(fit.log_Kr_bar_se) ** 2
print(f"max |objective - Gauss-Newton| within 1 s.e. = {np.max(np.abs(F_near - gauss_newton)[within]):.2e}"
      f" (rise over 1 s.e. {rise:.2e})")
assert np.max(np.abs(F_near - gauss_newton)[within]) < 0.01 * rise

# %%
fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4))
a1.semilogy(np.exp(u_wide), F_wide, "C0.-")
a1.axvline(KR_TRUE, color="k", ls="--", lw=1, label="true")
a1.axvline(np.exp(u_star), color="C1", lw=1, label="fit")
a1.set_xscale("log")
a1.set(xlabel=r"$\overline{K}_r$", ylabel=r"$\frac{1}{2}\sum r_i^2$ (rad$^2$)",
       title="objective, wide range")
a1.legend(fontsize=8)

K_near = np.exp(u_near)
a2.plot(K_near, F_near, "C0o", label="objective")
a2.plot(K_near[[5, 10, 15]], F_check, "k+", ms=12, label="onset_fit_objective")
a2.plot(K_near, gauss_newton, "C1-", label="Gauss-Newton parabola")
a2.axvline(KR_TRUE, color="k", ls="--", lw=1, label="true")
a2.axvspan(np.exp(u_star - float(fit.log_Kr_bar_se)), np.exp(u_star + float(fit.log_Kr_bar_se)),
           color="C1", alpha=0.15, label=r"fit $\pm$ 1 s.e.")
a2.set(xlabel=r"$\overline{K}_r$", ylabel=r"$\frac{1}{2}\sum r_i^2$ (rad$^2$)",
       title=r"close-up, $\pm 4$ s.e.")
a2.legend(fontsize=8)

a3.plot(K_near, G_near, "C2o", label="implicit derivatives (ridge_onset)")
a3.plot(K_near[1:-1], cd, "k+", ms=9, label="central differences of the objective")
a3.axhline(0, color="0.6", lw=1)
a3.set(xlabel=r"$\overline{K}_r$", ylabel=r"$d(\frac{1}{2}\sum r_i^2)/d\log\overline{K}_r$",
       title="what the optimiser is given")
a3.legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# The wide panel shows the asymmetry that the closed form predicts. To the left the objective
# rises steeply, because a soft ridge moves every threshold by $c/\overline{K}_r$. To the
# right it flattens towards a plateau: as $\overline{K}_r \to \infty$ the thresholds tend to
# $a(\beta_0) = \beta_0 - \tan\beta_0/(1 + 2\tan^2\beta_0)$, whatever the stiffness. The fit
# in $\log\overline{K}_r$ sees one smooth valley with no other minimum on this range. Near the
# bottom the valley is the Gauss–Newton parabola, whose width gives the standard error.
#
# ## 4. The ridge-branch fit (not run here)
#
# `fitting.fit_branch` fits $\overline{K}_r$ (and optionally $\beta_0$) to a different
# measurement. A ring with the crease below the threshold is *on* the ridge branch, and its
# buckling indicator $I_r = \langle\beta'^2\rangle^{1/2}$ (`eq:auto-buckling-indicators`) is
# measured at several $\beta_n$. Each residual evaluation solves the ring's boundary-value
# problem (sec. 7) for every data point by multiple shooting, batched and warm started, and
# differentiates the solves in forward mode. Because $I_r$ does not change when a solution
# is shifted along $s$, the unknown orientation of a photographed ring does not enter.
#
# It is not run in this notebook because of its cost. The batched shooting solve and its
# Jacobian are one more compilation, measured at 31–40 s in `docs/fitting_ring.md`. After
# that, 4 points at 16 × 8 took 20 s, 43 s with $\beta_0$ also fitted. On this 2-core machine
# under load, one evaluation of 3 points at 16 × 4, compilation included, took 74 s. Added
# to the onset compilation above, that is beyond what this notebook may spend in the test
# suite. There is no `bistrip fit` sub-command for it
# yet (`bistrip fit` has `pinch` and `onset`). From Python, with
# $\overline{K}_r = 20$ (16 segments resolve the branch up to $\overline{K}_r \approx 50$):
#
# ```python
# import numpy as np
# from bistrip_jax.analysis import ridge_threshold
# from bistrip_jax.fitting import fit_branch, ridge_branch_points
#
# Kr, beta0 = 20.0, 0.535
# beta_n = float(ridge_threshold(Kr, beta0, 2)) - np.array([0.002, 0.004, 0.006, 0.008])
# # seed amplitude a = sqrt(2) I_r / n from the pitchfork law I_r ~ 1.42 sqrt(thr - beta_n)
# amplitude = np.sqrt(2) / 2 * 1.42 * np.sqrt(float(ridge_threshold(Kr, beta0, 2)) - beta_n)
# I_r, _, ok, _ = ridge_branch_points(Kr, beta0, beta_n, amplitude=amplitude)
# data = I_r + 1e-3 * np.random.default_rng(0).standard_normal(beta_n.size)
# fit = fit_branch(beta_n, data, beta0=beta0)          # fit_beta0=True to fit beta0 too
# print(fit.Kr_bar, fit.Kr_bar_se, fit.num_evaluations, fit.reason)
# ```
#
# `docs/fitting_ring.md` reports $20.0036 \pm 0.0039$ from 4 such points. For stiffer ridges,
# pass `shooting=Shooting(num_segments=default_num_segments(Kr_bar))`. Keep the data away
# from the fold of the branch, where the implicit derivatives blow up.

# %%
print(f"notebook run time: {time.time() - T_START:.0f} s")
