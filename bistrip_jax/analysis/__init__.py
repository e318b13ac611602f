"""Closed-form analysis of the circular ring: buckling thresholds, any n >= 2 (sec. 5)."""

from ._thresholds import (
    BETA_N_MAX,
    FirstInstability,
    ThresholdTable,
    centerline_threshold,
    is_admissible,
    ridge_threshold,
    threshold_map,
    threshold_table,
)
