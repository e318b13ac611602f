"""Plotting: the only layer that imports matplotlib (``STYLE.md``).

Functions return a :class:`matplotlib.figure.Figure`; saving it is the caller's job (the
CLI saves, a notebook displays).  Without a display and without a backend chosen by the
user (``MPLBACKEND``, ``matplotlib.use``, an rc file), the Agg backend is selected.
Not imported by ``import bistrip_jax``: ``from bistrip_jax.plotting import ...``.
"""

from ._backend import close_figure, ensure_backend
from ._diagram import plot_beta_profiles, plot_diagram, plot_ring_diagram
from ._fold_curve import plot_fold_curve, plot_fold_fit
from ._phase_map import plot_phase_map
from ._pinch import plot_pinch_curves, plot_pinch_fit
from ._surfaces import plot_solution_3d, solution_arrays
from ._threshold_map import plot_numeric_map, plot_threshold_map, plot_window_map
