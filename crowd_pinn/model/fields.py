"""What every term of the model reads: the equilibrium speed v_e(rho) and the :class:`Fields` at a
set of points (state, desired direction, v_e, grad rho, lap v), filled by the PINN from its jet and
by the solver from differences on its grid."""
from __future__ import annotations

import numbers
from dataclasses import dataclass

import torch

RHO_FLOOR = 1e-3  # v_e is evaluated on rho clamped to [RHO_FLOOR, 1]: finite value and gradient


def equilibrium_speed(rho: torch.Tensor, c, v_max: float, rho_jam: float = 1.0) -> torch.Tensor:
    """v_e(rho) = v_max (1 - exp(-c (1/rho - 1/rho_jam))), v_e(0) = v_max, v_e(rho_jam) = 0.

    With the jam density at the scale (rho_jam = 1, the default) this is the model's
    v_max (1 - exp(-c (1 - rho)/rho)); a jam density below the scale is Weidmann's diagram
    v0 (1 - exp(-gamma (1/rho - 1/rho_jam))) in the model's units (c = gamma / rho_max).

    The network may output rho <= 0 or rho >= 1 during training, where the formula blows up
    (rho < 0) or turns negative (rho > 1). rho is clamped into [RHO_FLOOR, 1] first, so v_e stays in
    [0, v_max] with finite gradients everywhere (zero outside the physical range).
    """
    # a calibrated jam density may carry derivatives (solver/tangents.py): torch.minimum takes them
    r = rho.clamp(RHO_FLOOR, rho_jam) if isinstance(rho_jam, numbers.Real) else torch.minimum(rho.clamp_min(RHO_FLOOR), rho_jam)
    return v_max * (1.0 - torch.exp(-c * (1.0 / r - 1.0 / rho_jam)))


@dataclass
class Fields:
    """What an effect may read at a set of points: the state, the desired direction v0, the
    equilibrium speed v_e(rho), grad rho, (for second-order effects) lap v and (for effects of
    the geometry) the distance to the nearest wall. The PINN fills it from its jet and the
    scenario's walls, the solver from central differences and the solid cells of its grid."""

    rho: torch.Tensor
    vx: torch.Tensor
    vy: torch.Tensor
    dx: torch.Tensor  # v0 components
    dy: torch.Tensor
    ve: torch.Tensor
    rho_x: torch.Tensor | None = None
    rho_y: torch.Tensor | None = None
    lap_vx: torch.Tensor | None = None
    lap_vy: torch.Tensor | None = None
    v_max: float = 1.0
    wall_distance: torch.Tensor | None = None  # to the nearest wall or obstacle, m (effects that need it)
    # (A_x, A_y) = (v(t0).v0 - v_e(rho(t0))) v0: the start state's departure from the diagram along
    # the walking direction at each point (effects that need "start_anomaly"); the solver takes it
    # from the state it starts from
    start_anomaly: tuple | None = None


__all__ = ["RHO_FLOOR", "Fields", "equilibrium_speed"]
