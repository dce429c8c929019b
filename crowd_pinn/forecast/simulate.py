"""Forecasts by simulation: the finite-volume solver run from the measured state at a window's
start, fed over the window with the measured series at the open sides.

Boundary data (``exit``): upstream (the side the walking direction enters through) always takes
the measured inflow, density and velocity, as a sensor at the entrance gives. Downstream the
characteristics of the second-order model all run with v (out of the domain), so a free outflow
(``exit = "free"``, zero gradient) is what the model itself admits; ``exit = "measured"`` feeds
the measured exit state instead, as a sensor at the exit gives: through the Rusanov flux it
lets a jam that the exit causes enter the domain (LWR's congested waves run upstream).

Several windows of one geometry run as one simulation: when both y sides are walls, the windows
are stacked along y as strips, each strip separated from the next by a row of wall cells, and the
series of strip k holds the measurement at t_k + tau (tau the time since its window started). A
strip then sees exactly the walls and boundary data of its own window, and the solver's cost,
dominated by per-step overhead on grids this small, hardly grows with the number of windows.

Derivatives (``window_tangents``): with parameters given as Duals (solver/tangents.py), the same
simulation returns each window's forecast and its exact derivatives in their directions
(solver/finite_volume.py differentiates every step). The start state depends on v_max (an
unobserved cell starts at v_max v0), linearly, so it carries that derivative too.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch

from crowd_pinn.core.errors import DataError
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.model import BoundarySeries, CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid

__all__ = ["EXITS", "Window", "forecast_boundaries", "simulate_windows", "window_tangents"]

EXITS = ("measured", "free")


@dataclass(frozen=True)
class Window:
    """One forecast: from slice ``start`` of run ``run`` (an index into the runs) over ``length`` slices."""

    run: int
    start: int
    length: int


def forecast_boundaries(fields: GridFields, exit: str) -> dict:
    """The kinds a forecast runs with: walls stay walls; an open side with a measured series takes
    it (inflow kind); the downstream side is free (open) when ``exit = "free"``."""
    if exit not in EXITS:
        raise DataError(f"forecast.exit = '{exit}' is not one of {', '.join(EXITS)}")
    downstream = "x_max" if fields.scenario.v0[0] >= 0 else "x_min"
    out = {}
    for side, kind in fields.scenario.boundaries.items():
        if kind == "wall":
            out[side] = "wall"
        elif side == downstream and exit == "free":
            out[side] = "open"
        elif side in fields.series:
            out[side] = "inflow"
        else:
            raise DataError(f"{fields.name}: side {side} is open but has no measured series (boundary_{side}.csv); "
                            "convert the run again (crowd-pinn-convert writes the series) or make the side a wall")
    return out


def window_series(fields: GridFields, side: str, start: int, length: int) -> BoundarySeries:
    """The measured series along ``side`` over one window, in the window's own time (tau = 0 at start)."""
    series = fields.series[side]
    tau = fields.times[start:start + length + 1] - fields.times[start]
    return BoundarySeries(tau, series.s, np.stack([series.at(fields.times[start] + t) for t in tau]))


def stack_series(parts: list[BoundarySeries], offsets: list[float]) -> BoundarySeries:
    """One series over the stacked strips: strip k's positions shifted by offsets[k]; the
    separator rows read the strips' edge values (they border wall cells only)."""
    s = np.concatenate([p.s + o for p, o in zip(parts, offsets)])
    values = np.concatenate([p.values for p in parts], axis=2)
    return BoundarySeries(parts[0].times, s, values)


def simulate_windows(runs: list[GridFields], windows: list[Window], model: CrowdModel, params: dict,
                     exit: str = "measured", first_order: bool = False, capacity: dict | None = None) -> list[np.ndarray]:
    """Each window's forecast, (length + 1, 3, ny, nx) from its measured start state, in order."""
    return window_tangents(runs, windows, model, params, exit, first_order, capacity)[0]


def window_tangents(runs: list[GridFields], windows: list[Window], model: CrowdModel, params: dict,
                    exit: str = "measured", first_order: bool = False, capacity: dict | None = None):
    """(forecasts, tangents): each window's forecast as :func:`simulate_windows` gives it and, when
    parameters are Duals, its derivatives in their P directions, (P, length + 1, 3, ny, nx)
    (else None per window)."""
    lengths = {w.length for w in windows}
    base = runs[windows[0].run]
    stackable = len(lengths) == 1 and all(base.scenario.boundaries.get(s) == "wall" for s in ("y_min", "y_max")) \
        and not base.scenario.obstacles
    if not stackable or len(windows) == 1:
        parts = [run_strips(runs, [w], model, params, exit, first_order, capacity) for w in windows]
        return [p[0][0] for p in parts], [p[1][0] for p in parts]
    return run_strips(runs, windows, model, params, exit, first_order, capacity)


def start_states(runs, windows, model, ny: int, nx: int) -> torch.Tensor:
    """(3, K (ny + 1) - 1, nx): the windows' measured start states on the stacked grid. An
    unobserved cell starts at v_max v0: written as the state at v_max = 0 plus v_max times the
    unit velocity there, so a v_max carrying derivatives differentiates it."""
    rest, unit = np.zeros((3, len(windows) * (ny + 1) - 1, nx)), np.zeros((3, len(windows) * (ny + 1) - 1, nx))
    for k, w in enumerate(windows):
        rows = slice(k * (ny + 1), k * (ny + 1) + ny)
        rest[:, rows] = runs[w.run].state(w.start, 0.0)
        unit[:, rows] = runs[w.run].state(w.start, 1.0) - rest[:, rows]
    return torch.as_tensor(rest) + model.v_max * torch.as_tensor(unit)


def run_strips(runs, windows, model, params, exit, first_order, capacity=None):
    """Windows of equal length stacked along y with one wall row between strips (one window: no
    stacking): (forecasts, tangents), a list each (tangents None without a dual parameter)."""
    f0 = runs[windows[0].run]
    ny, nx = f0.shape
    dy = float(f0.y[1] - f0.y[0]) if ny > 1 else 1.0
    dx = float(f0.x[1] - f0.x[0])
    K, length = len(windows), windows[0].length
    pitch = (ny + 1) * dy  # one strip and its separator row
    y0 = float(f0.y[0] - 0.5 * dy)
    grid = Grid((float(f0.x[0] - 0.5 * dx), float(f0.x[-1] + 0.5 * dx)), (y0, y0 + K * pitch - dy), nx, K * (ny + 1) - 1)
    obstacles = [((grid.x[0], grid.x[1]), (y0 + k * pitch - dy, y0 + k * pitch)) for k in range(1, K)]
    kinds = forecast_boundaries(f0, exit)
    series = {}
    for side, kind in kinds.items():
        if kind == "inflow":
            parts = [window_series(runs[w.run], side, w.start, length) for w in windows]
            series[side] = stack_series(parts, [k * pitch for k in range(K)]) if side.startswith("x") else parts[0]
    start = start_states(runs, windows, model, ny, nx)
    tau = f0.times[windows[0].start:windows[0].start + length + 1] - f0.times[windows[0].start]
    solver = FiniteVolumeSolver(model, grid, params, kinds, obstacles=obstacles, series=series, first_order=first_order,
                                capacity=capacity)
    with warnings.catch_warnings():  # a forecast leaving [0, 1] is scored as it is, not warned about per window
        warnings.simplefilter("ignore")
        sol = solver.run(start[0], start[1], start[2], tau)
    strips = [slice(k * (ny + 1), k * (ny + 1) + ny) for k in range(K)]
    tangents = [None] * K if sol.tangents is None else [sol.tangents[:, :, :, rows] for rows in strips]
    return [sol.states[:, :, rows] for rows in strips], tangents
