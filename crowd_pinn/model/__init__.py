"""The crowd model, written once: the equations (physics), the library of extra terms (effects),
what a side of the domain does (boundaries) and the obstacles (domain). The PINN and the solver
both read it; it reads nothing of theirs."""
from crowd_pinn.model.boundaries import (BOUNDARY_KINDS, SIDES, BoundaryKind, BoundarySeries, boundary_residual, get_boundary,
                                         register_boundary, side_axis)
from crowd_pinn.model.domain import inside_boxes, wall_distance, wall_distance_function
from crowd_pinn.model.effects import EFFECTS, Effect, get_effect, register_effect, simulation_only
from crowd_pinn.model.fields import RHO_FLOOR, Fields, equilibrium_speed
from crowd_pinn.model.physics import BASE_PARAMETERS, CrowdModel

__all__ = ["BASE_PARAMETERS", "BOUNDARY_KINDS", "EFFECTS", "RHO_FLOOR", "SIDES", "BoundaryKind", "BoundarySeries", "CrowdModel",
           "Effect", "Fields", "boundary_residual", "equilibrium_speed", "get_boundary", "get_effect", "inside_boxes",
           "register_boundary", "register_effect", "side_axis", "simulation_only", "wall_distance", "wall_distance_function"]
