"""Float64 set-up and checks, and what the backend allows (:func:`batched_lapack_safe`).

The physics needs float64 (``DESIGN.md``: the shooting Jacobian spans dozens of orders of
magnitude), so importing :mod:`bistrip_jax` turns on ``jax_enable_x64`` once.  Entry points
call :func:`check_x64` rather than assume it, because a user may turn it off afterwards.
"""

import jax


def enable_x64() -> None:
    """Turn on ``jax_enable_x64`` (done once by ``bistrip_jax/__init__.py``)."""
    jax.config.update("jax_enable_x64", True)


def check_x64() -> None:
    """Raise if float64 has been switched off since the package was imported.

    **Raises:** `RuntimeError` when ``jax_enable_x64`` is false.
    """
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(
            "bistrip_jax needs float64: jax_enable_x64 was switched off after import. "
            "Call jax.config.update('jax_enable_x64', True) before solving."
        )


def batched_lapack_safe() -> bool:
    """Whether programs that batch LAPACK kernels (`jax.vmap` of LU or SVD) may run here.

    Not on the CPU backend: XLA runs two of jaxlib's batched kernels at once on the
    threads of its pool, each waiting in `jax::ParallelBatchMap` for pieces queued on that
    same pool, and the process hangs (jax 0.10.2; native stacks in ``docs/numerics.md``,
    *Known limits*; seen with one OpenBLAS thread and with single-threaded Eigen).  The
    window map and the stability polish then run their points one after the other.
    """
    return jax.default_backend() != "cpu"
