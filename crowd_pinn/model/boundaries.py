"""Boundary kinds: what a side of the domain does, once for the PINN and once for the solver.

Each kind is one registry entry (``BOUNDARY_KINDS``) holding both of its operators:

    residual(axis, u, du, given) -> (N, k)   the PINN's boundary residual on a side normal to
                          ``axis`` (0: x, 1: y) from values u (N, 3), the jet du (N, 3, 3) and, for
                          a kind fed by measurements, the given state at the points (N, 3)
    ghost(inward, normal, given) -> (3, 2, L) the solver's two ghost layers, ordered outward from
                          the side, from the two real layers next to it, ordered inward
                          (``inward[:, 0]`` touches the side); ``normal`` is the index (1: vx,
                          2: vy) of the velocity component normal to the side; ``given`` (3, L) is
                          the measured state along the side at the stage's time, or None

wall (reflecting, zero normal flux): v_n = 0, mirrored ghost cells with v_n negated. rho and the
    tangential velocity keep whatever gradient the flow gives them.
open (transmissive): d_n (rho, vx, vy) = 0, the continuum limit of zero-gradient ghost cells.
inflow (a measured boundary state, e.g. a sensor at the entrance): (rho, vx, vy) = the given
    series g(s, t) along the side; the solver's ghost cells hold g, so the Riemann fluxes at the
    side see the measured state (a Dirichlet condition imposed through the flux: where the flow
    leaves the domain the upwind flux ignores it). Needs a BoundarySeries for the side
    (series.py; boundary_<side>.csv in a data set).

A new kind is one ``register_boundary(BoundaryKind(...))`` call plus its test; the scenario
reader, the PINN problem and the solver take every registered kind.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry

__all__ = ["BOUNDARY_KINDS", "SIDES", "BoundaryKind", "BoundarySeries", "boundary_residual", "get_boundary", "register_boundary",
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
    needs_series: bool = False  # True: fed by a measured series along the side (BoundarySeries)


def register_boundary(kind: BoundaryKind) -> BoundaryKind:
    return BOUNDARY_KINDS.register(kind.name)(kind)


def get_boundary(name: str) -> BoundaryKind:
    """The registered kind ``name``; an unknown name fails with the valid ones (ConfigError)."""
    return BOUNDARY_KINDS.get(name)


def side_axis(side: str) -> int:
    """0 for the sides x_min / x_max (normal along x), 1 for y_min / y_max."""
    return 0 if side.startswith("x") else 1


def boundary_residual(kind: str, axis: int, u: torch.Tensor, du: torch.Tensor | None,
                      given: torch.Tensor | None = None) -> torch.Tensor:
    """Residual of boundary kind ``kind`` on a side normal to ``axis``: (N, k)."""
    return get_boundary(kind).residual(axis, u, du, given)


def _wall_ghost(inward: torch.Tensor, normal: int, given=None) -> torch.Tensor:
    flip = torch.ones(3, dtype=inward.dtype, device=inward.device)
    flip[normal] = -1.0
    return inward * flip.view(3, *([1] * (inward.dim() - 1)))


def _open_ghost(inward: torch.Tensor, normal: int, given=None) -> torch.Tensor:
    return inward[:, :1].expand_as(inward)


def _inflow_ghost(inward: torch.Tensor, normal: int, given: torch.Tensor) -> torch.Tensor:
    return given.unsqueeze(1).expand_as(inward)


register_boundary(BoundaryKind("wall", lambda axis, u, du, given=None: u[:, 1 + axis: 2 + axis], _wall_ghost, False,
                               "reflecting: v_n = 0"))
register_boundary(BoundaryKind("open", lambda axis, u, du, given=None: du[:, :, axis], _open_ghost, True,
                               "transmissive: d_n (rho, vx, vy) = 0"))
register_boundary(BoundaryKind("inflow", lambda axis, u, du, given: u - given, _inflow_ghost, False,
                               "measured state: (rho, vx, vy) = g(s, t)", needs_series=True))


@dataclass
class BoundarySeries:
    """The measured state (rho, vx, vy) along one side over time, for a kind with
    ``needs_series``: ``values[k, :, j]`` at time ``times[k]`` and position ``s[j]`` along the side
    (y on an x side, x on a y side). Between samples it is linear in time and in s; outside the
    sampled range it holds the nearest sample."""

    times: np.ndarray
    s: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        self.times = np.asarray(self.times, float)
        self.s = np.asarray(self.s, float)
        self.values = np.asarray(self.values, float)
        if self.values.shape != (len(self.times), 3, len(self.s)):
            raise ConfigError(f"a boundary series needs values of shape (times, 3, positions) = "
                             f"({len(self.times)}, 3, {len(self.s)}), got {self.values.shape}")
        if len(self.times) < 1 or len(self.s) < 1:
            raise ConfigError("a boundary series needs at least one time and one position")
        if np.any(np.diff(self.times) <= 0) or np.any(np.diff(self.s) <= 0):
            raise ConfigError("a boundary series needs strictly increasing times and positions")
        if not np.isfinite(self.values).all():
            raise ConfigError("a boundary series holds NaN or infinite values; fill or drop those samples")

    def at(self, t: float, s: np.ndarray | None = None) -> np.ndarray:
        """(3, len(s)) at time t (s defaults to the series' own positions)."""
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 1))
        if k + 1 < len(self.times):
            w = float(np.clip((t - self.times[k]) / (self.times[k + 1] - self.times[k]), 0.0, 1.0))
            state = (1 - w) * self.values[k] + w * self.values[k + 1]
        else:
            state = self.values[k]
        if s is None:
            return state
        return np.stack([np.interp(s, self.s, state[c]) for c in range(3)])

    def at_points(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(N, 3) at scattered (t, s) points: bilinear on the (time, position) grid, held at its
        edges (the same rule as :meth:`at`)."""
        t, s = np.asarray(t, float), np.asarray(s, float)
        kt, wt = self.cell(self.times, t)
        ks, ws = self.cell(self.s, s)
        v = self.values  # (nt, 3, ns)
        lo = (1 - ws)[:, None] * v[kt, :, ks] + ws[:, None] * v[kt, :, np.minimum(ks + 1, len(self.s) - 1)]
        kt1 = np.minimum(kt + 1, len(self.times) - 1)
        hi = (1 - ws)[:, None] * v[kt1, :, ks] + ws[:, None] * v[kt1, :, np.minimum(ks + 1, len(self.s) - 1)]
        return (1 - wt)[:, None] * lo + wt[:, None] * hi

    @staticmethod
    def cell(grid: np.ndarray, x: np.ndarray):
        """(index k, weight w) with x = (1 - w) grid[k] + w grid[k + 1], clamped to the grid."""
        k = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, len(grid) - 1)
        upper = np.minimum(k + 1, len(grid) - 1)
        span = np.where(upper > k, grid[upper] - grid[k], 1.0)
        return k, np.where(upper > k, np.clip((x - grid[k]) / span, 0.0, 1.0), 0.0)
