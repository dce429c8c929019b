"""Trajectory files in the formats PedPy 1.5 reads, through PedPy's own loaders: the walking
direction from the data, the walkable area from the file, a corridor of another width; and the
files that cannot be read, each refused in one sentence."""
import sqlite3

import numpy as np
import pytest

from crowd_pinn.core.errors import DataError
from crowd_pinn.data.trajectories import load, to_dataset

FPS, WIDTH, LENGTH = 10.0, 3.0, 10.0
BASE = {"name": "t", "fps": None, "unit": None, "walking_direction": "auto", "box": {"x": [2.0, 8.0], "y": [0.0, WIDTH]},
        "walkable_area": None, "geometry": None, "boundaries": None, "frames": None, "slice_frames": 5,
        "grid_size": 0.5, "gaussian_width": 1.0, "frame_step": 2, "rho_max": 7.0, "v_max": 1.34,
        "flux_method": "kernel", "min_pedestrians": 5}


def corridor_rows(n=30, speed=1.2, seed=0):
    """(id, frame, x, y): n walkers entering x = 0.1 every 0.5 s, walking +x until x = 9.9."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        y, start = rng.uniform(0.4, WIDTH - 0.4), int(i * 0.5 * FPS)
        steps = int((LENGTH - 0.2) / speed * FPS)
        for k in range(steps):
            rows.append((i + 1, start + k, 0.1 + speed * k / FPS, y))
    return np.array(rows)


def write_txt(path, rows, header=True, scale=1.0):
    lines = ["# framerate: 10.0", "# x/m y/m"] if header else []
    lines += [f"{int(i)} {int(f)} {x * scale:.4f} {y * scale:.4f} 1.7" for i, f, x, y in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_jupedsim(path, rows):
    """A JuPedSim SQLite file (format version 1): trajectory, frame rate and walkable area."""
    with sqlite3.connect(path) as con:
        con.execute("create table metadata(key text, value text)")
        con.executemany("insert into metadata values (?, ?)", [("version", "1"), ("fps", str(FPS))])
        con.execute("create table geometry(hash integer, wkt text)")
        con.execute("insert into geometry values (0, ?)", (f"POLYGON ((0 0, {LENGTH} 0, {LENGTH} {WIDTH}, 0 {WIDTH}, 0 0))",))
        con.execute("create table trajectory_data(frame integer, id integer, pos_x real, pos_y real, ori_x real, ori_y real)")
        con.executemany("insert into trajectory_data values (?, ?, ?, ?, 1, 0)", [(int(f), int(i), x, y) for i, f, x, y in rows])
    return path


def test_a_jupedsim_file_gives_its_frame_rate_walkable_area_and_walking_direction(tmp_path):
    """No unit, frame rate, polygon or direction in the config: the 3.0 m corridor's walls and open
    ends come from the file's walkable area, the direction (+x) from the walkers; both door
    sensors see every walker cross."""
    path = write_jupedsim(tmp_path / "corridor.sqlite", corridor_rows())
    ds = to_dataset({**BASE, "run": path.name, "format": "auto"}, tmp_path)
    assert ds.scenario.boundaries == {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}
    assert ds.scenario.extra["walking_direction"] == "+x" and ds.scenario.domain["y"] == [0.0, WIDTH]
    assert "pedestrians crossing the open sides: x_min 30, x_max 30" in " ".join(ds.notes)
    inflow = ds.series["x_min"].values  # (t, 3, along the line)
    carried = inflow[:, 0] > 0.01  # where crossers were seen: their own speed, 1.2 m/s (elsewhere v_max)
    assert carried.mean() > 0.5 and inflow[:, 1][carried] == pytest.approx(np.full(carried.sum(), 1.2), rel=1e-9)
    assert ds.scenario.extra["boundary_data"] == "doors" and ds.scenario.extra["sensor_reach_m"] == 0.0


def test_a_text_file_with_a_header_needs_no_unit_or_frame_rate(tmp_path):
    path = write_txt(tmp_path / "corridor.txt", corridor_rows())
    tr = load(path, None, None, "auto")
    assert tr.fps == FPS and tr.data.data["x"].max() == pytest.approx(0.1 + 1.2 * 80 / FPS)  # metres, from the header
    area = [[0, 0], [LENGTH, 0], [LENGTH, WIDTH], [0, WIDTH]]
    ds = to_dataset({**BASE, "run": path.name, "format": "txt", "walkable_area": area}, tmp_path)
    assert ds.scenario.extra["walking_direction"] == "+x"


@pytest.mark.parametrize("case,match", [
    ("no frame rate", r"corridor.txt: the file's header gives no frame rate and data.fps is not set; set data.fps"),
    ("mixed units", r"corridor.txt: .* % of the frame-to-frame steps imply more than 10 m/s .* mixes units"),
    ("polygon elsewhere", r"corridor.txt: only 0 % of the positions lie inside the walkable area .* different "
                          r"coordinates or units"),
    ("nobody entering", r"corridor.txt: nobody crosses the entrance .* the box must lie across the flow"),
    ("unknown extension", r"corridor.dat: data.format is auto but the extension '.dat' names no format"),
])
def test_files_that_cannot_be_read_get_one_sentence(tmp_path, case, match):
    rows = corridor_rows()
    area = [[0, 0], [LENGTH, 0], [LENGTH, WIDTH], [0, WIDTH]]
    cfg = {**BASE, "run": "corridor.txt", "format": "auto", "walkable_area": area}
    if case == "no frame rate":
        write_txt(tmp_path / "corridor.txt", rows, header=False)
        cfg["unit"] = "m"
    elif case == "mixed units":
        rows = rows.copy()
        rows[rows[:, 0] % 10 == 0, 2:] *= 100.0  # every tenth walker in centimetres
        write_txt(tmp_path / "corridor.txt", rows)
    elif case == "polygon elsewhere":
        write_txt(tmp_path / "corridor.txt", rows)
        cfg["walkable_area"] = [[100, 0], [110, 0], [110, 3], [100, 3]]
    elif case == "nobody entering":
        write_txt(tmp_path / "corridor.txt", rows[rows[:, 2] > 2.5])  # everyone appears inside the box
    else:
        write_txt(tmp_path / "corridor.dat", rows)
        cfg["run"] = "corridor.dat"
    with pytest.raises(DataError, match=match) as err:
        to_dataset(cfg, tmp_path)
    assert "\n" not in str(err.value)
