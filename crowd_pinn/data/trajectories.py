"""Measured pedestrian trajectories to the data-set format, with PedPy (the Jülich group's analysis
library) for loading, the walkable area, individual velocities and the density and velocity
profiles on a grid.

For each time slice of ``slice_frames`` frames inside ``frames`` (the analysed window), on square
cells of ``grid_size`` metres over the measurement box:

    rho(x, y, t)  = density profile / rho_max          (PedPy, classic or Gaussian)
    v(x, y, t)    = velocity profile, each component    (PedPy's speed profile of v_x and of v_y)

then rotated so that the walking direction becomes +x: p' = (d . p, d_perp . p) with d the unit
walking direction in file coordinates and d_perp = (-d_y, d_x); velocities rotate alike. Cells that
no pedestrian reaches within the kernel (velocity undefined) give no observation. The first slice
is also written as the initial state.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crowd_pinn.data.dataset import Dataset, Scenario
from crowd_pinn.core.errors import DataError

__all__ = ["BOUNDARY_DATA", "DIRECTIONS", "FLUX_METHODS", "FORMATS", "check_contains", "file_walkable_area",
           "trajectory_format", "walking_direction_of", "UNITS", "Trajectories", "analysed_frames", "crossings", "fields", "kernel_slices",
           "kernel_table", "load", "profile_table", "rotated_states", "rotation", "sensor_reach", "sensor_sides", "side_series", "steady_window", "to_dataset"]

DIRECTIONS = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}
UNITS = ("cm", "m")


@dataclass
class Trajectories:
    """PedPy trajectory data with where they came from."""
    data: object        # pedpy.TrajectoryData
    path: Path
    fps: float


def _fail(path, msg):
    raise DataError(f"{path}: {msg}")


# trajectory formats PedPy 1.5 reads (data.format), and the extension each is guessed from
FORMATS = {"txt": ".txt", "jupedsim_sqlite": ".sqlite", "ped_data_archive_hdf5": ".h5", "vadere": ".traj",
           "pathfinder_csv": None, "pathfinder_json": ".json", "crowdit": None, "viswalk": None}
GUESSED = {".txt": "txt", ".sqlite": "jupedsim_sqlite", ".h5": "ped_data_archive_hdf5",
           ".hdf5": "ped_data_archive_hdf5", ".traj": "vadere", ".json": "pathfinder_json"}
AREAS = {"jupedsim_sqlite": "load_walkable_area_from_jupedsim_sqlite",
         "ped_data_archive_hdf5": "load_walkable_area_from_ped_data_archive_hdf5"}  # formats that carry one


def trajectory_format(path: Path, fmt: str | None) -> str:
    """data.format, or the format the file's extension names (auto)."""
    if fmt in (None, "auto"):
        guess = GUESSED.get(path.suffix.lower())
        if guess is None:
            _fail(path, f"data.format is auto but the extension '{path.suffix}' names no format; set data.format to "
                        f"one of {', '.join(FORMATS)}")
        return guess
    if fmt not in FORMATS:
        raise DataError(f"data.format = '{fmt}' is not one of auto, {', '.join(FORMATS)}")
    return fmt


def read_pedpy(path: Path, fmt: str, unit: str | None, fps: float | None):
    """The file through PedPy's own loader for ``fmt``; a text file takes data.unit and data.fps
    where its header gives none (and must agree where it does)."""
    import pedpy
    from pedpy import TrajectoryUnit

    if fmt == "txt":
        default_unit = None if unit is None else TrajectoryUnit.CENTIMETER if unit == "cm" else TrajectoryUnit.METER
        return pedpy.load_trajectory_from_txt(trajectory_file=path, default_frame_rate=float(fps) if fps else None,
                                              default_unit=default_unit)
    if fmt == "vadere":
        if not fps:
            _fail(path, "a Vadere trajectory file carries no frame rate; set data.fps")
        return pedpy.load_trajectory_from_vadere(trajectory_file=path, frame_rate=float(fps))
    return getattr(pedpy, f"load_trajectory_from_{fmt}")(trajectory_file=path)


def pedpy_reason(path: Path, fmt: str, error: Exception) -> str:
    """One sentence for a file PedPy could not read, with what to set."""
    text = " ".join(str(error).split())
    if "Frame rate is needed" in text:
        return f"{path}: the file's header gives no frame rate and data.fps is not set; set data.fps (frames per second)"
    if "Unit is needed" in text:
        return f"{path}: the file's header gives no unit and data.unit is not set; set data.unit to cm or m"
    if "seems to differ" in text:
        return (f"{path}: data.unit or data.fps disagrees with the file's header ({text[:160]}); set them to the "
                "header's values or to null")
    reason = text[:200] if text else type(error).__name__
    shape = "with columns 'id frame x y z'" if fmt == "txt" else f"in the {fmt} format"
    return f"{path}: not a trajectory file {shape} ({reason}); check the file or data.format"


def load(path, unit: str | None, fps: float | None, fmt: str | None = "txt") -> Trajectories:
    """Read a trajectory file with PedPy (``fmt``: data.format, see FORMATS; auto by extension);
    check units and frame rate through the walking speeds they imply."""
    path = Path(path)
    if unit is not None and unit not in UNITS:
        raise DataError(f"data.unit = '{unit}' is not a unit; use one of {', '.join(UNITS)} (or null: from the header)")
    if not path.is_file():
        _fail(path, "no such trajectory file; set data.root and data.run to an existing file")
    if path.stat().st_size == 0:
        _fail(path, "the file is empty; pass a trajectory file with rows 'id frame x y z'")
    fmt = trajectory_format(path, fmt)
    try:
        traj = read_pedpy(path, fmt, unit, fps)
    except DataError:
        raise
    except Exception as e:  # PedPy's own messages are long; keep its reason
        raise DataError(pedpy_reason(path, fmt, e)) from None
    df = traj.data
    if len(df) < 2 or df["frame"].nunique() < 2:
        _fail(path, "holds fewer than two frames; the dynamics need a time series")
    if df.duplicated(["id", "frame"]).any():
        row = int(np.flatnonzero(df.duplicated(["id", "frame"]).to_numpy())[0])
        _fail(path, f"pedestrian {int(df['id'].iloc[row])} appears twice in frame {int(df['frame'].iloc[row])}; "
                    "remove the repeated rows")
    if not np.isfinite(df[["x", "y"]].to_numpy()).all():
        _fail(path, "has NaN or infinite coordinates; remove those rows")
    speed = _median_speed(df, traj.frame_rate)
    if speed > 4.0:
        _fail(path, f"implies a median walking speed of {speed:.3g} m/s, implausible for pedestrians; "
                    f"check data.unit (now '{unit or 'from the file'}'; 'cm' divides by 100) and data.fps (now "
                    f"{traj.frame_rate:g})")
    if speed < 0.02:
        _fail(path, f"implies a median walking speed of {speed:.3g} m/s; check data.unit (now '{unit or 'from the file'}') "
                    f"and data.fps (now {traj.frame_rate:g})")
    jumps = _jump_share(df, traj.frame_rate)
    if jumps > 0.01:  # the median is plausible, yet some rows jump: two units (or ids) in one file
        _fail(path, f"{100 * jumps:.1f} % of the frame-to-frame steps imply more than 10 m/s while the median speed is "
                    f"{speed:.3g} m/s: the file mixes units or pedestrians; write all rows in one unit (data.unit)")
    return Trajectories(traj, path, float(traj.frame_rate))


def _steps(df, fps):
    """Each pedestrian's frame-to-frame speeds (m/s)."""
    d = df.sort_values(["id", "frame"])
    same = d["id"].to_numpy()[1:] == d["id"].to_numpy()[:-1]
    step = np.diff(d["frame"].to_numpy())[same]
    dist = np.hypot(np.diff(d["x"].to_numpy()), np.diff(d["y"].to_numpy()))[same]
    ok = step > 0
    return dist[ok] / step[ok] * fps


def _jump_share(df, fps) -> float:
    speeds = _steps(df, fps)
    return float(np.mean(speeds > 10.0)) if speeds.size else 0.0


def _median_speed(df, fps):
    speeds = _steps(df, fps)
    return float(np.median(speeds)) if speeds.size else 0.0


def walking_direction_of(tr: Trajectories) -> str:
    """data.walking_direction = auto: the axis and sign of the pedestrians' mean displacement."""
    d = tr.data.data.sort_values(["id", "frame"]).groupby("id")
    shift = (d[["x", "y"]].last() - d[["x", "y"]].first()).mean().to_numpy()
    if not np.hypot(*shift) > 0.5:
        _fail(tr.path, f"the pedestrians' mean displacement is {np.hypot(*shift):.2f} m, too little to read the "
                       "walking direction from; set data.walking_direction to +x, -x, +y or -y")
    axis = int(np.argmax(np.abs(shift)))
    return ("+" if shift[axis] > 0 else "-") + "xy"[axis]


def file_walkable_area(tr: Trajectories, fmt: str | None):
    """The walkable area stored in the trajectory file itself (JuPedSim SQLite, the archive's
    HDF5), as a shapely polygon; None for formats without one."""
    import pedpy

    fmt = trajectory_format(tr.path, fmt)
    if fmt not in AREAS:
        return None
    try:
        return getattr(pedpy, AREAS[fmt])(trajectory_file=tr.path).polygon
    except Exception as e:
        _fail(tr.path, f"its walkable area could not be read ({' '.join(str(e).split())[:160]}); set data.walkable_area")


def check_contains(tr: Trajectories, area, margin: float = 0.2, share: float = 0.95) -> None:
    """Refuse a walkable area that does not hold the trajectories (another frame or unit)."""
    from shapely import contains_xy

    df = tr.data.data
    inside = float(np.mean(contains_xy(area.buffer(margin), df["x"].to_numpy(), df["y"].to_numpy())))
    if inside < share:
        x0, y0, x1, y1 = area.bounds
        _fail(tr.path, f"only {100 * inside:.0f} % of the positions lie inside the walkable area (bounds x {x0:.2f} to "
                       f"{x1:.2f}, y {y0:.2f} to {y1:.2f} m); the polygon and the trajectories are in different "
                       "coordinates or units: check data.walkable_area, data.geometry and data.unit")


def rotation(direction: str) -> np.ndarray:
    """R with R @ d = (1, 0): rows d and d_perp."""
    if direction not in DIRECTIONS:
        raise DataError(f"data.walking_direction = '{direction}' is not one of {', '.join(DIRECTIONS)}")
    dx, dy = DIRECTIONS[direction]
    return np.array([[dx, dy], [-dy, dx]])


def steady_window(df, box, share: float = 0.5, trim: float = 0.1) -> tuple[int, int]:
    """The steady-state frames (data.frames = steady): the longest run of consecutive frames in
    which the number of pedestrians inside ``box`` is at least ``share`` of its maximum, less
    ``trim`` of its length at each end (the filling and emptying transients)."""
    (x0, x1), (y0, y1) = box["x"], box["y"]
    inside = (df.x > x0) & (df.x < x1) & (df.y > y0) & (df.y < y1)
    counts = df[inside].groupby("frame").size()
    if counts.empty:
        raise DataError(f"no pedestrian is ever inside data.box = {box}; check data.box (file coordinates, metres)")
    f0, f1 = int(df["frame"].min()), int(df["frame"].max())
    n = counts.reindex(range(f0, f1 + 1), fill_value=0).to_numpy()
    ok = n >= share * n.max()
    best, start = (0, 0), None
    for i, v in enumerate(np.append(ok, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    cut = int(trim * (best[1] - best[0]))
    return f0 + best[0] + cut, f0 + best[1] - 1 - cut


def fields(tr: Trajectories, box: dict, frames, slice_frames: int, grid_size: float, method: str,
           gaussian_width: float, frame_step: int, walkable=None):
    """Per time slice: (t, X, Y, density, vx, vy) on the cell centres of ``box`` (file coordinates);
    ``walkable`` (a shapely polygon) cuts the walls out of the box."""
    import pedpy

    (x0, x1), (y0, y1) = box["x"], box["y"]
    if not (x1 > x0 and y1 > y0):
        raise DataError(f"data.box = {box} has zero or negative extent; give x: [x0, x1] and y: [y0, y1] with x1 > x0")
    if walkable is None:
        area = pedpy.WalkableArea([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    else:
        from shapely.geometry import box as sbox
        area = pedpy.WalkableArea(walkable.intersection(sbox(x0, y0, x1, y1)))
    df = tr.data.data
    f_lo, f_hi = analysed_frames(df, box, frames)
    vel = pedpy.compute_individual_speed(traj_data=tr.data, frame_step=int(frame_step), compute_velocity=True,
                                         speed_calculation=pedpy.SpeedCalculation.BORDER_SINGLE_SIDED)
    df = df.merge(vel, on=["id", "frame"])
    inside = (df.x > x0) & (df.x < x1) & (df.y > y0) & (df.y < y1) & (df.frame >= f_lo) & (df.frame <= f_hi)
    df = df[inside]
    if df.empty:
        raise DataError(f"{tr.path}: no pedestrian inside data.box = {box} in frames [{f_lo}, {f_hi}]; "
                        "check data.box (file coordinates, metres) and data.frames")
    if (f_hi - f_lo + 1) // slice_frames < 2:
        raise DataError(f"{tr.path}: frames [{f_lo}, {f_hi}] give fewer than two time slices of data.slice_frames = "
                        f"{slice_frames} frames; widen data.frames or lower data.slice_frames")
    dmethod = {"classic": pedpy.DensityMethod.CLASSIC, "gaussian": pedpy.DensityMethod.GAUSSIAN}.get(method)
    if dmethod is None:
        raise DataError(f"data.density_method = '{method}' is not one of classic, gaussian")
    nx = int(round((x1 - x0) / grid_size))
    ny = int(round((y1 - y0) / grid_size))
    xc = x0 + (np.arange(nx) + 0.5) * grid_size
    yc = y1 - (np.arange(ny) + 0.5) * grid_size  # PedPy's rows run from the top (max y) down
    X, Y = np.meshgrid(xc, yc)
    out = []
    for s in range(f_lo, f_hi + 1 - slice_frames + 1, slice_frames):
        part = df[(df.frame >= s) & (df.frame < s + slice_frames)]
        if part.empty:
            out.append(((s + 0.5 * slice_frames) / tr.fps, X, Y, np.zeros_like(X), np.full_like(X, np.nan),
                        np.full_like(X, np.nan)))
            continue
        kw = dict(walkable_area=area, grid_size=grid_size)
        dens = np.mean(pedpy.compute_density_profile(data=part, density_method=dmethod,
                                                     gaussian_width=gaussian_width, **kw), axis=0)
        comp = []
        for col in ("v_x", "v_y"):
            prof = pedpy.compute_speed_profile(data=part.assign(speed=part[col]), speed_method=pedpy.SpeedMethod.GAUSSIAN,
                                               gaussian_width=gaussian_width, **kw)
            comp.append(np.nanmean(np.stack(prof), axis=0) if len(prof) else np.full_like(X, np.nan))
        out.append(((s + 0.5 * slice_frames - 0.5) / tr.fps, X, Y, dens[:ny, :nx], comp[0][:ny, :nx], comp[1][:ny, :nx]))
    return out


FLUX_METHODS = ("kernel", "profiles")
# the boundary series along the open sides: door sensors on the side lines (data/doors.py), or the
# kernel fields evaluated on the side lines (they count pedestrians up to 4 sigma inside the box)
BOUNDARY_DATA = ("doors", "kernel")


def sensor_reach(cfg: dict, sensors: str) -> float:
    """How far inside the box (m) the boundary data see: 0 for door sensors, the kernel's 4 sigma."""
    from crowd_pinn.data.doors import DOOR_REACH_M
    from crowd_pinn.data.kernel import fwhm_to_sigma

    return DOOR_REACH_M if sensors == "doors" else 4.0 * fwhm_to_sigma(float(cfg.get("gaussian_width", 1.0)))


def analysed_frames(df, box, frames) -> tuple[int, int]:
    """The frame window ``data.frames`` names: steady, null (all) or [first, last]."""
    if frames == "steady":
        return steady_window(df, box)
    if frames is None:
        return int(df["frame"].min()), int(df["frame"].max())
    return tuple(map(int, frames))


def rotated_states(tr: Trajectories, R: np.ndarray, frame_step: int):
    """Every row with its individual velocity (PedPy), positions and velocities rotated by R:
    a frame-indexed table with columns frame, id, px, py, vx, vy (model coordinates)."""
    import pedpy

    vel = pedpy.compute_individual_speed(traj_data=tr.data, frame_step=int(frame_step), compute_velocity=True,
                                         speed_calculation=pedpy.SpeedCalculation.BORDER_SINGLE_SIDED)
    df = tr.data.data.merge(vel, on=["id", "frame"])
    P = R @ np.stack([df["x"].to_numpy(), df["y"].to_numpy()])
    V = R @ np.stack([df["v_x"].to_numpy(), df["v_y"].to_numpy()])
    return df[["frame", "id"]].assign(px=P[0], py=P[1], vx=V[0], vy=V[1])


def crossings(states, side: str, at: float) -> int:
    """How many pedestrians cross the line of ``side`` (x = at or y = at) in ``states``: the
    door sensor's crossings (data/doors.py), counted once per pedestrian."""
    from crowd_pinn.data.doors import crossing_events

    return int(crossing_events(states, side, at, 1.0)["id"].nunique())


def kernel_slices(tr, cfg, R, box_rot, boundaries, obstacles):
    """The converter's fields (data.flux_method = kernel): density and flux from one kernel
    (data/kernel.py), on the rotated box, with the series along the open sides."""
    from crowd_pinn.data.kernel import fwhm_to_sigma, kernel_fields
    from crowd_pinn.model import inside_boxes

    sigma = fwhm_to_sigma(float(cfg.get("gaussian_width", 1.0)))
    f_lo, f_hi = analysed_frames(tr.data.data, cfg["box"], cfg.get("frames"))
    states = rotated_states(tr, R, int(cfg.get("frame_step", 4)))
    (x0, x1), (y0, y1) = box_rot
    reach = 4 * sigma  # pedestrians this close to the box still feed its cells
    near = (states.px > x0 - reach) & (states.px < x1 + reach) & (states.py > y0 - reach) & (states.py < y1 + reach)
    states = states[near & (states.frame >= f_lo) & (states.frame <= f_hi)]
    slice_frames, grid_size = int(cfg["slice_frames"]), float(cfg["grid_size"])
    if (f_hi - f_lo + 1) // slice_frames < 2:
        raise DataError(f"{tr.path}: frames [{f_lo}, {f_hi}] give fewer than two time slices of data.slice_frames = "
                        f"{slice_frames} frames; widen data.frames or lower data.slice_frames")
    inside = (states.px > x0) & (states.px < x1) & (states.py > y0) & (states.py < y1)
    if states[inside]["id"].nunique() < int(cfg.get("min_pedestrians", 5)):
        raise DataError(f"{tr.path}: only {states[inside]['id'].nunique()} pedestrians inside data.box in frames "
                        f"[{f_lo}, {f_hi}], too few for density fields; widen data.frames or data.box")
    open_sides = [s for s in ("x_min", "x_max", "y_min", "y_max") if boundaries.get(s) == "open"]
    side_at = {"x_min": x0, "x_max": x1, "y_min": y0, "y_max": y1}
    walls = [(0 if s.startswith("x") else 1, side_at[s]) for s in side_at if boundaries.get(s) == "wall"]
    by_frame = dict(tuple(states.groupby("frame")))
    empty = np.zeros(0)
    frames = []
    for f in range(f_lo, f_hi + 1):
        part = by_frame.get(f)
        frames.append((f, *(empty,) * 4) if part is None else
                      (f, part.px.to_numpy(), part.py.to_numpy(), part.vx.to_numpy(), part.vy.to_numpy()))
    nx, ny = int(round((x1 - x0) / grid_size)), int(round((y1 - y0) / grid_size))
    xc = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    yc = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    kf = kernel_fields(frames, tr.fps, slice_frames, xc, yc, box_rot, sigma, walls, open_sides,
                       float(cfg.get("min_density", 0.05)))
    X, Y = np.meshgrid(xc, yc)
    solid = inside_boxes(X, Y, obstacles)
    counts = {s: crossings(states, s, side_at[s]) for s in open_sides}
    if "x_min" in counts and counts["x_min"] == 0:  # the walking direction is +x after the rotation
        raise DataError(f"{tr.path}: nobody crosses the entrance (the box's upstream side, x' = {x0:.2f} m after the "
                        f"rotation) in frames [{f_lo}, {f_hi}]; the box must lie across the flow: check data.box, "
                        "data.walking_direction and data.frames")
    if cfg.get("boundary_data", "doors") == "doors":
        window = (f_lo / tr.fps, (f_hi + 1) / tr.fps)
        kf.sides = sensor_sides(cfg, states, tr.fps, window, kf.times, box_rot, boundaries, open_sides, xc, yc)
    return kf, solid, counts


def sensor_sides(cfg, states, fps, window, times, box_rot, boundaries, open_sides, xc, yc) -> dict:
    """{open side: (s, density, vx, vy)} from door sensors on the side lines (data/doors.py), in
    the layout of KernelFields.sides: the boundary data see the lines' crossings only."""
    from crowd_pinn.data.doors import crossing_events, door_series

    (x0, x1), (y0, y1) = box_rot
    at = {"x_min": x0, "x_max": x1, "y_min": y0, "y_max": y1}
    out = {}
    for side in open_sides:
        on_x = side.startswith("x")
        s_cells, (lo, hi) = (yc, (y0, y1)) if on_x else (xc, (x0, x1))
        ends = ("y_min", "y_max") if on_x else ("x_min", "x_max")
        walls = tuple(w for w, end in zip((lo, hi), ends) if boundaries.get(end) == "wall")
        events = crossing_events(states, side, at[side], fps)
        events = events[(events.s >= lo) & (events.s <= hi) & (events.t >= window[0]) & (events.t <= window[1])]
        d = door_series(events, times, s_cells, window, walls, float(cfg.get("door_time_width", 1.0)),
                        float(cfg.get("door_line_width", 0.5)), float(cfg["v_max"]),
                        walking=1.0 if on_x else float(np.sign(events.sign.sum()) or 1.0))
        vx, vy = (d["vn"], d["vs"]) if on_x else (d["vs"], d["vn"])
        out[side] = (s_cells, d["density"], vx, vy)
    return out


def kernel_table(kf, solid, rho_max: float) -> np.ndarray:
    """Observation rows (t from the first slice, x, y, rho / rho_max, vx, vy) of the cells that
    carry a velocity, outside wall blocks."""
    X, Y = np.meshgrid(kf.x, kf.y)
    rows = []
    for k, t in enumerate(kf.times):
        keep = np.isfinite(kf.vx[k]) & ~solid
        rows.append(np.column_stack([np.full(keep.sum(), t - kf.times[0]), X[keep], Y[keep],
                                     kf.density[k][keep] / rho_max, kf.vx[k][keep], kf.vy[k][keep]]))
    return np.concatenate(rows)


def side_series(kf, rho_max: float, v_max: float) -> dict:
    """{open side: BoundarySeries} of the measured state along each open side; where nobody
    carries a velocity (density under data.min_density) it is the free walking velocity
    (v_max, 0), the model's equilibrium at rho -> 0 (the flux there is ~0 either way)."""
    from crowd_pinn.model import BoundarySeries

    out = {}
    for side, (s, density, vx, vy) in kf.sides.items():
        values = np.stack([density / rho_max, np.where(np.isfinite(vx), vx, v_max), np.where(np.isfinite(vy), vy, 0.0)],
                          axis=1)
        out[side] = BoundarySeries(kf.times - kf.times[0], s, values)
    return out


def profile_table(tr, cfg, R, walk):
    """The earlier converter (data.flux_method = profiles): PedPy's density and speed profiles."""
    slices = fields(tr, cfg["box"], cfg.get("frames"), int(cfg["slice_frames"]), float(cfg["grid_size"]),
                    cfg.get("density_method", "gaussian"), float(cfg.get("gaussian_width", 0.5)),
                    int(cfg.get("frame_step", 4)), walk)
    t0 = slices[0][0]
    rows = []
    for t, X, Y, dens, vx, vy in slices:
        P = R @ np.stack([X.ravel(), Y.ravel()])
        V = R @ np.stack([vx.ravel(), vy.ravel()])
        keep = np.isfinite(V).all(axis=0)
        rows.append(np.column_stack([np.full(keep.sum(), t - t0), P[0, keep], P[1, keep],
                                     dens.ravel()[keep] / float(cfg["rho_max"]), V[0, keep], V[1, keep]]))
    return np.concatenate(rows), len(slices), float(slices[-1][0] - t0)


def to_dataset(cfg: dict, root: Path | None = None) -> Dataset:
    """The data-set for ``cfg`` (a data=hermes_* config): observations, initial state, scenario and,
    with data.flux_method = kernel, the measured series along the open sides."""
    root = Path(root or cfg["root"])
    tr = load(root / cfg["run"], cfg.get("unit"), cfg.get("fps"), cfg.get("format", "txt"))
    direction = cfg.get("walking_direction") or "auto"
    if direction == "auto":
        direction = walking_direction_of(tr)
    R = rotation(direction)
    rho_max = float(cfg["rho_max"])
    if not rho_max > 0:
        raise DataError(f"data.rho_max must be positive (persons/m^2 at rho = 1), got {rho_max}")
    method = cfg.get("flux_method", "kernel")
    if method not in FLUX_METHODS:
        raise DataError(f"data.flux_method = '{method}' is not one of {', '.join(FLUX_METHODS)}")
    from crowd_pinn.data.geometry import box_layout, rotate_layout, walkable_area

    walk = walkable_area(cfg, root)
    if walk is None:
        walk = file_walkable_area(tr, cfg.get("format", "txt"))
    if walk is not None:
        check_contains(tr, walk)
    boundaries, obstacles, notes = dict(cfg.get("boundaries") or {}), [], []
    if walk is not None:  # walls and open ends from the geometry, then rotated with the data
        sides, rects = box_layout(walk, cfg["box"])
        boundaries, obstacles = rotate_layout(sides, rects, R)
        notes.append(f"geometry: sides {boundaries}, {len(obstacles)} wall block(s) inside the box")
    elif not boundaries:
        raise DataError("the trajectory data need data.boundaries, data.geometry (a JuPedSim file) or "
                        "data.walkable_area (a polygon) to know which sides are walls")
    corners = R @ np.array([[cfg["box"]["x"][0], cfg["box"]["x"][1]], [cfg["box"]["y"][0], cfg["box"]["y"][1]]])
    box_rot = ((float(corners[0].min()), float(corners[0].max())), (float(corners[1].min()), float(corners[1].max())))
    series, sensors = {}, cfg.get("boundary_data", "doors")
    if sensors not in BOUNDARY_DATA:
        raise DataError(f"data.boundary_data = '{sensors}' is not one of {', '.join(BOUNDARY_DATA)}")
    if method == "kernel":
        kf, solid, counts = kernel_slices(tr, cfg, R, box_rot, boundaries, obstacles)
        table, n_slices, t_end = kernel_table(kf, solid, rho_max), len(kf.times), float(kf.times[-1] - kf.times[0])
        series = side_series(kf, rho_max, float(cfg["v_max"]))
        notes.append("pedestrians crossing the open sides: " + ", ".join(f"{s} {n}" for s, n in counts.items()))
    else:
        table, n_slices, t_end = profile_table(tr, cfg, R, walk)
    if (table[:, 3] > 1).any():
        raise DataError(f"{tr.path}: the density reaches {table[:, 3].max() * rho_max:.3g} persons/m^2, above "
                        f"data.rho_max = {rho_max:g}; raise data.rho_max")
    domain = {"x": list(box_rot[0]), "y": list(box_rot[1]), "t": [0.0, t_end]}
    sc = Scenario(str(cfg["name"]), domain, float(cfg["v_max"]), (1.0, 0.0), boundaries, rho_max,
                  [tuple(map(tuple, r)) for r in obstacles],
                  None, {"source": str(tr.path), "frames": cfg.get("frames"), "grid_size": cfg["grid_size"],
                         "slice_frames": cfg["slice_frames"], "flux_method": method,
                         "density_method": cfg.get("density_method", "gaussian"),
                         "gaussian_width": cfg.get("gaussian_width", 0.5), "walking_direction": direction,
                         "boundary_data": sensors, "sensor_reach_m": sensor_reach(cfg, sensors)})
    initial = table[table[:, 0] == 0.0]
    return Dataset(sc, table, None, initial, [f"converted {tr.path.name} ({method}): {n_slices} time slices, "
                                               f"{len(table)} observations"] + notes, series)
