"""What ``import bistrip_jax`` configures, in one place: float64, the persistent
compilation cache, and what the backend allows (:func:`batched_lapack_safe`).

- **float64.** The physics needs it (``DESIGN.md``: the shooting Jacobian spans dozens of
  orders of magnitude), so the import turns on ``jax_enable_x64``.  Entry points call
  :func:`check_x64` rather than assume it, because a user may turn it off afterwards.
- **Compilation cache.** The import calls :func:`setup_compilation_cache`: JAX's
  persistent cache in ``~/.cache/bistrip_jax/jax`` (or the folder ``$BISTRIP_JAX_CACHE``;
  ``BISTRIP_JAX_CACHE=off`` turns it off; a ``jax_compilation_cache_dir`` set before the
  import is kept), plus the exported traced programs of :mod:`bistrip_jax._export_cache`
  and their executables in its ``exported/`` subfolder.  A new process then skips most of the compile
  (measured in ``docs/performance.md``, *First solve in a new process*).
- **Threads** (set in ``bistrip_jax/__init__.py`` before JAX and NumPy start, each only
  when the user has not set it): ``OPENBLAS_NUM_THREADS=1`` and
  ``--xla_cpu_multi_thread_eigen=false`` in ``XLA_FLAGS``.
"""

import os
from pathlib import Path

import jax

from . import _export_cache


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


#: default folder of the persistent compilation cache (override: env ``BISTRIP_JAX_CACHE``)
DEFAULT_CACHE_DIR = Path("~/.cache/bistrip_jax/jax")
#: values of ``BISTRIP_JAX_CACHE`` that turn the persistent cache off
CACHE_OFF = ("", "0", "off", "none", "false", "no")


def cache_dir_from_env(environ=None) -> Path | None:
    """The persistent-cache folder named by the environment.

    **Arguments:** `environ`, a mapping (default `os.environ`).

    **Returns:** ``$BISTRIP_JAX_CACHE`` as a path when set, `None` when it is one of
    :data:`CACHE_OFF` (``off``, ``0``, empty, ...), else ``~/.cache/bistrip_jax/jax``.
    """
    environ = os.environ if environ is None else environ
    value = environ.get("BISTRIP_JAX_CACHE")
    if value is None:
        return DEFAULT_CACHE_DIR.expanduser()
    if value.strip().lower() in CACHE_OFF:
        return None
    return Path(value).expanduser()


def setup_compilation_cache(environ=None) -> str | None:
    """Turn on JAX's persistent compilation cache, so that a new process (a notebook
    kernel, a CLI command) loads the executables that another process compiled.

    Called once by ``import bistrip_jax`` and again by the CLI before a command runs.  A
    folder the user configured (``JAX_COMPILATION_CACHE_DIR`` or
    ``jax.config.update("jax_compilation_cache_dir", ...)`` before the import) is kept;
    otherwise the folder is :func:`cache_dir_from_env`.  Every compilation is cached
    (minimum compile time 0 s, no size threshold): the closed-form kernels compile in well
    under JAX's 1 s default.  The traced programs of the big jitted functions are kept in
    the ``exported/`` subfolder (:mod:`bistrip_jax._export_cache`), so that a new process
    does not trace them again either.

    **Arguments:** `environ`, a mapping (default `os.environ`).

    **Returns:** the cache folder in use, or `None` when ``BISTRIP_JAX_CACHE`` turns it off.
    """
    current = jax.config.jax_compilation_cache_dir
    if current:
        _export_cache.enable(Path(current) / "exported")
        return str(current)
    path = cache_dir_from_env(environ)
    if path is None:
        return None
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    _export_cache.enable(path / "exported")
    return str(path)
