"""Batched maps over `(Kr_bar, beta0)` (layer above `scenes/`): numeric thresholds of the
circle from the exact Jacobian, and the ridge branch's bistability window (threshold to
fold), vmapped over the grid, sharded over all devices, computed tile by tile with
resume through a store the caller passes in.  No file I/O here (``cli/map.py`` owns the
tile store).  See ``docs/maps.md``.
"""

from . import status
from ._numeric import NumericThresholds, numeric_threshold_map, point_thresholds_loop
from .status import RESULTS
from ._sharding import make_mesh, sharded_vmap
from ._tiles import fingerprint, run_tiles
from ._window import WindowSettings, window_map, window_point

__all__ = [
    "NumericThresholds",
    "RESULTS",
    "fingerprint",
    "make_mesh",
    "numeric_threshold_map",
    "point_thresholds_loop",
    "run_tiles",
    "sharded_vmap",
    "status",
    "WindowSettings",
    "window_map",
    "window_point",
]
