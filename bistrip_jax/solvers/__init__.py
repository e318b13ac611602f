"""Non-linear solver: the 17-dim ODE (sec. 7), multiple shooting, Newton."""

from ._block_linear import BlockShooting, circle_singular_point
from ._results import RESULTS
from ._rhs import phi, phi_unchecked
from .shooting import Shooting, ShootingUnknowns, default_num_segments, shooting_jacobian, shooting_residual
from ._mesh import MeshAdaptation
from ._solve import (
    NewtonOptions,
    RingSolution,
    circle_guess,
    mode_guess,
    solution_derivatives,
    solve_ring,
)
from ._postprocess import dense_states, energy_density, indicators, total_energy
