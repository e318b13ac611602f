"""bistrip_jax: a differentiable JAX solver for folded elastic strips.

Built on the rod model of Dias & Audoly, "A non-linear rod model for folded elastic
strips" (equation names below are the paper's ``\\label``s).

Importing the package turns on ``jax_enable_x64``: every solve runs in float64, and entry
points check that it is still on.  It also sets ``OPENBLAS_NUM_THREADS=1`` unless already
set, which takes effect when the package is imported before NumPy/SciPy (the CLI does):
the dense solves and SVDs here are 500-1000 wide, where OpenBLAS threads only compete with
XLA's (measured on 2 cores: SVD of 536 x 537 2.4-2.6x faster, `np.linalg.solve` 9x; a
stability point 3x, ``docs/stability.md``), and ``--xla_cpu_multi_thread_eigen=false`` in
``XLA_FLAGS`` unless that flag is given (a deadlock of batched LAPACK calls under `vmap`,
below).  It turns on JAX's persistent compilation cache in ``~/.cache/bistrip_jax/jax``
(another folder: ``BISTRIP_JAX_CACHE=<folder>``; none: ``BISTRIP_JAX_CACHE=off``; a
``jax_compilation_cache_dir`` set before the import is kept), so that a new process or
notebook kernel loads what another one compiled (``_config.setup_compilation_cache``).
Every setting here is skipped when the user has set it first.
"""

import os
import sys

_blas_threads = os.environ.get("OPENBLAS_NUM_THREADS")
if _blas_threads is None:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
#: True when OpenBLAS runs one thread in this process: the variable was "1" already, or it
#: was unset and is set here before NumPy's first import.  The window map batches its
#: kernel on CPU only then (``maps/_window.py``; ``docs/maps.md``, *CPU batching*).
SINGLE_THREAD_BLAS = _blas_threads == "1" or (_blas_threads is None and "numpy" not in sys.modules)

#: XLA's CPU runtime runs a batched LAPACK call (LU, SVD of a `vmap`) on its intra-op Eigen
#: pool and waits in that pool for the pieces: two such calls at once on the 2 threads of a
#: 2-core machine deadlocked (native stacks of a hung test: both pool threads in
#: `jax::ParallelBatchMap`, one in `dgetrf`, one in `dgesdd`, waiting; the process idle).
#: Single-threaded Eigen is the workaround known upstream, set here (the default diagram ran
#: as fast with it and gave the same files bit for bit), but it is not enough: the batched
#: polish hangs with it too (same stacks), so on CPU the package runs such
#: programs one point after the other (`stability.equilibrium._polish_batch`, the window
#: map).  Effective when set before JAX starts its CPU backend; an explicit setting is kept.
if "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

from types import ModuleType as _ModuleType  # noqa: E402


from . import _lazy  # noqa: E402
from ._config import check_x64, enable_x64  # noqa: E402
from ._config import cache_dir_from_env as cache_dir_from_env  # noqa: E402
from ._config import setup_compilation_cache as setup_compilation_cache  # noqa: E402

enable_x64()
setup_compilation_cache()

# input checks: the library's ValueError for out-of-range parameters
from ._validation import (  # noqa: E402
    check_beta0 as check_beta0,
    check_beta_n as check_beta_n,
    check_finite as check_finite,
    check_gamma as check_gamma,
    check_Kr_bar as check_Kr_bar,
    check_n as check_n,
    check_positive as check_positive,
)

# -- the public API: every layer's public names, flat (``docs/api.md``) -------------------
# ``from bistrip_jax import solve_ring``; each name is also its layer's
# (``bistrip_jax.solvers.solve_ring``).  The layers and their names are imported at their
# first use (`lazy_loader`, SPEC 1 of the Scientific Python community, under one lock for
# threads: `_lazy.py`): a job imports only the layers it uses (``bistrip diagram`` neither
# the fits nor the maps, ``docs/profile.md``).
# ``bistrip_jax.plotting`` (matplotlib) and ``bistrip_jax.cli`` are not listed here.
_LAYERS = ("model", "base_state", "analysis", "solvers", "continuation", "stability", "scenes", "fitting", "maps")
_EXPORTS = {
    # model: strains, constitutive laws, the ridge hinge (sec. 2-3)
    "model": ["AbstractRidgeLaw", "AveragedModuli", "BistripStress", "LinearRidge", "M_II_nearly_circular",
        "M_III_nearly_circular", "averaged_moduli", "constitutive_law", "developability_multiplier",
        "flap_frame", "flap_strains", "gauss_constraint", "geodesic_constraint",
        "lambda_plus_nearly_circular", "linear_ridge_moment", "omega_II_from_beta", "plate_energy_density",
        "sadowsky_energy_density", "sigma", "strip_moments"],
    # base_state: the circular ring, its parameters and prestress (sec. 4)
    "base_state": ["RING_LENGTH", "RingParameters", "beta0_from_gamma", "circular_state", "curvature_class",
        "gamma_from_beta0", "is_overcurved", "kappa_g_of", "lambda_plus_circular", "prestress_moment",
        "r0_from_gamma", "ridge_moment_circular", "transition_beta_n"],
    # analysis: closed-form buckling thresholds (sec. 5)
    "analysis": ["BETA_N_MAX", "FirstInstability", "ThresholdTable", "centerline_threshold", "is_admissible",
        "ridge_threshold", "threshold_map", "threshold_table"],
    # solvers: the 17-dim ODE, multiple shooting, Newton (sec. 7)
    "solvers": ["RESULTS", "BlockShooting", "circle_singular_point", "NewtonOptions", "RingSolution",
        "MeshAdaptation", "Shooting", "ShootingUnknowns", "circle_guess", "default_num_segments",
        "dense_states", "energy_density", "indicators", "mode_guess", "phi", "phi_unchecked",
        "shooting_jacobian", "shooting_residual", "solution_derivatives", "solve_ring", "total_energy"],
    # continuation: pseudo-arclength on a residual F(u, p), folds, branch points (physics-free)
    "continuation": ["AbstractCorrector", "BlockJacobian", "Branch", "Broyden", "BroydenCorrector",
        "ChordCorrector", "ContinuationProblem", "Correction", "DenseJacobian", "Detection", "FoldPoint",
        "NewtonCorrector", "NewtonSettings", "PseudoArclength", "SpecialPoint", "StepControl",
        "continue_branch", "continue_branch_fixed", "count_sign_changes", "find_special_points",
        "first_fold", "fold_mask", "jacobian_at", "locate_fold", "switch_branch"],
    # stability: the circle's modes from the exact Jacobian; the discrete energy's second
    # variation at equilibria
    "stability": ["BranchStability", "EnergyGrid", "PointStability", "SecondVariation",
        "branch_points_stability", "branch_stability", "circle_spectrum", "circle_stable_interval",
        "circle_unknowns", "closure", "corotating_jacobian", "corotating_jacobians", "discrete_energy",
        "discrete_ridge_branch", "kkt_residual", "mode_family", "mode_test_function", "numeric_threshold",
        "numeric_thresholds", "point_stability", "sample_state", "second_variation"],
    # scenes: the pinch test (sec. 6.2), the ring's branches (sec. 7), ring geometry in 3-D
    "scenes": ["MU_REFINE", "MU_STOP", "STABILITY_MU_TOL", "DIAGRAM_SOLVERS", "FoldArgs", "FoldCurve",
        "default_fold_shooting", "fold_amplitude", "fold_args", "fold_beta_n", "fold_curve", "fold_residual",
        "fold_system", "solve_fold", "start_fold", "FamilyBoundary", "PhaseMap", "check_phase_map_input",
        "centerline_end", "diagram_check", "phase_map", "region_labels", "BranchPointInfo", "CoveredCircle",
        "Criticality", "DiagramSettings", "DiagramStore", "MemoryStore", "PinchShooting", "PinchSolution",
        "RingArgs", "RingBranch", "RingBranchStability", "RingDiagram", "bisecting_frame",
        "branch_observables", "branch_point_states", "circle_bifurcations", "circle_criticality",
        "basin_amplitude", "circle_tangent", "covered_circle_multiplicity", "diagram_shootings",
        "curvature_form", "default_algorithm", "default_criticality_shooting", "degenerate_point",
        "flap_rulings", "flap_surfaces", "follow_branch", "identify_mode", "mode_amplitude", "pinch_curve",
        "pinch_linear_response", "pinch_outputs", "resolved_points", "pinch_shape", "ring_diagram",
        "ring_problem", "ring_residual", "solution_states", "solve_pinch"],
    # fitting: Kr_hat from the pinch test, Kr_bar from ring onsets, the ridge branch and its folds
    "fitting": ["BranchFit", "FoldFit", "OnsetFit", "PinchFit", "fit_branch", "fit_folds", "fit_onset",
        "fit_pinch", "fold_fit_curve", "fold_points", "kr_bar_from_kr_hat", "onset_fit_objective",
        "onset_test_function", "onset_threshold", "pinch_fit_objective", "ridge_branch_points",
        "ridge_onset"],
    # maps: batched over (Kr_bar, beta0), tile by tile; map_status: the status codes of points
    "maps": ["FoldWindowSettings", "NumericThresholds", "WindowSettings", "fingerprint", "fold_sweep",
        "fold_window_map", "make_mesh", "numeric_threshold_map", "point_thresholds_loop", "run_tiles",
        "sharded_vmap", "window_map", "window_point"],
}

_layer_attribute, _, _lazy_names = _lazy.attach(__name__, submodules=_LAYERS, submod_attrs=_EXPORTS)


def __getattr__(name):
    """`map_status` (`maps.status`, the status codes of a map's points), else the lazy
    attribute of :data:`_EXPORTS`."""
    if name == "map_status":
        status = _layer_attribute("maps").status  # the layer's import under the lock
        globals()[name] = status
        return status
    return _layer_attribute(name)


#: every public name: the layers, their re-exports (:data:`_EXPORTS`), the checks and the
#: float64 set-up above
__all__ = sorted({*_lazy_names, "map_status",
                  *(_name for _name, _value in globals().items() if not _name.startswith("_") and not (
                      isinstance(_value, _ModuleType) and not _value.__name__.startswith(__name__ + ".")))})


def __dir__():
    return sorted({*globals(), *__all__})
