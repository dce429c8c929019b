"""Door sensors (data/doors.py): crossings against a hand count, the flow's integral against the
net count, a uniform stream's density and speed, and the converter's series reading nothing from
inside the box."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from crowd_pinn.core.errors import DataError
from crowd_pinn.data.doors import crossing_events, door_series, net_crossings
from crowd_pinn.data.trajectories import to_dataset

FPS = 16.0
SLICE = Path(__file__).parent / "data" / "hermes" / "uo-180-180-070-frames-800-831.txt"


def walkers(paths: dict) -> pd.DataFrame:
    """states (frame, id, px, py) from {id: (frames, px, py)}."""
    parts = [pd.DataFrame({"frame": f, "id": i, "px": x, "py": y}) for i, (f, x, y) in paths.items()]
    return pd.concat(parts, ignore_index=True)


def test_crossings_match_a_hand_count_with_their_times_places_and_velocities():
    """Five pedestrians at constant velocity: three cross x = 0 forwards, one backwards, one turns
    back before the line; each event lies where the straight line puts it."""
    f = np.arange(0, 80)
    paths = {
        1: (f, -2.0 + 1.2 * f / FPS, 0.3 + 0.1 * f / FPS),   # crosses at t = 2/1.2 s
        2: (f, -1.0 + 0.8 * f / FPS, np.full(f.size, 1.2)),  # t = 1.25 s
        3: (f, -3.0 + 1.5 * f / FPS, np.full(f.size, 0.9)),  # t = 2 s
        4: (f, 1.0 - 0.5 * f / FPS, np.full(f.size, 0.6)),   # backwards, t = 2 s
        5: (f, -1.0 + 0.8 * np.minimum(f, 16) / FPS - 0.8 * np.maximum(f - 16, 0) / FPS, np.full(f.size, 1.5)),
    }
    events = crossing_events(walkers(paths), "x_min", 0.0, FPS).set_index("id").sort_index()
    assert list(events.index) == [1, 2, 3, 4]
    assert net_crossings(events) == 2.0  # three forwards, one backwards: the hand count
    np.testing.assert_allclose(events["t"], [2 / 1.2, 1.25, 2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(events["s"], [0.3 + 0.1 * 2 / 1.2, 1.2, 0.9, 0.6], atol=1e-12)
    np.testing.assert_allclose(events["vn"], [1.2, 0.8, 1.5, -0.5], atol=1e-12)
    np.testing.assert_allclose(events["vs"], [0.1, 0, 0, 0], atol=1e-12)
    np.testing.assert_array_equal(events["sign"], [1, 1, 1, -1])


def test_the_flow_integrates_to_the_net_count_between_walls():
    """Over the line (walls at both ends: mirror images) and the logged window (edge-corrected),
    the flow integrates to the net number of crossings, wherever along the line they fall."""
    rng = np.random.default_rng(0)
    n = 40
    events = pd.DataFrame({"t": rng.uniform(2, 18, n), "s": rng.uniform(0, 1.8, n), "vn": rng.uniform(0.5, 1.5, n),
                           "vs": rng.normal(0, 0.1, n), "sign": np.where(rng.uniform(size=n) < 0.85, 1.0, -1.0)})
    times, s = np.linspace(0, 20, 2001), np.linspace(0, 1.8, 361)
    d = door_series(events, times, s, (0.0, 20.0), walls=(0.0, 1.8), time_width=1.0, line_width=0.5)
    total = np.trapezoid(np.trapezoid(d["flow"], s, axis=1), times)
    assert total == pytest.approx(net_crossings(events), rel=2e-3)


def test_a_uniform_stream_gives_its_density_and_speed():
    """A lattice of walkers moving at 1.2 m/s across a 1.8 m line: the sensor's density and speed
    in the middle of the window are the stream's, and its flow their product."""
    rho, v, width = 1.5, 1.2, 1.8
    spacing = 1 / np.sqrt(rho)
    ys = np.arange(spacing / 2, width, spacing)
    f = np.arange(0, int(30 * FPS))
    paths, k = {}, 0
    for x_start in np.arange(-40.0, 0.0, spacing):
        for j, y in enumerate(ys):
            paths[k] = (f, x_start + (j % 2) * spacing / 2 + v * f / FPS, np.full(f.size, y))
            k += 1
    events = crossing_events(walkers(paths), "x_min", 0.0, FPS)
    times = np.arange(5.0, 25.0, 0.25)
    d = door_series(events, times, np.array([0.3, 0.9, 1.5]), (0.0, 30.0), walls=(0.0, width), time_width=2.0,
                    line_width=1.0)
    lattice = len(ys) / (spacing * width)  # the lattice's own density: len(ys) walkers per row, a row every spacing
    assert d["vn"] == pytest.approx(np.full_like(d["vn"], v), rel=1e-9)
    assert d["density"].mean() == pytest.approx(lattice, rel=0.02)
    assert d["flow"].mean() == pytest.approx(d["density"].mean() * v, rel=1e-9)


def test_the_door_series_read_nothing_from_inside_the_box():
    """Moving everyone who is strictly inside the box (and stays inside between two frames) leaves
    the door series unchanged; the kernel series change."""
    from crowd_pinn.data import trajectories as T

    base = {"name": "t", "run": SLICE.name, "unit": "cm", "fps": 16, "walking_direction": "-y",
            "box": {"x": [0.0, 1.8], "y": [-3.6, 3.6]},
            "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"},
            "frames": [800, 831], "slice_frames": 4, "grid_size": 0.2, "gaussian_width": 1.0, "frame_step": 2,
            "rho_max": 5.4, "v_max": 1.34, "flux_method": "kernel", "min_pedestrians": 3}
    states = {}
    original = T.rotated_states

    def shifted(tr, R, frame_step):
        s = original(tr, R, frame_step)
        deep = (s.px > -3.0) & (s.px < 3.0)  # 0.6 m or more inside both lines
        return s.assign(py=np.where(deep, 1.8 - s.py, s.py), vx=np.where(deep, 0.5 * s.vx, s.vx))

    for sensors in ("doors", "kernel"):
        for label, states_of in (("as measured", original), ("moved inside", shifted)):
            T.rotated_states = states_of
            try:
                states[sensors, label] = to_dataset({**base, "boundary_data": sensors}, SLICE.parent).series
            finally:
                T.rotated_states = original
    for side in ("x_min", "x_max"):
        np.testing.assert_array_equal(states["doors", "as measured"][side].values, states["doors", "moved inside"][side].values)
    assert not np.array_equal(states["kernel", "as measured"]["x_min"].values, states["kernel", "moved inside"]["x_min"].values)


def test_an_unknown_boundary_data_kind_is_refused_in_one_sentence():
    base = {"name": "t", "run": SLICE.name, "unit": "cm", "fps": 16, "walking_direction": "-y",
            "box": {"x": [0.0, 1.8], "y": [-3.6, 3.6]},
            "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"},
            "frames": [800, 831], "slice_frames": 4, "grid_size": 0.2, "rho_max": 5.4, "v_max": 1.34,
            "flux_method": "kernel", "boundary_data": "cameras"}
    with pytest.raises(DataError, match=r"data.boundary_data = 'cameras' is not one of doors, kernel"):
        to_dataset(base, SLICE.parent)
