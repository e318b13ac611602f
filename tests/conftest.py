"""Test configuration: strict dtype promotion and rank promotion, float64 on."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# commands run in-process (`main([...])`) must not turn on the persistent compilation cache
# and the exported-program cache for the rest of this process (the subprocess tests name
# their own cache folder)
os.environ["BISTRIP_JAX_CACHE"] = "off"

import jax  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (turns on float64)

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")
