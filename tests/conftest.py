"""Test configuration: strict dtype promotion and rank promotion, float64 on."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# `import bistrip_jax` (and each command run in-process, `main([...])`) turns on the
# persistent compilation cache and the exported-program cache in ~/.cache unless this says
# off: the tests keep off the user's cache (the tests of the caches, and the subprocess
# tests, name their own temporary folder)
os.environ["BISTRIP_JAX_CACHE"] = "off"

import jax  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (turns on float64)

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")
