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
# # Pinch test: fitting the ridge stiffness (sec. 6.2)
#
# Synthetic pinch measurements `(theta0_i, phi_i)` with noise and **unknown loads** are fitted
# for `Kr_hat = w^2 Kr / B` (and `beta_n`); geometry and equations in `docs/pinch.md`.

# %%
# %matplotlib inline
import numpy as np
import matplotlib.pyplot as plt
import optimistix as optx

import bistrip_jax  # float64
from bistrip_jax.scenes import pinch_curve, pinch_linear_response
from bistrip_jax.fitting import fit_pinch, kr_bar_from_kr_hat
from bistrip_jax.plotting import plot_pinch_fit

# %% [markdown]
# ## Synthetic data: `Kr_hat = 20`, `beta_n = 0.5`, 10 loads, noise 1e-3 rad

# %%
Kr_true, beta_n_true, sigma, m = 20.0, 0.5, 1e-3, 10
f_max = 0.8 / (np.sin(beta_n_true) * (1 / Kr_true + 2 / 3))  # phi drops by ~0.8 rad
forces = np.linspace(0.1 * f_max, f_max, m)
th, ph, res = pinch_curve(Kr_true, beta_n_true, forces)
assert bool(np.all(np.asarray(res == optx.RESULTS.successful)))
rng = np.random.default_rng(0)
theta0 = np.asarray(th) + sigma * rng.standard_normal(m)
phi = np.asarray(ph) + sigma * rng.standard_normal(m)
print("small-load slopes d theta0/df, d phi/df:", [float(s) for s in pinch_linear_response(Kr_true, beta_n_true)])

# %% [markdown]
# ## Fit with `beta_n` unknown

# %%
fit = fit_pinch(theta0, phi, fit_beta_n=True)
print(f"converged: {bool(fit.converged)} ({fit.reason}), {int(fit.num_steps)} steps")
print(f"Kr_hat = {float(fit.Kr_hat):.3f} +/- {float(fit.Kr_hat_se):.3f}   (true {Kr_true})")
print(f"beta_n = {float(fit.beta_n):.4f} +/- {float(fit.beta_n_se):.4f}   (true {beta_n_true})")
print(f"sigma  = {float(fit.sigma):.2e} rad (true {sigma:.0e})")
print(f"Kr_bar for r0/w = 2: {float(kr_bar_from_kr_hat(fit.Kr_hat, 2.0, 1.0)):.2f}")
assert bool(fit.converged)
assert abs(np.log(float(fit.Kr_hat) / Kr_true)) < 3 * float(fit.log_Kr_hat_se)

# %% [markdown]
# ## Fitted curve over the data, with curves for other `Kr_hat`

# %%
fig = plot_pinch_fit(fit, theta0, phi)
fig

# %% [markdown]
# ## Residuals and recovered loads

# %%
fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5))
r = np.asarray(fit.residuals)
a1.plot(r[:m] * 1e3, "o", label=r"$\theta_0$")
a1.plot(r[m:] * 1e3, "s", label=r"$\phi$")
a1.set_xlabel("point"); a1.set_ylabel("model - data (mrad)"); a1.legend()
a2.errorbar(forces, np.asarray(fit.forces), yerr=np.asarray(fit.forces_se), fmt="o")
a2.plot(forces, forces, "k--", lw=1)
a2.set_xlabel(r"true $\hat f$"); a2.set_ylabel(r"fitted $\hat f$")
fig.tight_layout()
