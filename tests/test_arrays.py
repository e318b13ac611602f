"""Host values to device arrays without a program (`bistrip_jax._arrays`), and the host
route of the continuation's start arrays."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bistrip_jax  # noqa: F401 - float64
from bistrip_jax._arrays import host_zeros, to_device
from bistrip_jax.continuation._pseudo_arclength import _host_start_arrays, _start_arrays

VALUES = [1, 1.0, True, np.float64(2.5), np.int64(3), np.float32(1.5), [1.0, 2.0], [1, 2], (0.5,),
          np.arange(3.0), np.arange(4), np.zeros((2, 3), np.float32), np.array(2.0), jnp.arange(3.0)]


@pytest.mark.parametrize("dtype", [None, float, jnp.float64, np.int64])
def test_to_device_is_jnp_asarray(dtype):
    """The same dtype, weak type (a Python number stays weakly typed), shape and values as
    `jnp.asarray`, whose result the package's programs are keyed and traced on."""
    for v in VALUES:
        a, b = jnp.asarray(v, dtype), to_device(v, dtype)
        assert isinstance(b, jax.Array), repr(v)
        assert (a.dtype, a.weak_type, a.shape) == (b.dtype, b.weak_type, b.shape), (repr(v), dtype)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_to_device_owns_its_buffer_and_leaves_sequences_of_device_values_to_jnp():
    """A later change of the caller's array does not show in the device array (on CPU,
    `jax.device_put` of a NumPy array may share its memory: lengths 16 and 17 did); a list
    holding a JAX value takes `jnp.asarray`'s dtype (float32 here, not NumPy's float64)."""
    for n in (5, 16, 17, 64):
        a = np.arange(float(n))
        b = to_device(a)
        a[:] = -1.0
        np.testing.assert_array_equal(np.asarray(b), np.arange(float(n)))
    mixed = [jnp.float32(1.0), 2.0]
    assert to_device(mixed).dtype == jnp.asarray(mixed).dtype == jnp.float32


def test_to_device_under_a_trace_is_traced():
    @jax.jit
    def f(x):
        y = to_device(x, float)
        assert isinstance(y, jax.core.Tracer)
        return 2 * y

    assert float(f(1.5)) == 3.0


class _Compiles(logging.Handler):
    def __init__(self):
        super().__init__()
        self.names = []

    def emit(self, record):
        if record.getMessage().startswith("Compiling "):
            self.names.append(record.getMessage().split(" with ")[0])


def _programs(fn):
    """The programs that JAX compiles (or looks up) while `fn()` runs."""
    handler, logger = _Compiles(), logging.getLogger("jax")
    logger.addHandler(handler)
    try:
        with jax.log_compiles(True):
            fn()
    finally:
        logger.removeHandler(handler)
    return handler.names


def test_to_device_runs_no_program_where_jnp_asarray_does():
    """A shape not seen before in this process: `jnp.asarray` of a host array runs a
    program of its own (jax 0.10: `stage`), `to_device` and `host_zeros` none (the check
    sees the program it is about)."""
    shape = (7, 3, 5)  # a shape no other test of this process stages
    assert _programs(lambda: to_device(np.ones(shape))) == []
    assert _programs(lambda: to_device(np.ones((5, 3, 7)), float)) == []
    zeros = _programs(lambda: host_zeros(lambda: jnp.zeros((3, 7, 5))))
    assert zeros == []
    assert _programs(lambda: jnp.asarray(np.ones((3, 5, 7)))) != []


def test_host_zeros_has_the_leaves_of_the_function():
    z = host_zeros(lambda: (jnp.zeros((2, 3)), {"a": jnp.ones(4, jnp.int64)}))
    assert isinstance(z[0], np.ndarray) and z[0].shape == (2, 3) and z[0].dtype == np.float64
    assert z[1]["a"].shape == (4,) and z[1]["a"].dtype == np.int64 and not z[1]["a"].any()


@pytest.mark.parametrize("with_tangent", [False, True])
@pytest.mark.parametrize("direction", [1, -1])
def test_host_start_arrays_equal_the_jitted_ones_bit_for_bit(with_tangent, direction):
    """The continuation's start arrays on the host (`continue_branch`) and jitted (the
    fixed-shape driver): the same numbers to the last bit (a concatenation and exact or
    elementwise products)."""
    rng = np.random.default_rng(3)
    n = 11
    u0, p0 = rng.normal(size=n), jnp.asarray(rng.normal())
    bounds = np.array([-2.0, 3.0])
    tangent0 = rng.normal(size=n + 1) if with_tangent else None
    w = jnp.asarray(rng.uniform(0.1, 2.0, size=n + 1)) if with_tangent else None
    host = _host_start_arrays(u0, p0, bounds, direction, tangent0, w)
    jitted = _start_arrays(u0, p0, bounds, direction, tangent0, w)
    for h, j in zip(host, jitted, strict=True):
        assert isinstance(h, np.ndarray) and h.dtype == np.float64
        np.testing.assert_array_equal(h, np.asarray(j))
