"""The package's lazy imports (`lazy_loader.attach`), safe for threads.

Two threads that first touch names of two layers at once would each hold one module's
import lock while waiting for the other's (`_DeadlockError`: 3 of 50 processes with eight
threads touching `bistrip_jax.__all__` at once, Python 3.11). Every lazy import of the
package takes one re-entrant lock, so they run one after the other; an import that runs
inside another (a layer importing the layers above it) takes it again on the same thread.
"""

import threading

import lazy_loader

_LOCK = threading.RLock()


def attach(package_name: str, submodules=None, submod_attrs=None):
    """`lazy_loader.attach(package_name, submodules, submod_attrs)`, its `__getattr__`
    under the package's lock of lazy imports.

    **Returns:** `(__getattr__, __dir__, __all__)`."""
    getattr_, dir_, all_ = lazy_loader.attach(package_name, submodules=submodules, submod_attrs=submod_attrs)

    def __getattr__(name):
        with _LOCK:
            return getattr_(name)

    return __getattr__, dir_, all_
