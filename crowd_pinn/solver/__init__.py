"""The finite-volume forward solver of the model (MUSCL, Rusanov, SSP-RK3, ghost cells from the
boundary kinds) and the desired-direction field around obstacles."""
from crowd_pinn.solver.directions import direction_field, grid_field, walking_distance
from crowd_pinn.solver.finite_volume import (RHO_TINY, FiniteVolumeSolver, Grid, Solution,
                                             refinement_difference, restrict)

__all__ = ["FiniteVolumeSolver", "Grid", "RHO_TINY", "Solution", "direction_field", "grid_field",
           "refinement_difference", "restrict", "walking_distance"]
