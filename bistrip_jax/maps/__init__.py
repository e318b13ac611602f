"""Batched maps over `(Kr_bar, beta0)` (layer above `scenes/`): numeric thresholds of the
circle from the exact Jacobian, and the ridge branch's bistability window (threshold to
fold), either by one branch continuation per point, vmapped over the grid and sharded over
all devices, or from fold curves continued along the grid's rows; tile by tile (row by
row) with resume through a store the caller passes in.  No file I/O here (``cli/map.py`` owns the
tile store).  See ``docs/maps.md``.
"""

from . import status
from ._numeric import NumericThresholds, numeric_threshold_map, point_thresholds_loop
from .status import RESULTS
from ._sharding import make_mesh, sharded_vmap
from ._tiles import fingerprint, run_tiles
from ._window import WindowSettings, window_map, window_point
from ._fold_window import FoldWindowSettings, fold_sweep, fold_window_map

__all__ = [
    "FoldWindowSettings",
    "fold_sweep",
    "fold_window_map",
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
