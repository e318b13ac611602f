"""Sharding a batched map over every device: the flattened grid is split over a 1-D
`jax.sharding.Mesh` (axis ``"points"``), padded to a multiple of the device count; XLA's
SPMD partitioner splits the batch axis of the vmapped kernel over the devices (inputs
and outputs carry a `NamedSharding` over the mesh), and the padding is dropped (masked)
before anything is returned.

With one device this is a plain `jit(vmap(kernel))`.  On CPU, several devices are made
by ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` set before JAX is imported.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "points"


def make_mesh(devices=None) -> Mesh:
    """A 1-D mesh over `devices` (default: all of `jax.devices()`)."""
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device, got an empty list.")
    return Mesh(np.array(devices), (AXIS,))


def padded_size(num_points: int, num_devices: int) -> int:
    """`num_points` rounded up to a multiple of `num_devices`."""
    return -(-int(num_points) // int(num_devices)) * int(num_devices)


def pad_points(inputs, size: int):
    """Pad each `(P, ...)` array of `inputs` to `size` rows by repeating row 0 (a valid
    point, so the padding computes finite, harmless values), and the mask `(size,)` of
    real rows."""
    P = int(np.shape(inputs[0])[0])
    if P == 0:
        raise ValueError("a map needs at least one grid point, got 0.")
    idx = np.concatenate([np.arange(P), np.zeros(size - P, dtype=int)])
    return tuple(np.asarray(a)[idx] for a in inputs), np.arange(size) < P


@eqx.filter_jit
def _sharded_call(kernel, mesh, inputs, extras):
    # GSPMD: one global vmapped program, inputs and outputs constrained to be split along
    # the points axis, so XLA partitions the batch over the devices.  (`jax.shard_map`
    # is not used: inside it, lineax's structure checks see the manual-axis type of the
    # values and reject the Newton solves of the continuation.)
    sharding = NamedSharding(mesh, PartitionSpec(AXIS))
    inputs = jax.lax.with_sharding_constraint(inputs, sharding)
    out = jax.vmap(lambda *a: kernel(*a, extras))(*inputs)
    return jax.lax.with_sharding_constraint(out, sharding)


@eqx.filter_jit
def _sharded_serial_call(kernel, mesh, inputs, extras):
    # inputs (D, P/D, ...): vmap over the device axis (sharded), lax.map over each
    # device's own points (a batch of one per device)
    sharding = NamedSharding(mesh, PartitionSpec(AXIS))
    inputs = jax.lax.with_sharding_constraint(inputs, sharding)
    local = lambda xs: jax.lax.map(lambda a: kernel(*a, extras), xs)  # noqa: E731
    out = jax.vmap(local)(inputs)
    return jax.lax.with_sharding_constraint(out, sharding)


def sharded_vmap(kernel, inputs, extras, mesh: Mesh | None = None, serial: bool = False):
    """`vmap(kernel)` over the leading axis of `inputs`, sharded over `mesh`.

    **Arguments:**

    - `kernel(*point_inputs, extras) -> PyTree` for ONE point (pure JAX).
    - `inputs`: tuple of arrays `(P, ...)`, one row per point.
    - `extras`: PyTree shared by all points (arrays are replicated; other leaves are
      static and recompile when changed).
    - `mesh`: from :func:`make_mesh` (default: all devices).
    - `serial`: vmap over the devices only and `lax.map` over each device's points
      (one point at a time per device).  Used by the window map on CPU, where the
      fully batched continuation kernel deadlocked XLA:CPU (``docs/maps.md``).

    **Returns:** `(outputs, num_devices)`: NumPy PyTree with leading size `P` (padding
    dropped) and the number of devices the call ran on (read off the output sharding).
    """
    mesh = make_mesh() if mesh is None else mesh
    nd = mesh.devices.size
    P = int(np.shape(inputs[0])[0])
    padded, mask = pad_points(inputs, padded_size(P, nd))
    sharding = NamedSharding(mesh, PartitionSpec(AXIS))
    if serial:
        shaped = tuple(np.reshape(a, (nd, -1) + np.shape(a)[1:]) for a in padded)
        x = tuple(jax.device_put(jnp.asarray(a), sharding) for a in shaped)
        out = _sharded_serial_call(kernel, mesh, x, extras)
        leaves = jax.tree_util.tree_leaves(out)
        used = len(leaves[0].sharding.device_set) if leaves else nd
        out = jax.tree_util.tree_map(
            lambda a: np.reshape(np.asarray(a), (-1,) + np.shape(a)[2:])[mask], out)
        return out, used
    x = tuple(jax.device_put(jnp.asarray(a), sharding) for a in padded)
    out = _sharded_call(kernel, mesh, x, extras)
    leaves = jax.tree_util.tree_leaves(out)
    used = len(leaves[0].sharding.device_set) if leaves else nd
    out = jax.tree_util.tree_map(lambda a: np.asarray(a)[mask], out)
    return out, used
