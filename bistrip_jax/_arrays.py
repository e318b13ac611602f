"""Host values as device arrays by a transfer, not by a program.

Outside a trace, `jnp.asarray` of a NumPy array or a Python number runs a small program of
its own (jax 0.10: `stage`, or `convert_element_type` for a new dtype) for each new shape
and dtype, and so do eager `jnp.zeros` (`broadcast_in_dim`) and the like: each is lowered
and looked up in the persistent cache at its first call in a process, 10-50 ms
(``docs/profile.md``, lever 27). `jax.device_put` of a NumPy array or a Python number runs
none.
"""

import jax
import jax.numpy as jnp
import numpy as np


def to_device(x, dtype=None) -> jax.Array:
    """`jnp.asarray(x, dtype)` with no program for a host value: the same dtype, weak type,
    shape and values (a Python number stays weakly typed, as `jnp.asarray` makes it), in a
    buffer of its own (`jax.device_put` of a NumPy array may share its memory on CPU, so a
    later change of the caller's array would show); a device array, a tracer or a sequence
    holding one goes to `jnp.asarray` itself."""
    if isinstance(x, jax.Array) or (isinstance(x, (list, tuple))
                                    and any(isinstance(v, jax.Array) for v in jax.tree.leaves(x))):
        return jnp.asarray(x, dtype)
    if dtype is None and isinstance(x, (bool, int, float, complex)) and not isinstance(x, np.generic):
        return jax.device_put(x)
    return jax.device_put(np.array(x, dtype, copy=True))


def host_zeros(fn):
    """Zeros of the shapes and dtypes of the array leaves of `fn()` (traced abstractly, not
    run), as NumPy arrays: an argument for an exported program, which transfers it."""
    return jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), jax.eval_shape(fn))
