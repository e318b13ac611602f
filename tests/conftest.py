"""Test configuration: strict dtype promotion and rank promotion, float64 on."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

import bistrip_jax  # noqa: E402,F401  (turns on float64)

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")
