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

from ._config import check_x64, enable_x64  # noqa: E402
from ._config import cache_dir_from_env as cache_dir_from_env  # noqa: E402
from ._config import setup_compilation_cache as setup_compilation_cache  # noqa: E402

enable_x64()
setup_compilation_cache()

from . import model  # noqa: E402

# -- the public API: every layer's public names, flat (``docs/api.md``) -------------------
# ``from bistrip_jax import solve_ring``; each name is also its layer's
# (``bistrip_jax.solvers.solve_ring``).  ``bistrip_jax.plotting`` (matplotlib) and
# ``bistrip_jax.cli`` are not imported here.

# the layers, as modules
from . import (  # noqa: E402
    analysis as analysis,
    base_state as base_state,
    continuation as continuation,
    fitting as fitting,
    maps as maps,
    model as model,
    scenes as scenes,
    solvers as solvers,
    stability as stability,
)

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

# model: strains, constitutive laws, the ridge hinge (sec. 2-3)
from .model import (  # noqa: E402
    AbstractRidgeLaw as AbstractRidgeLaw,
    AveragedModuli as AveragedModuli,
    BistripStress as BistripStress,
    LinearRidge as LinearRidge,
    M_II_nearly_circular as M_II_nearly_circular,
    M_III_nearly_circular as M_III_nearly_circular,
    averaged_moduli as averaged_moduli,
    constitutive_law as constitutive_law,
    developability_multiplier as developability_multiplier,
    flap_frame as flap_frame,
    flap_strains as flap_strains,
    gauss_constraint as gauss_constraint,
    geodesic_constraint as geodesic_constraint,
    lambda_plus_nearly_circular as lambda_plus_nearly_circular,
    linear_ridge_moment as linear_ridge_moment,
    omega_II_from_beta as omega_II_from_beta,
    plate_energy_density as plate_energy_density,
    sadowsky_energy_density as sadowsky_energy_density,
    sigma as sigma,
    strip_moments as strip_moments,
)

# base_state: the circular ring, its parameters and prestress (sec. 4)
from .base_state import (  # noqa: E402
    RING_LENGTH as RING_LENGTH,
    RingParameters as RingParameters,
    beta0_from_gamma as beta0_from_gamma,
    circular_state as circular_state,
    curvature_class as curvature_class,
    gamma_from_beta0 as gamma_from_beta0,
    is_overcurved as is_overcurved,
    kappa_g_of as kappa_g_of,
    lambda_plus_circular as lambda_plus_circular,
    prestress_moment as prestress_moment,
    r0_from_gamma as r0_from_gamma,
    ridge_moment_circular as ridge_moment_circular,
    transition_beta_n as transition_beta_n,
)

# analysis: closed-form buckling thresholds (sec. 5)
from .analysis import (  # noqa: E402
    BETA_N_MAX as BETA_N_MAX,
    FirstInstability as FirstInstability,
    ThresholdTable as ThresholdTable,
    centerline_threshold as centerline_threshold,
    is_admissible as is_admissible,
    ridge_threshold as ridge_threshold,
    threshold_map as threshold_map,
    threshold_table as threshold_table,
)

# solvers: the 17-dim ODE, multiple shooting, Newton (sec. 7)
from .solvers import (  # noqa: E402
    RESULTS as RESULTS,
    BlockShooting as BlockShooting,
    circle_singular_point as circle_singular_point,
    NewtonOptions as NewtonOptions,
    RingSolution as RingSolution,
    MeshAdaptation as MeshAdaptation,
    Shooting as Shooting,
    ShootingUnknowns as ShootingUnknowns,
    circle_guess as circle_guess,
    default_num_segments as default_num_segments,
    dense_states as dense_states,
    energy_density as energy_density,
    indicators as indicators,
    mode_guess as mode_guess,
    phi as phi,
    phi_unchecked as phi_unchecked,
    shooting_jacobian as shooting_jacobian,
    shooting_residual as shooting_residual,
    solution_derivatives as solution_derivatives,
    solve_ring as solve_ring,
    total_energy as total_energy,
)

# continuation: pseudo-arclength on a residual F(u, p), folds, branch points (physics-free)
from .continuation import (  # noqa: E402
    AbstractCorrector as AbstractCorrector,
    BlockJacobian as BlockJacobian,
    Branch as Branch,
    Broyden as Broyden,
    BroydenCorrector as BroydenCorrector,
    ChordCorrector as ChordCorrector,
    ContinuationProblem as ContinuationProblem,
    Correction as Correction,
    DenseJacobian as DenseJacobian,
    Detection as Detection,
    FoldPoint as FoldPoint,
    NewtonCorrector as NewtonCorrector,
    NewtonSettings as NewtonSettings,
    PseudoArclength as PseudoArclength,
    SpecialPoint as SpecialPoint,
    StepControl as StepControl,
    continue_branch as continue_branch,
    continue_branch_fixed as continue_branch_fixed,
    count_sign_changes as count_sign_changes,
    find_special_points as find_special_points,
    first_fold as first_fold,
    fold_mask as fold_mask,
    jacobian_at as jacobian_at,
    locate_fold as locate_fold,
    switch_branch as switch_branch,
)

# stability: the circle's modes from the exact Jacobian; the discrete energy's second
# variation at equilibria
from .stability import (  # noqa: E402
    BranchStability as BranchStability,
    EnergyGrid as EnergyGrid,
    PointStability as PointStability,
    SecondVariation as SecondVariation,
    branch_points_stability as branch_points_stability,
    branch_stability as branch_stability,
    circle_spectrum as circle_spectrum,
    circle_stable_interval as circle_stable_interval,
    circle_unknowns as circle_unknowns,
    closure as closure,
    corotating_jacobian as corotating_jacobian,
    corotating_jacobians as corotating_jacobians,
    discrete_energy as discrete_energy,
    discrete_ridge_branch as discrete_ridge_branch,
    kkt_residual as kkt_residual,
    mode_family as mode_family,
    mode_test_function as mode_test_function,
    numeric_threshold as numeric_threshold,
    numeric_thresholds as numeric_thresholds,
    point_stability as point_stability,
    sample_state as sample_state,
    second_variation as second_variation,
)

# scenes: the pinch test (sec. 6.2), the ring's branches (sec. 7), ring geometry in 3-D
from .scenes import (  # noqa: E402
    MU_REFINE as MU_REFINE,
    MU_STOP as MU_STOP,
    STABILITY_MU_TOL as STABILITY_MU_TOL,
    DIAGRAM_SOLVERS as DIAGRAM_SOLVERS,
    FoldArgs as FoldArgs,
    FoldCurve as FoldCurve,
    default_fold_shooting as default_fold_shooting,
    fold_amplitude as fold_amplitude,
    fold_args as fold_args,
    fold_beta_n as fold_beta_n,
    fold_curve as fold_curve,
    fold_residual as fold_residual,
    fold_system as fold_system,
    solve_fold as solve_fold,
    start_fold as start_fold,
    FamilyBoundary as FamilyBoundary,
    PhaseMap as PhaseMap,
    check_phase_map_input as check_phase_map_input,
    centerline_end as centerline_end,
    diagram_check as diagram_check,
    phase_map as phase_map,
    region_labels as region_labels,
    BranchPointInfo as BranchPointInfo,
    CoveredCircle as CoveredCircle,
    Criticality as Criticality,
    DiagramSettings as DiagramSettings,
    DiagramStore as DiagramStore,
    MemoryStore as MemoryStore,
    PinchShooting as PinchShooting,
    PinchSolution as PinchSolution,
    RingArgs as RingArgs,
    RingBranch as RingBranch,
    RingBranchStability as RingBranchStability,
    RingDiagram as RingDiagram,
    bisecting_frame as bisecting_frame,
    branch_observables as branch_observables,
    branch_point_states as branch_point_states,
    circle_bifurcations as circle_bifurcations,
    circle_criticality as circle_criticality,
    basin_amplitude as basin_amplitude,
    circle_tangent as circle_tangent,
    covered_circle_multiplicity as covered_circle_multiplicity,
    diagram_shootings as diagram_shootings,
    curvature_form as curvature_form,
    default_algorithm as default_algorithm,
    default_criticality_shooting as default_criticality_shooting,
    degenerate_point as degenerate_point,
    flap_rulings as flap_rulings,
    flap_surfaces as flap_surfaces,
    follow_branch as follow_branch,
    identify_mode as identify_mode,
    mode_amplitude as mode_amplitude,
    pinch_curve as pinch_curve,
    pinch_linear_response as pinch_linear_response,
    pinch_outputs as pinch_outputs,
    resolved_points as resolved_points,
    pinch_shape as pinch_shape,
    ring_diagram as ring_diagram,
    ring_problem as ring_problem,
    ring_residual as ring_residual,
    solution_states as solution_states,
    solve_pinch as solve_pinch,
)

# fitting: Kr_hat from the pinch test, Kr_bar from ring onsets, the ridge branch and its folds
from .fitting import (  # noqa: E402
    BranchFit as BranchFit,
    FoldFit as FoldFit,
    OnsetFit as OnsetFit,
    PinchFit as PinchFit,
    fit_branch as fit_branch,
    fit_folds as fit_folds,
    fit_onset as fit_onset,
    fit_pinch as fit_pinch,
    fold_fit_curve as fold_fit_curve,
    fold_points as fold_points,
    kr_bar_from_kr_hat as kr_bar_from_kr_hat,
    onset_fit_objective as onset_fit_objective,
    onset_test_function as onset_test_function,
    onset_threshold as onset_threshold,
    pinch_fit_objective as pinch_fit_objective,
    ridge_branch_points as ridge_branch_points,
    ridge_onset as ridge_onset,
)

# maps: batched over (Kr_bar, beta0), tile by tile; map_status: the status codes of points
from .maps import (  # noqa: E402
    FoldWindowSettings as FoldWindowSettings,
    NumericThresholds as NumericThresholds,
    WindowSettings as WindowSettings,
    fingerprint as fingerprint,
    fold_sweep as fold_sweep,
    fold_window_map as fold_window_map,
    make_mesh as make_mesh,
    numeric_threshold_map as numeric_threshold_map,
    point_thresholds_loop as point_thresholds_loop,
    run_tiles as run_tiles,
    sharded_vmap as sharded_vmap,
    status as map_status,
    window_map as window_map,
    window_point as window_point,
)

from types import ModuleType as _ModuleType  # noqa: E402

#: every public name bound here: the re-exports above, the layers, the float64 set-up
#: (modules from outside the package, such as ``os``, excluded)
__all__ = sorted(_name for _name, _value in globals().items() if not _name.startswith("_")
                 and not (isinstance(_value, _ModuleType) and not _value.__name__.startswith(__name__ + ".")))
