"""Measurement geometry: JuPedSim files and polygons to walls, open ends and wall blocks."""
from pathlib import Path

import numpy as np
import pytest

from crowd_pinn.core.errors import DataError
from crowd_pinn.data.geometry import box_layout, read_jupedsim_geometry, rotate_layout, walkable_area
from crowd_pinn.data.trajectories import rotation

HERE = Path(__file__).parent / "data" / "hermes"
CORRIDOR = [[2.8, -6.5], [2.8, -4], [1.8, -4], [1.8, 4], [2.8, 4], [2.8, 8], [-1, 8], [-1, 4], [0, 4], [0, -4],
            [-1, -4], [-1, -6.5]]


def test_bottleneck_geometry_gives_walls_open_ends_and_the_two_wall_blocks():
    polys = read_jupedsim_geometry(HERE / "geo_AO_300.xml")
    assert len(polys) == 1 and (4.0, 6.25) in polys[0] and (-0.6, -0.53) in polys[0]
    area = walkable_area({"geometry": "geo_AO_300.xml"}, HERE)
    assert abs(area.area - (6.25 * 14.25 - 1.06 * (1.65 + 1.6))) < 1e-9
    sides, blocks = box_layout(area, {"x": [-2.25, 4.0], "y": [-5.0, 2.0]})
    assert sides == {"x_min": "wall", "x_max": "wall", "y_min": "open", "y_max": "open"}
    assert sorted(blocks) == [[[-2.25, -0.6], [-0.53, 0.53]], [[2.4, 4.0], [-0.53, 0.53]]]
    # walking along +y becomes +x: the walls become y_min / y_max, the blocks rotate with the data
    rs, rb = rotate_layout(sides, blocks, rotation("+y"))
    assert rs == {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}
    assert sorted(rb) == [[[-0.53, 0.53], [-4.0, -2.4]], [[-0.53, 0.53], [0.6, 2.25]]]


def test_corridor_polygon_gives_the_corridor_walls():
    area = walkable_area({"walkable_area": CORRIDOR}, HERE)
    sides, blocks = box_layout(area, {"x": [0.0, 1.8], "y": [-4.0, 4.0]})
    assert sides == {"x_min": "wall", "x_max": "wall", "y_min": "open", "y_max": "open"} and blocks == []
    rs, _ = rotate_layout(sides, blocks, rotation("-y"))
    assert rs == {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}


def test_rotation_maps_every_side_like_the_points():
    for d in ("+x", "-x", "+y", "-y"):
        R = rotation(d)
        sides = {"x_min": "a", "x_max": "b", "y_min": "c", "y_max": "d"}
        rs, _ = rotate_layout(sides, [], R)
        centres = {"x_min": (-1, 0), "x_max": (1, 0), "y_min": (0, -1), "y_max": (0, 1)}
        for s, p in centres.items():
            q = R @ np.array(p, float)
            target = ("x" if abs(q[0]) > 0.5 else "y") + ("_max" if q.max() > 0.5 else "_min")
            assert rs[target] == sides[s]


def test_bad_geometry_files_get_one_sentence(tmp_path):
    (tmp_path / "bad.xml").write_text("<geometry><rooms>")
    with pytest.raises(DataError, match="not an XML file"):
        read_jupedsim_geometry(tmp_path / "bad.xml")
    (tmp_path / "other.xml").write_text("<scenario/>")
    with pytest.raises(DataError, match="not <geometry>"):
        read_jupedsim_geometry(tmp_path / "other.xml")
    (tmp_path / "empty.xml").write_text('<geometry unit="m"><rooms/></geometry>')
    with pytest.raises(DataError, match="no <polygon>"):
        read_jupedsim_geometry(tmp_path / "empty.xml")
    with pytest.raises(DataError, match="no such geometry file"):
        read_jupedsim_geometry(tmp_path / "missing.xml")
    area = walkable_area({"walkable_area": [[0, 0], [4, 0], [4, 4], [2, 4], [0, 2]]}, tmp_path)  # a slanted wall
    with pytest.raises(DataError, match="not an axis-aligned rectangle"):
        box_layout(area, {"x": [0, 4], "y": [0, 4]})
