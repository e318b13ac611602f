"""bistrip_jax: a differentiable JAX solver for folded elastic strips.

Built on the rod model of Dias & Audoly, "A non-linear rod model for folded elastic
strips" (equation names below are the paper's ``\\label``s).

Importing the package turns on ``jax_enable_x64``: every solve runs in float64, and entry
points check that it is still on.  It also sets ``OPENBLAS_NUM_THREADS=1`` unless already
set, which takes effect when the package is imported before NumPy/SciPy (the CLI does):
the dense solves and SVDs here are 500-1000 wide, where OpenBLAS threads only compete with
XLA's (measured on 2 cores: SVD of 536 x 537 2.4-2.6x faster, `np.linalg.solve` 9x; a
stability point 3x, ``docs/stability.md``), and ``--xla_cpu_multi_thread_eigen=false`` in
``XLA_FLAGS`` unless that flag is given (a deadlock of batched LAPACK calls under `vmap`,
below).  It turns on JAX's persistent compilation cache in ``~/.cache/bistrip_jax/jax``
(another folder: ``BISTRIP_JAX_CACHE=<folder>``; none: ``BISTRIP_JAX_CACHE=off``; a
``jax_compilation_cache_dir`` set before the import is kept), so that a new process or
notebook kernel loads what another one compiled (``_config.setup_compilation_cache``).
Every setting here is skipped when the user has set it first.
"""

import os
import sys

_blas_threads = os.environ.get("OPENBLAS_NUM_THREADS")
if _blas_threads is None:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
#: True when OpenBLAS runs one thread in this process: the variable was "1" already, or it
#: was unset and is set here before NumPy's first import.  The window map batches its
#: kernel on CPU only then (``maps/window.py``; ``docs/maps.md``, *CPU batching*).
SINGLE_THREAD_BLAS = _blas_threads == "1" or (_blas_threads is None and "numpy" not in sys.modules)

#: XLA's CPU runtime runs a batched LAPACK call (LU, SVD of a `vmap`) on its intra-op Eigen
#: pool and waits in that pool for the pieces: two such calls at once on the 2 threads of a
#: 2-core machine deadlocked (native stacks of a hung test: both pool threads in
#: `jax::ParallelBatchMap`, one in `dgetrf`, one in `dgesdd`, waiting; the process idle).
#: Single-threaded Eigen is the workaround known upstream, set here (the default diagram ran
#: as fast with it and gave the same files bit for bit), but it is not enough: the batched
#: polish hangs with it too (same stacks), so on CPU the package runs such
#: programs one point after the other (`stability.equilibrium._polish_batch`, the window
#: map).  Effective when set before JAX starts its CPU backend; an explicit setting is kept.
if "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

from ._config import check_x64, enable_x64  # noqa: E402
from ._config import setup_compilation_cache as _setup_compilation_cache  # noqa: E402

enable_x64()
_setup_compilation_cache()

from . import model  # noqa: E402
