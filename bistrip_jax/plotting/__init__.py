"""Plotting: the only layer that imports matplotlib (``STYLE.md``).

Functions return a :class:`matplotlib.figure.Figure`; saving it is the caller's job (the
CLI saves, a notebook displays).  Without a display and without a backend chosen by the
user (``MPLBACKEND``, ``matplotlib.use``, an rc file), the Agg backend is selected.
Not imported by ``import bistrip_jax``: ``from bistrip_jax.plotting import ...``.
"""

from .. import _lazy

# each module imported at the first use of one of its names
__getattr__, __dir__, __all__ = _lazy.attach(
    __name__,
    submod_attrs={
        "_backend": ["close_figure", "ensure_backend"],
        "_diagram": ["plot_beta_profiles", "plot_diagram", "plot_ring_diagram"],
        "_fold_curve": ["plot_fold_curve", "plot_fold_fit"],
        "_phase_map": ["plot_phase_map"],
        "_pinch": ["plot_pinch_curves", "plot_pinch_fit"],
        "_surfaces": ["plot_solution_3d", "solution_arrays"],
        "_threshold_map": ["plot_numeric_map", "plot_threshold_map", "plot_window_map"],
    },
)
