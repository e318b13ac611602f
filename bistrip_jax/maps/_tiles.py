"""Long scans tile by tile, with resume.

The flattened grid is cut into tiles of a fixed number of points (the last one padded),
so one compiled kernel serves every tile.  Each finished tile is handed at once to a
`store` (the CLI passes one that writes an NPZ per tile); a rerun with the same settings
gets the finished tiles back from the store and computes only the rest.  The settings
are summarised by :func:`fingerprint` (a SHA-256 of the settings and grid arrays): a
store must only return a tile saved under the same fingerprint, so changed settings
never reuse old tiles.

This module touches no file: the store protocol is

- ``store.load(fingerprint, index) -> dict | None`` (the arrays of a finished tile), and
- ``store.save(fingerprint, index, arrays: dict, meta: dict)``.
"""

import hashlib
import json

import jax
import numpy as np

from ._sharding import make_mesh, padded_size, sharded_vmap


def fingerprint(settings: dict, *arrays) -> str:
    """SHA-256 (hex) of the JSON of `settings` (sorted keys; non-JSON values by `repr`)
    and of the bytes of `arrays`."""
    h = hashlib.sha256(json.dumps(settings, sort_keys=True, default=repr).encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def tile_bounds(num_points: int, tile_size: int):
    """`[(start, stop), ...]` of the tiles."""
    return [(s, min(s + tile_size, num_points)) for s in range(0, num_points, tile_size)]


def _valid_tile(arrays, n, keys):
    if arrays is None or set(arrays) != set(keys):
        return False
    return all(np.shape(arrays[k])[:1] == (n,) for k in keys)


def run_tiles(kernel, inputs, extras, *, tile_size: int, devices=None, store=None,
              key: str | None = None, on_tile=None, serial: bool = False):
    """Evaluate `kernel` on every point, tile by tile (each tile sharded over `devices`).

    **Arguments:**

    - `kernel`, `extras`: as :func:`sharding.sharded_vmap`.
    - `inputs`: tuple of NumPy arrays `(P, ...)`.
    - `tile_size`: points per tile (at most the grid size, rounded up to a multiple of
      the device count).
    - `devices`: default all of `jax.devices()`.
    - `store`, `key`: an optional tile store (module docstring) and the fingerprint the
      tiles are saved under (required with a store).
    - `on_tile(index, num_tiles, loaded: bool)`: called after each tile (progress bars).
    - `serial`: see :func:`sharding.sharded_vmap`.

    **Returns:** `(outputs, info)`: dict of NumPy arrays `(P, ...)`, and
    `{"num_tiles", "computed", "loaded", "tile_size", "num_devices"}`.

    **Raises:** `ValueError` for a non-positive tile size or a store without a key.
    """
    if not (isinstance(tile_size, (int, np.integer)) and tile_size >= 1):
        raise ValueError(f"tile_size must be an integer >= 1, got {tile_size!r}.")
    if store is not None and not key:
        raise ValueError("a tile store needs the settings fingerprint `key`.")
    mesh = make_mesh(devices)
    nd = mesh.devices.size
    P = int(np.shape(inputs[0])[0])
    # a grid smaller than one tile is one (device-rounded) tile: no needless padding
    tile_size = padded_size(min(int(tile_size), P), nd)
    if store is not None:  # the tile boundaries depend on the rounded size: part of the key
        key = fingerprint({"key": key, "tile_size": tile_size})
    bounds = tile_bounds(P, tile_size)
    parts, computed, loaded, used = [], [], [], set()
    keys = None
    for i, (a, b) in enumerate(bounds):
        arrays = store.load(key, i) if store is not None else None
        if keys is not None and not _valid_tile(arrays, b - a, keys):
            arrays = None
        elif keys is None and arrays is not None and not _valid_tile(arrays, b - a, list(arrays)):
            arrays = None
        if arrays is None:
            tile = tuple(np.asarray(x)[a:b] for x in inputs)
            # pad every tile to the full size: one compilation serves all tiles
            idx = np.concatenate([np.arange(b - a), np.zeros(tile_size - (b - a), dtype=int)])
            out, nd_used = sharded_vmap(kernel, tuple(x[idx] for x in tile), extras, mesh,
                                        serial=serial)
            arrays = {k: np.asarray(v)[: b - a] for k, v in out.items()}
            used.add(nd_used)
            if store is not None:
                store.save(key, i, arrays, {"index": i, "start": a, "stop": b,
                                            "num_tiles": len(bounds)})
            computed.append(i)
            was_loaded = False
        else:
            arrays = {k: np.asarray(v) for k, v in arrays.items()}
            loaded.append(i)
            was_loaded = True
        keys = keys or list(arrays)
        parts.append(arrays)
        if on_tile is not None:
            on_tile(i, len(bounds), was_loaded)
    out = {k: np.concatenate([p[k] for p in parts]) for k in keys}
    info = {"num_tiles": len(bounds), "computed": computed, "loaded": loaded,
            "tile_size": tile_size, "num_devices": max(used) if used else nd,
            "devices": [str(d) for d in mesh.devices.ravel()], "store_key": key}
    jax.block_until_ready(out)
    return out, info
