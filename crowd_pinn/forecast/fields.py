"""Measured fields on their grid, split in time into a calibration window and a held-out window.

A converted run (crowd-pinn-convert, data=hermes_*) observes (rho, vx, vy) on cell centres at
every time slice. :class:`GridFields` puts those rows back on the (time, y, x) grid, NaN where a
cell carries no observation (nobody within the kernel), with the measured series along the open
sides: what a forecast starts from and is fed with, and what it is scored against.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crowd_pinn.core.errors import DataError
from crowd_pinn.data.dataset import Dataset, Scenario
from crowd_pinn.model import inside_boxes

__all__ = ["GridFields"]


def axis_values(values: np.ndarray, what: str, where: str) -> np.ndarray:
    """The distinct coordinates of one axis, checked to be evenly spaced (a grid, not scattered points)."""
    u = np.unique(np.round(values, 9))
    if len(u) < 2:
        raise DataError(f"{where}: the observations have a single {what} value; a forecast needs fields on a grid "
                        "over time and space (a converted run, crowd-pinn-convert)")
    step = np.diff(u)
    if np.ptp(step) > 1e-6 * max(step.max(), 1.0):
        raise DataError(f"{where}: the observations' {what} values are not evenly spaced; a forecast needs fields on "
                        "a grid (a converted run, crowd-pinn-convert), not scattered points")
    return u


@dataclass
class GridFields:
    """``values`` (nt, 3, ny, nx): (rho, vx, vy) at ``times`` on the cell centres ``x``, ``y``."""

    times: np.ndarray
    x: np.ndarray
    y: np.ndarray
    values: np.ndarray
    scenario: Scenario
    series: dict
    name: str = ""

    @classmethod
    def of(cls, ds: Dataset, where: str = "the data set") -> "GridFields":
        rows = ds.observations if ds.heldout is None else np.concatenate([ds.observations, ds.heldout])
        times, x, y = (axis_values(rows[:, k], name, where) for k, name in ((0, "t"), (1, "x"), (2, "y")))
        values = np.full((len(times), 3, len(y), len(x)), np.nan)
        it, ix, iy = (np.searchsorted(axis, np.round(rows[:, k], 9)) for k, axis in ((0, times), (1, x), (2, y)))
        values[it, :, iy, ix] = rows[:, 3:]
        if np.isfinite(values[:, 0]).mean() < 0.5:
            raise DataError(f"{where}: the observations fill under half of their (t, x, y) grid; a forecast needs "
                            "fields on a grid (a converted run, crowd-pinn-convert)")
        return cls(times, x, y, values, ds.scenario, dict(ds.series), ds.scenario.name)

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.y), len(self.x)

    def split_index(self, heldout_share: float) -> int:
        """The first held-out slice: the last ``heldout_share`` of the time span is held out."""
        if not 0.0 < heldout_share < 1.0:
            raise DataError(f"forecast.heldout_share = {heldout_share} must lie in (0, 1)")
        t_split = self.times[0] + (1.0 - heldout_share) * (self.times[-1] - self.times[0])
        k = int(np.searchsorted(self.times, t_split - 1e-9))
        if k < 2 or k > len(self.times) - 2:
            raise DataError(f"forecast.heldout_share = {heldout_share} leaves fewer than two slices on one side of "
                            f"the split ({len(self.times)} slices); choose a share nearer 0.25")
        return k

    def solid(self) -> np.ndarray:
        X, Y = np.meshgrid(self.x, self.y)
        return inside_boxes(X, Y, self.scenario.obstacles)

    def interior(self) -> np.ndarray:
        """(ny, nx) cells scored: fluid cells not next to an open side (those sit on the measured
        boundary data the forecast is fed with)."""
        mask = ~self.solid()
        b = self.scenario.boundaries
        if b.get("x_min") != "wall":
            mask[:, 0] = False
        if b.get("x_max") != "wall":
            mask[:, -1] = False
        if b.get("y_min") != "wall":
            mask[0, :] = False
        if b.get("y_max") != "wall":
            mask[-1, :] = False
        return mask

    @property
    def sensor_reach(self) -> float | None:
        """How far inside the box (m) the boundary series see (data.boundary_data), if recorded."""
        reach = self.scenario.extra.get("sensor_reach_m")
        return None if reach is None else float(reach)

    def far_cells(self, distance: float) -> np.ndarray:
        """(ny, nx) the scored cells whose centres lie at least ``distance`` (m) from every open
        side: the cells the boundary data cannot see when ``distance`` is their reach."""
        mask = self.interior()
        d = self.scenario.domain
        b = self.scenario.boundaries
        X, Y = np.meshgrid(self.x, self.y)
        for side, gap in (("x_min", X - d["x"][0]), ("x_max", d["x"][1] - X), ("y_min", Y - d["y"][0]),
                          ("y_max", d["y"][1] - Y)):
            if b.get(side) != "wall":
                mask &= gap >= distance - 1e-9
        return mask

    def state(self, k: int, v_max: float) -> np.ndarray:
        """(3, ny, nx) the measured state at slice k with the unobserved cells filled: density 0,
        the free walking velocity v_max v0 (the model's equilibrium at rho -> 0)."""
        s = self.values[k].copy()
        empty = ~np.isfinite(s).all(axis=0)
        dx, dy = self.scenario.v0
        s[0][empty], s[1][empty], s[2][empty] = 0.0, v_max * dx, v_max * dy
        return s
