"""Measured trajectories to data sets: reading, rotation, normalization, mass balance, bad files."""
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from crowd_pinn.data.dataset import read_dataset
from crowd_pinn.core.errors import DataError
from crowd_pinn.data.trajectories import fields, load, rotation, to_dataset

SLICE = Path(__file__).parent / "data" / "hermes" / "uo-180-180-070-frames-800-831.txt"
BASE = {"name": "t", "run": SLICE.name, "unit": "cm", "fps": 16, "walking_direction": "-y",
        "box": {"x": [0.0, 1.8], "y": [-3.6, 3.6]},
        "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"},
        "frames": [800, 831], "slice_frames": 8, "grid_size": 0.9, "density_method": "classic",
        "gaussian_width": 1.0, "frame_step": 2, "rho_max": 5.4, "v_max": 1.34, "flux_method": "profiles"}
KERNEL = {**BASE, "flux_method": "kernel", "grid_size": 0.2, "slice_frames": 4, "min_pedestrians": 3,
          "boundary_data": "kernel"}


def test_reading_the_slice():
    tr = load(SLICE, "cm", 16)
    df = tr.data.data
    raw = np.loadtxt(SLICE)
    assert len(df) == len(raw) and df["id"].nunique() == len(np.unique(raw[:, 0]))
    assert tr.fps == 16.0
    assert np.allclose(np.sort(df["x"].to_numpy()), np.sort(raw[:, 2] / 100))  # centimetres to metres
    assert df["frame"].min() == 800 and df["frame"].max() == 831


def _walker(tmp_path, vy_cm_per_frame=-6.25, n=40):
    """One pedestrian at x = 90 cm walking along -y at 1 m/s (6.25 cm per frame at 16 fps)."""
    rows = [f"1 {f} 90.0 {300 + vy_cm_per_frame * f:.4f} 170" for f in range(n)]
    p = tmp_path / "walker.txt"
    p.write_text("\n".join(rows) + "\n")
    return p


def test_rotation_makes_the_walking_direction_plus_x(tmp_path):
    assert np.allclose(rotation("-y") @ [0, -1], [1, 0]) and np.allclose(rotation("-y") @ [1, 0], [0, 1])
    p = _walker(tmp_path)
    ds = to_dataset(dict(BASE, run=p.name, frames=[4, 35], density_method="gaussian", grid_size=0.2,
                         box={"x": [0.0, 1.8], "y": [-4.0, 4.0]}), tmp_path)
    o = ds.observations
    near = o[np.argsort(-o[:, 3])[:20]]  # the cells nearest the walker
    assert np.allclose(near[:, 4], 1.0, atol=1e-6) and np.allclose(near[:, 5], 0.0, atol=1e-6)
    # x' = -y, y' = x: the walker sits at y' = 0.9 m
    assert np.all(np.abs(near[:, 2] - 0.9) < 0.5)
    assert ds.scenario.domain["x"] == [-4.0, 4.0] and ds.scenario.domain["y"] == [0.0, 1.8]


def test_normalization_and_mass_balance_on_the_slice():
    tr = load(SLICE, "cm", 16)
    df = tr.data.data
    slices = fields(tr, BASE["box"], [800, 831], 8, 0.9, "classic", 1.0, 2)
    assert len(slices) == 4
    for k, (t, X, Y, dens, vx, vy) in enumerate(slices):
        lo = 800 + 8 * k
        part = df[(df.frame >= lo) & (df.frame < lo + 8)]
        inside = part[(part.x > 0) & (part.x < 1.8) & (part.y > -3.6) & (part.y < 3.6)]
        count = len(inside) / 8  # pedestrians in the box, averaged over the slice's frames
        assert dens.shape == (8, 2) and count > 5
        assert dens.sum() * 0.9 * 0.9 == pytest.approx(count, rel=1e-9)
    ds = to_dataset(BASE, SLICE.parent)
    first, has_v = slices[0][3], np.isfinite(slices[0][4])
    o = ds.observations[ds.observations[:, 0] == 0.0]
    # rho is the classic density divided by rho_max, cell for cell (cells with a velocity)
    assert np.allclose(np.sort(o[:, 3] * 5.4), np.sort(first[has_v]))
    assert 0 <= ds.observations[:, 3].min() and ds.observations[:, 3].max() <= 1


def test_convert_command_writes_a_data_set_that_reads_back(tmp_path):
    out = tmp_path / "ds"
    r = run_cli(["crowd-pinn-convert", "data=hermes_corridor", f"data.root={SLICE.parent}", f"data.run={SLICE.name}",
                 "data.frames=[800,831]", "data.frame_step=2", f"+out={out}", f"hydra.run.dir={tmp_path / 'h'}"],
                tmp_path, tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-2000:]
    ds = read_dataset(out)
    assert ds.scenario.rho_max == 7.0 and ds.scenario.boundaries["y_min"] == "wall" and len(ds.observations) > 100
    assert ds.initial is not None and np.all(ds.initial[:, 0] == 0)
    # the kernel converter writes the measured state along both open ends, and it reads back
    assert set(ds.series) == {"x_min", "x_max"} and ds.series["x_min"].values.shape[1:] == (3, 9)


def test_kernel_converter_series_match_the_fields_next_to_the_open_ends():
    """The series along x_min is the kernel evaluated on that line: between the first cell column
    and its mirror beyond the side, so it lies within the spread of the first two columns' density."""
    ds = to_dataset(KERNEL, SLICE.parent)
    assert ds.scenario.extra["flux_method"] == "kernel" and ds.series["x_min"].values.shape == (8, 3, 9)
    t0 = ds.observations[:, 0] == 0.0
    first = ds.observations[t0 & (ds.observations[:, 1] < ds.scenario.domain["x"][0] + 0.2)]
    edge = ds.series["x_min"].values[0, 0]
    assert abs(edge.mean() - first[:, 3].mean()) < 0.5 * first[:, 3].mean() + 0.02


def test_kernel_converter_refuses_too_few_pedestrians(tmp_path):
    with pytest.raises(DataError, match="only 1 pedestrians inside data.box .* too few for density fields"):
        to_dataset({**KERNEL, "run": _walker(tmp_path).name, "frames": None}, tmp_path)


@pytest.mark.parametrize("content,change,match", [
    ("", {}, "the file is empty"),
    ("1 800 10\n1 801 10\n", {}, "not a trajectory file with columns 'id frame x y z'"),
    ("1 800 10 20 170\n1 801 10 21 170\n", {}, "give fewer than two time slices"),
    ("1 800 10 20 170\n2 800 50 20 170\n", {}, "fewer than two frames"),
    ("1 800 10 20 170\n1 800 10 20 170\n1 801 10 26 170\n", {}, "pedestrian 1 appears twice in frame 800"),
    (None, {"unit": "m"}, "implausible for pedestrians; check data.unit"),
    (None, {"fps": 1600}, "implausible for pedestrians; check data.unit"),
    (None, {"walking_direction": "down"}, "data.walking_direction = 'down' is not one of"),
    (None, {"box": {"x": [1.0, 1.0], "y": [-4, 4]}}, "has zero or negative extent"),
    (None, {"box": {"x": [10.0, 11.0], "y": [-4, 4]}}, "no pedestrian inside data.box"),
    (None, {"rho_max": 0.5}, "above data.rho_max = 0.5; raise data.rho_max"),
    (None, {"unit": "inch"}, "data.unit = 'inch' is not a unit"),
])
def test_bad_trajectory_files_get_one_sentence(tmp_path, content, change, match):
    if content is None:
        p = _walker(tmp_path)
    else:
        p = tmp_path / "bad.txt"
        p.write_text(content)
    cfg = dict(BASE, run=p.name, frames=None, **change)
    with pytest.raises(DataError, match=match) as e:
        to_dataset(cfg, tmp_path)
    assert "\n" not in str(e.value)


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_token = st.one_of(st.integers(-5, 2000).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.sampled_from(["#", "x", "", "1e400", "nan", "-", "id", "frame"]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.lists(_token, min_size=0, max_size=7), min_size=0, max_size=12))
def test_random_trajectory_files_never_crash(tmp_path, rows):
    p = tmp_path / "random.txt"
    p.write_text("\n".join(" ".join(r) for r in rows) + "\n")
    try:
        tr = load(p, "cm", 16)
    except DataError as e:
        assert "\n" not in str(e) and str(p) in str(e)
        return
    assert len(tr.data.data) >= 2


def test_steady_window_finds_the_plateau_of_the_occupancy():
    """Filling (frames 0-99), a plateau of 20 pedestrians (100-299), emptying (300-399): at least
    10 pedestrians from frame 50 to 350 (301 frames), less int(0.1 * 301) = 30 at each end, counted
    from the file's first frame (1000)."""
    import pandas as pd

    from crowd_pinn.data.trajectories import steady_window
    rows = []
    for f in range(400):
        n = min(f, 100) // 5 if f < 300 else max(0, (400 - f) // 5)
        rows += [(i, 1000 + f, 0.5, 0.1 * i - 1.0) for i in range(n)]
    df = pd.DataFrame(rows, columns=["id", "frame", "x", "y"])
    lo, hi = steady_window(df, {"x": [0, 1], "y": [-4, 4]})
    assert (lo, hi) == (1080, 1320)
    with pytest.raises(DataError, match="no pedestrian is ever inside data.box"):
        steady_window(df, {"x": [5, 6], "y": [-4, 4]})


def test_several_runs_are_the_forecast_s_and_the_pinn_says_so():
    from crowd_pinn.core.errors import ConfigError
    from crowd_pinn.training.build import load_data

    with pytest.raises(ConfigError, match="data.runs = .*crowd-pinn-forecast's .*the PINN fits the one run data.run"):
        load_data({"data": {**BASE, "runs": ["uo-180-180-095.txt"]}}, 0)


def test_the_open_side_series_is_the_kernel_on_the_side_line_by_hand():
    """Two pedestrians near the entrance of a 1.8 m corridor, walls at y = 0 and 1.8: the x_min
    series is, at each position along the side, the hand-written sum of their Gaussians and of their
    mirror images across both walls (density), and the same sum weighted by vx over it (velocity),
    to round-off; one of them stands outside the box and still counts."""
    from crowd_pinn.data.kernel import kernel_fields

    sigma, x0, width = 0.42, 0.0, 1.8
    people = [(-0.3, 0.5, 1.2, 0.1), (0.4, 1.5, 0.8, -0.2)]  # px, py, vx, vy: one outside the box
    frame = (0, np.array([p[0] for p in people]), np.array([p[1] for p in people]),
             np.array([p[2] for p in people]), np.array([p[3] for p in people]))
    x, y = np.array([0.1, 0.3, 0.5]), np.array([0.3, 0.9, 1.5])
    kf = kernel_fields([frame], 16.0, 1, x, y, ((x0, 8.0), (0.0, width)), sigma, walls=((1, 0.0), (1, width)),
                       open_sides=("x_min",), min_density=1e-9)
    s, density, vx, _ = kf.sides["x_min"]

    def gauss(dx, dy):
        return np.exp(-(dx ** 2 + dy ** 2) / (2 * sigma ** 2)) / (2 * np.pi * sigma ** 2)
    for j, yj in enumerate(y):
        weights = [gauss(x0 - px, yj - py) + gauss(x0 - px, yj + py) + gauss(x0 - px, yj - (2 * width - py))
                   for px, py, _, _ in people]  # the pedestrian and its images across y = 0 and y = 1.8
        assert s[j] == yj
        assert density[0, j] == pytest.approx(sum(weights), rel=1e-12)
        assert vx[0, j] == pytest.approx(sum(w * p[2] for w, p in zip(weights, people)) / sum(weights), rel=1e-12)
