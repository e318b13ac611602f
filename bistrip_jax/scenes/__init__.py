"""Scenes: a physical set-up plus the cheapest accurate model for it (``DESIGN.md``).

- :mod:`bistrip_jax.scenes._pinch`: the pinch test of sec. 6.2 (two planar elastica flaps
  joined by the elastic ridge hinge).
- :mod:`bistrip_jax.scenes._ring`: the closed ring of sec. 7 as a continuation problem in
  `beta_n`: the circle's bifurcations, its buckled branches and their folds.
- :mod:`bistrip_jax.scenes._criticality`: the criticality of every circle bifurcation
  (the coefficient `a2` of its reduced bifurcation equation) and where it changes sign.
- :mod:`bistrip_jax.scenes._ring_diagram`: the bifurcation diagram of the ring as one call
  (`ring_diagram`): every branch, its special points and stability, resumable through a store.
- :mod:`bistrip_jax.scenes._phase_map`: the stable-state map of an experiment at one
  `Kr_bar` over `(beta0 or gamma, beta_n)` (`phase_map`): circle, ridge and centerline
  `n = 2`, and where two are stable.
- :mod:`bistrip_jax.scenes._ring_geometry`: the ridge and both flaps of a ring state as
  surfaces in 3-D (for pictures).
"""

from .. import _lazy

# each module imported at the first use of one of its names (the diagram's job neither the
# pinch test's nor the phase map's, ``docs/profile.md``)
__getattr__, __dir__, __all__ = _lazy.attach(
    __name__,
    submod_attrs={
        "_criticality": ["Criticality", "circle_criticality", "default_criticality_shooting",
            "degenerate_point", "mode_amplitude"],
        "_ring_folds": ["FoldArgs", "FoldCurve", "default_fold_shooting", "fold_amplitude", "fold_args",
            "fold_beta_n", "fold_curve", "fold_residual", "fold_system", "solve_fold", "start_fold"],
        "_phase_map": ["FamilyBoundary", "PhaseMap", "centerline_end", "check_phase_map_input",
            "diagram_check", "phase_map", "region_labels"],
        "_pinch": ["PinchShooting", "PinchSolution", "pinch_curve", "pinch_linear_response", "pinch_outputs",
            "pinch_shape", "solve_pinch"],
        "_ring": ["MU_REFINE", "MU_STOP", "BranchPointInfo", "CoveredCircle", "RingArgs", "RingBranch",
            "basin_amplitude", "branch_observables", "circle_bifurcations", "circle_tangent",
            "covered_circle_multiplicity", "default_algorithm", "follow_branch", "identify_mode",
            "ring_problem", "ring_residual", "solution_states"],
        "_ring_diagram": ["DIAGRAM_SOLVERS", "STABILITY_MU_TOL", "DiagramSettings", "DiagramStore",
            "MemoryStore", "RingBranchStability", "RingDiagram", "branch_point_states", "diagram_shootings",
            "resolved_points", "ring_diagram"],
        "_ring_geometry": ["bisecting_frame", "curvature_form", "flap_rulings", "flap_surfaces"],
    },
)
