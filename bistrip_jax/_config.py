"""Float64 set-up and checks.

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
