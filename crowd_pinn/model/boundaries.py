"""Boundary kinds: what a side of the domain does, once for the PINN and once for the solver.

Each kind is one registry entry (``BOUNDARY_KINDS``) holding both of its operators:

    residual(axis, u, du) -> (N, k)   the PINN's boundary residual on a side normal to ``axis``
                                      (0: x, 1: y) from values u (N, 3) and the jet du (N, 3, 3)
    ghost(inward, normal) -> (3, 2, L) the solver's two ghost layers, ordered outward from the
                                      side, from the two real layers next to it, ordered inward
                                      (``inward[:, 0]`` touches the side); ``normal`` is the index
                                      (1: vx, 2: vy) of the velocity component normal to the side

wall (reflecting, zero normal flux): v_n = 0, mirrored ghost cells with v_n negated. rho and the
    tangential velocity keep whatever gradient the flow gives them.
open (transmissive): d_n (rho, vx, vy) = 0, the continuum limit of zero-gradient ghost cells.

A new kind is one ``register_boundary(BoundaryKind(...))`` call plus its test; the scenario
reader, the PINN problem and the solver take every registered kind.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from crowd_pinn.core.registry import Registry

__all__ = ["BOUNDARY_KINDS", "SIDES", "BoundaryKind", "boundary_residual", "get_boundary", "register_boundary",
           "side_axis"]

SIDES = ("x_min", "x_max", "y_min", "y_max")
BOUNDARY_KINDS = Registry("boundary kind")


@dataclass(frozen=True)
class BoundaryKind:
    name: str
    residual: Callable
    ghost: Callable
    uses_derivatives: bool  # False: the residual reads values only (the PINN skips the tangent pass)
    doc: str = ""


def register_boundary(kind: BoundaryKind) -> BoundaryKind:
    return BOUNDARY_KINDS.register(kind.name)(kind)


def get_boundary(name: str) -> BoundaryKind:
    """The registered kind ``name``; an unknown name fails with the valid ones (ConfigError)."""
    return BOUNDARY_KINDS.get(name)


def side_axis(side: str) -> int:
    """0 for the sides x_min / x_max (normal along x), 1 for y_min / y_max."""
    return 0 if side.startswith("x") else 1


def boundary_residual(kind: str, axis: int, u: torch.Tensor, du: torch.Tensor | None) -> torch.Tensor:
    """Residual of boundary kind ``kind`` on a side normal to ``axis``: (N, k)."""
    return get_boundary(kind).residual(axis, u, du)


def _wall_ghost(inward: torch.Tensor, normal: int) -> torch.Tensor:
    flip = torch.ones(3, dtype=inward.dtype, device=inward.device)
    flip[normal] = -1.0
    return inward * flip.view(3, *([1] * (inward.dim() - 1)))


def _open_ghost(inward: torch.Tensor, normal: int) -> torch.Tensor:
    return inward[:, :1].expand_as(inward)


register_boundary(BoundaryKind("wall", lambda axis, u, du: u[:, 1 + axis: 2 + axis], _wall_ghost, False,
                               "reflecting: v_n = 0"))
register_boundary(BoundaryKind("open", lambda axis, u, du: du[:, :, axis], _open_ghost, True,
                               "transmissive: d_n (rho, vx, vy) = 0"))
