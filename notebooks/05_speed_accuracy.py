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
# # 05 — Speed against accuracy: the price of each knob
#
# The ring solver's knobs are the diffrax solver, the fixed steps per segment (or an
# adaptive `rtol`), and the number of shooting segments. `benchmarks/speed_accuracy.py`
# measures, for the default scene, the error (against Dopri8 32 x 32, itself checked by
# halving its steps) and the cold (with compilation) and warm wall time of one solve, of the
# ridge threshold's location and of the ridge fold's location, for each setting, in one run.
# This notebook reads its results and repeats one measurement live.

# %%
import json
import time
from pathlib import Path

import jax
import matplotlib.pyplot as plt
import numpy as np

import bistrip_jax  # turns on float64
from bistrip_jax.analysis import ridge_threshold
from bistrip_jax.base_state import RingParameters
from bistrip_jax.solvers import Shooting, shooting_jacobian
from bistrip_jax.solvers.shooting import circle_nodes, family_code
from scipy.optimize import minimize_scalar

res = json.loads(Path("../benchmarks/results/speed_accuracy.json").read_text())
print("measured with jax", res["jax"], "on", res["device"], f"({res['cpu_count']} cores);", res["precision"])
print("reference's own change when its steps are halved:", res["reference_error_estimate"])


# %%
def cell(q, err="err"):
    if not q:
        return "-"
    e = q.get(err)
    return ("failed" if e is None else f"{e:8.1e}") + f" | {q.get('warm_s', float('nan')):6.2f} s"

print(f"{'setting':28s} {'solve: I_r error | warm':26s} {'threshold':22s} {'fold':22s}")
for r in res["rows"]:
    s = r["solve"]
    solve = cell(s, "err_I_r") if s["converged"] else "failed: " + s["reason"][:18]
    print(f"{r['setting']:28s} {solve:26s} {cell(r.get('threshold')):22s} {cell(r.get('fold')):22s}")

# %%
fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
for ax, key, err, title in ((axs[0], "solve", "err_I_r", "one solve ($I_r$)"),
                            (axs[1], "threshold", "err", "ridge threshold"),
                            (axs[2], "fold", "err", "ridge fold")):
    for i, r in enumerate(res["rows"]):
        q = r.get(key, {})
        if q.get(err) is None or q.get("warm_s") is None:
            continue
        ax.loglog(q["warm_s"], max(q[err], 1e-16), "o", color=f"C{i % 10}")
        ax.annotate(r["setting"], (q["warm_s"], max(q[err], 1e-16)), fontsize=7,
                    xytext=(3, 3), textcoords="offset points")
    ax.set(xlabel="warm wall time (s)", ylabel="error vs reference", title=title)
plt.tight_layout()

# %% [markdown]
# ## One knob, live: steps per segment and the threshold's location
#
# The ridge threshold $n = 2$ is where the plain BVP's Jacobian on the circle becomes
# singular. Locating it as the minimum of the smallest singular value (no closed form
# inside the bracket) with 4 and with 8 Tsit5 steps per segment: when this was generated,
# both came out 2.0e-9 from the closed form. That is the floor of this locator (the minimum
# of a V-shaped function, resolved to ~1e-9 in `beta_n`), not the discretisation: against
# the Dopri8 reference with the same locator the benchmark measured 4.0e-12 (4 steps) and
# 6.2e-14 (8 steps). Knowing which error dominates is part of the price of a knob.

# %%
closed = float(ridge_threshold(155.0, 0.535, 2))
jac = jax.jit(shooting_jacobian, static_argnums=(2,))
for steps in (4, 8):
    sh = Shooting(num_segments=32, steps_per_segment=steps)

    def sigma_min(b):
        p = RingParameters(155.0, 0.535, b)
        z = sh.pack(circle_nodes(p, sh), p)
        return np.linalg.svd(np.asarray(jac(z, p, sh, family_code("none"))), compute_uv=False)[-1]

    t0 = time.time()
    b = minimize_scalar(sigma_min, bounds=(closed - 5e-3, closed + 5e-3), method="bounded",
                        options=dict(xatol=1e-11)).x
    print(f"32 x {steps}: threshold {b:.10f}, error vs closed form {abs(b - closed):.1e}, "
          f"{time.time() - t0:.1f} s (compilation included)")
