"""The desired direction v0 of a domain with obstacles: the negative gradient of the walking
distance to the exits, on the solver's grid (a graph shortest path around solid cells)."""
from __future__ import annotations

import math

import numpy as np
import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.solver.finite_volume import Grid

__all__ = ["direction_field", "grid_field", "walking_distance"]


def walking_distance(grid: Grid, exits, obstacles=None) -> np.ndarray:
    """Shortest walking distance from every cell to the exit cells, around obstacles.

    A graph shortest path (scipy.sparse.csgraph.dijkstra) on the 8-connected grid of fluid cells,
    with edge lengths equal to the centre-to-centre distances. ``exits`` is a list of rectangles;
    fluid cells whose centres lie inside them are the targets. Solid cells get +inf.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    solid = grid.solid_mask(obstacles)
    target = grid.solid_mask(exits) & ~solid
    if not target.any():
        raise ConfigError("no fluid cell lies inside the exit rectangles")
    ny, nx = solid.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dj, di in ((0, 1), (1, 0), (1, 1), (1, -1)):
        length = math.hypot(di * grid.dx, dj * grid.dy)
        j = np.arange(max(0, -dj), ny - max(0, dj))
        i = np.arange(max(0, -di), nx - max(0, di))
        J, I = np.meshgrid(j, i, indexing="ij")
        a, b = idx[J, I], idx[J + dj, I + di]
        ok = ~solid[J, I] & ~solid[J + dj, I + di]
        if di and dj:  # no corner cutting past a solid cell
            ok &= ~solid[J + dj, I] & ~solid[J, I + di]
        rows.append(a[ok]); cols.append(b[ok]); w.append(np.full(ok.sum(), length))
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    A = coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))),
                   shape=(nx * ny, nx * ny)).tocsr()
    d = dijkstra(A, directed=False, indices=idx[target], min_only=True)
    d = d.reshape(ny, nx)
    d[solid] = np.inf
    return d


def direction_field(grid: Grid, exits, obstacles=None) -> tuple[np.ndarray, np.ndarray]:
    """v0 = -grad(d) / |grad(d)| of the walking distance d; zero in solid cells and at the exit."""
    d = walking_distance(grid, exits, obstacles)
    finite = np.isfinite(d)
    big = np.where(finite, d, np.nan)
    gy, gx = np.zeros_like(d), np.zeros_like(d)
    pad = np.pad(big, 1, constant_values=np.nan)
    c = pad[1:-1, 1:-1]
    for arr, (fwd, bwd, h) in ((gx, (pad[1:-1, 2:], pad[1:-1, :-2], grid.dx)), (gy, (pad[2:, 1:-1], pad[:-2, 1:-1], grid.dy))):
        central = (fwd - bwd) / (2 * h)
        one_f = (fwd - c) / h
        one_b = (c - bwd) / h
        g = np.where(np.isfinite(central), central, np.where(np.isfinite(one_f), one_f, one_b))
        arr[...] = np.nan_to_num(g)
    norm = np.hypot(gx, gy)
    safe = np.where(norm > 1e-12, norm, 1.0)
    ux, uy = -gx / safe, -gy / safe
    ux[~finite | (norm <= 1e-12)] = 0.0
    uy[~finite | (norm <= 1e-12)] = 0.0
    return ux, uy


def grid_field(grid: Grid, fx: np.ndarray, fy: np.ndarray):
    """Turn a cell field into a callable (x, y) -> (fx, fy) for CrowdModel.v0 (nearest cell)."""
    tx, ty = torch.from_numpy(fx), torch.from_numpy(fy)

    def v0(x, y):
        i = ((x - grid.x[0]) / grid.dx).long().clamp(0, grid.nx - 1)
        j = ((y - grid.y[0]) / grid.dy).long().clamp(0, grid.ny - 1)
        return tx.to(x.dtype)[j, i], ty.to(x.dtype)[j, i]

    return v0
