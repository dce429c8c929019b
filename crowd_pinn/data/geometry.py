"""Measurement geometry: the walkable area (a JuPedSim geometry file or a polygon given in the
config, as PedPy's notebooks write it) turned into what the model needs on an analysis box: which
sides of the box are walls and which are open, and the walls inside it as rectangular obstacles.

A side of the box is a wall when at least ``wall_share`` of its length lies on the walkable area's
boundary or outside it, open otherwise. The part of the box outside the walkable area must be a
union of axis-aligned rectangles (the solver's and the PINN's obstacles); anything else is refused.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from crowd_pinn.core.errors import DataError

__all__ = ["box_layout", "read_jupedsim_geometry", "rotate_layout", "walkable_area"]



def read_jupedsim_geometry(path) -> list[list[tuple[float, float]]]:
    """The polygons of a JuPedSim geometry file (v0.8: rooms / subroom / polygon / vertex px py)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such geometry file; set data.geometry to a JuPedSim .xml file in data.root")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise DataError(f"{path}: not an XML file ({e}); pass a JuPedSim geometry file") from None
    if root.tag != "geometry":
        raise DataError(f"{path}: the root element is <{root.tag}>, not <geometry>; pass a JuPedSim geometry file")
    unit = root.get("unit", "m")
    if unit != "m":
        raise DataError(f"{path}: geometry unit '{unit}' is not supported; write the geometry in metres (unit=\"m\")")
    polys = []
    for poly in root.iter("polygon"):
        try:
            pts = [(float(v.get("px")), float(v.get("py"))) for v in poly.iter("vertex")]
        except (TypeError, ValueError):
            raise DataError(f"{path}: a <vertex> lacks a numeric px or py; fix the vertex attributes") from None
        if len(pts) >= 3:
            polys.append(pts)
    if not polys:
        raise DataError(f"{path}: no <polygon> with three or more vertices; the walls are missing")
    return polys


def walkable_area(cfg: dict, root: Path):
    """A shapely polygon of the walkable area from data.geometry (file) or data.walkable_area (list)."""
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    if cfg.get("geometry"):
        polys = read_jupedsim_geometry(Path(root) / cfg["geometry"])
        # JuPedSim subroom walls trace the outline: the walkable area is the polygon they enclose
        area = unary_union([Polygon(p).buffer(0) for p in polys])
    else:
        pts = cfg.get("walkable_area")
        if not pts or len(pts) < 3:
            return None
        area = Polygon([tuple(map(float, p)) for p in pts]).buffer(0)
    if area.is_empty or area.area <= 0:
        raise DataError("the walkable area is empty; check data.geometry or data.walkable_area")
    return area


def box_layout(area, box: dict, wall_share: float = 0.5, tol: float = 1e-6):
    """(sides {side: wall|open}, obstacles [[[xa, xb], [ya, yb]], ...]) of the box, file coordinates."""
    from shapely.geometry import LineString, box as sbox

    (x0, x1), (y0, y1) = box["x"], box["y"]
    B = sbox(x0, y0, x1, y1)
    if not area.intersects(B):
        raise DataError(f"data.box {box} does not overlap the walkable area; put the box inside the geometry")
    ends = {"x_min": ((x0, y0), (x0, y1)), "x_max": ((x1, y0), (x1, y1)),
            "y_min": ((x0, y0), (x1, y0)), "y_max": ((x0, y1), (x1, y1))}
    inner = area.buffer(-tol)
    sides = {}
    for s, (a, b) in ends.items():
        line = LineString([a, b])
        walkable_inside = line.intersection(inner).length / line.length  # strictly inside: crossable
        sides[s] = "open" if walkable_inside > 1 - wall_share else "wall"
    outside = B.difference(area)
    obstacles = []
    for g in getattr(outside, "geoms", [outside]):
        if g.is_empty or g.area < 1e-9:
            continue
        gx0, gy0, gx1, gy1 = g.bounds
        if abs((gx1 - gx0) * (gy1 - gy0) - g.area) > 1e-6 * max(g.area, 1.0):
            raise DataError(f"the part of data.box outside the walkable area near ({gx0:.2f}, {gy0:.2f}) is not an "
                            "axis-aligned rectangle; choose a box whose walls are rectangles")
        if gx1 - gx0 < tol or gy1 - gy0 < tol:
            continue
        touches = {"x_min": abs(gx0 - x0) < tol and gy1 - gy0 > y1 - y0 - tol,
                   "x_max": abs(gx1 - x1) < tol and gy1 - gy0 > y1 - y0 - tol,
                   "y_min": abs(gy0 - y0) < tol and gx1 - gx0 > x1 - x0 - tol,
                   "y_max": abs(gy1 - y1) < tol and gx1 - gx0 > x1 - x0 - tol}
        if any(touches.values()):
            raise DataError(f"a wall block spans a whole side of data.box {box}; shrink the box to the walkable area")
        obstacles.append([[float(gx0), float(gx1)], [float(gy0), float(gy1)]])
    return sides, obstacles


def rotate_layout(sides: dict, obstacles, R: np.ndarray):
    """Sides and rectangles after p' = R p (R a signed permutation: the walking direction rotation)."""
    normals = {"x_min": (-1, 0), "x_max": (1, 0), "y_min": (0, -1), "y_max": (0, 1)}
    out = {}
    for s, n in normals.items():
        m = R @ np.array(n, float)
        axis = int(np.argmax(np.abs(m)))
        out[("x" if axis == 0 else "y") + ("_max" if m[axis] > 0 else "_min")] = sides[s]
    rects = []
    for (xa, xb), (ya, yb) in obstacles:
        c = R @ np.array([[xa, xb, xa, xb], [ya, ya, yb, yb]], float)
        rects.append([[float(c[0].min()), float(c[0].max())], [float(c[1].min()), float(c[1].max())]])
    return out, rects
