"""The finite-volume forward solver of the model (MUSCL, Rusanov, SSP-RK3, ghost cells from the
boundary kinds), its derivatives in P parameter directions at once (tangents.py) and the
desired-direction field around obstacles."""
from crowd_pinn.solver.directions import direction_field, grid_field, walking_distance
from crowd_pinn.solver.finite_volume import (RHO_TINY, FiniteVolumeSolver, Grid, Solution,
                                             refinement_difference, restrict)
from crowd_pinn.solver.tangents import Dual, seeded

__all__ = ["Dual", "FiniteVolumeSolver", "Grid", "RHO_TINY", "Solution", "direction_field", "grid_field",
           "refinement_difference", "restrict", "seeded", "walking_distance"]
