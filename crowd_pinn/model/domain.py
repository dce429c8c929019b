"""The domain's obstacles: axis-aligned boxes [[xa, xb], [ya, yb]] (closed), one test for all users
(the solver's solid cells, the samplers, the synthetic observations, the evaluation points, the
observation boxes)."""
from __future__ import annotations

import numpy as np

__all__ = ["inside_boxes"]


def inside_boxes(x, y, boxes) -> np.ndarray:
    """True where the point (x, y) lies in at least one box (edges included)."""
    x, y = np.asarray(x), np.asarray(y)
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    for (xa, xb), (ya, yb) in boxes or []:
        inside |= (x >= xa) & (x <= xb) & (y >= ya) & (y <= yb)
    return inside
