"""The domain's obstacles: axis-aligned boxes [[xa, xb], [ya, yb]] (closed), one test for all users
(the solver's solid cells, the samplers, the synthetic observations, the evaluation points, the
observation boxes); and the distance to the nearest wall (wall sides and obstacles), which the
geometry effects read."""
from __future__ import annotations

import numpy as np

__all__ = ["inside_boxes", "wall_distance", "wall_distance_function"]


def inside_boxes(x, y, boxes) -> np.ndarray:
    """True where the point (x, y) lies in at least one box (edges included)."""
    x, y = np.asarray(x), np.asarray(y)
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    for (xa, xb), (ya, yb) in boxes or []:
        inside |= (x >= xa) & (x <= xb) & (y >= ya) & (y <= yb)
    return inside


def wall_distance(x, y, domain: dict, boundaries: dict, boxes=None) -> np.ndarray:
    """Euclidean distance from (x, y) to the nearest wall: the domain's sides of kind ``wall``
    and the boxes' edges (0 inside a box); +inf where there is none (an all-open domain)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    out = np.full(np.broadcast(x, y).shape, np.inf)
    sides = {"x_min": x - domain["x"][0], "x_max": domain["x"][1] - x,
             "y_min": y - domain["y"][0], "y_max": domain["y"][1] - y}
    for side, distance in sides.items():
        if boundaries.get(side) == "wall":
            out = np.minimum(out, np.abs(distance))
    for (xa, xb), (ya, yb) in boxes or []:
        gap_x = np.maximum(np.maximum(xa - x, x - xb), 0.0)  # 0 when x lies within [xa, xb]
        gap_y = np.maximum(np.maximum(ya - y, y - yb), 0.0)
        out = np.minimum(out, np.hypot(gap_x, gap_y))
    return out


def wall_distance_function(domain: dict, boundaries: dict, boxes=None):
    """(x, y) -> :func:`wall_distance` of this geometry, for arrays or tensors (a constant of the
    model: no gradient flows through it)."""
    def as_array(a):
        return a.detach().cpu().numpy() if hasattr(a, "detach") else np.asarray(a)

    def distance(x, y):
        return wall_distance(as_array(x), as_array(y), domain, boundaries, boxes)

    return distance
