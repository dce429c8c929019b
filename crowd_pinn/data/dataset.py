"""The data-set format: a directory with ``observations.csv`` and ``scenario.yaml``.

observations.csv: header ``t,x,y,rho,vx,vy`` (s, m, m, normalized density, m/s, m/s).
scenario.yaml:   name, domain {x: [x0, x1], y: [y0, y1], t: [t0, t1]}, v_max, v0 [v0x, v0y],
                 boundaries {x_min, x_max, y_min, y_max: open|wall}; optional rho_max, obstacles
                 (list of [[xa, xb], [ya, yb]]), truth {alpha, c, ...} and provenance.
Optional files written by the simulator: ``heldout.csv`` (never used in training) and
``initial.csv`` (the state at t0, same columns). Reading validates everything and raises
:class:`DataError` with one sentence naming the file, the field and the fix.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from crowd_pinn.core.errors import DataError
from crowd_pinn.core.owned_dir import MANIFEST, OwnedDir, owned_files
from crowd_pinn.model import BOUNDARY_KINDS, SIDES, BoundarySeries, get_boundary

__all__ = ["COLUMNS", "SERIES_COLUMNS", "Dataset", "Scenario", "parse_scenario", "read_dataset", "read_table", "read_series", "series_file", "write_dataset", "write_series", "write_table"]

COLUMNS = ("t", "x", "y", "rho", "vx", "vy")


@dataclass
class Scenario:
    name: str
    domain: dict  # {"x": (x0, x1), "y": (y0, y1), "t": (t0, t1)}
    v_max: float
    v0: tuple[float, float]
    boundaries: dict
    rho_max: float | None = None
    obstacles: list = field(default_factory=list)
    truth: dict | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = {"name": self.name, "domain": {k: [float(a), float(b)] for k, (a, b) in self.domain.items()},
             "v_max": float(self.v_max), "v0": [float(v) for v in self.v0], "boundaries": dict(self.boundaries)}
        if self.rho_max is not None:
            d["rho_max"] = float(self.rho_max)
        if self.obstacles:
            d["obstacles"] = [[[float(a) for a in r[0]], [float(a) for a in r[1]]] for r in self.obstacles]
        if self.truth:
            d["truth"] = {k: float(v) for k, v in self.truth.items()}
        d.update(self.extra)
        return d


@dataclass
class Dataset:
    scenario: Scenario
    observations: np.ndarray  # (N, 6) in COLUMNS order
    heldout: np.ndarray | None = None
    initial: np.ndarray | None = None  # (M, 6) state at t0
    notes: list[str] = field(default_factory=list)
    series: dict = field(default_factory=dict)  # {side: BoundarySeries} for sides fed by measurements


SERIES_COLUMNS = ("t", "s", "rho", "vx", "vy")


def series_file(side: str) -> str:
    return f"boundary_{side}.csv"


def read_series(path: Path) -> BoundarySeries:
    """boundary_<side>.csv: columns t, s (position along the side), rho, vx, vy, on a full grid of
    times x positions (every time has every position). A gap, a NaN or a bad header is one
    sentence naming the file."""
    if not path.exists():
        raise DataError(f"{path}: file not found; a side of kind inflow needs its measured series there "
                        f"(columns {', '.join(SERIES_COLUMNS)})")
    lines = path.read_text(encoding="utf-8-sig").splitlines()
    if not lines or [h.strip() for h in lines[0].split(",")] != list(SERIES_COLUMNS):
        raise DataError(f"{path}: the header must be {','.join(SERIES_COLUMNS)}; fix the first line")
    try:
        rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:] if line.strip()], float)
    except ValueError:
        raise DataError(f"{path}: a value is not a number; every value must be numeric") from None
    if rows.ndim != 2 or rows.shape[1:] != (5,) or len(rows) == 0:
        raise DataError(f"{path}: needs rows of 5 values ({', '.join(SERIES_COLUMNS)})")
    if not np.isfinite(rows).all():
        raise DataError(f"{path}: holds NaN or infinite values; fill or drop those samples (a sensor gap "
                        "must be interpolated before the data can drive the boundary)")
    times, positions = np.unique(rows[:, 0]), np.unique(rows[:, 1])
    if len(rows) != len(times) * len(positions):
        raise DataError(f"{path}: {len(rows)} rows for {len(times)} times x {len(positions)} positions; the "
                        "series has gaps (every time needs a row at every position)")
    order = np.lexsort((rows[:, 1], rows[:, 0]))
    values = rows[order, 2:].reshape(len(times), len(positions), 3).transpose(0, 2, 1)
    return BoundarySeries(times, positions, values)


def write_series(path: Path, series: BoundarySeries) -> None:
    T, S = np.meshgrid(series.times, series.s, indexing="ij")
    rows = np.column_stack([T.ravel(), S.ravel(), series.values.transpose(0, 2, 1).reshape(-1, 3)])
    np.savetxt(path, rows, delimiter=",", header=",".join(SERIES_COLUMNS), comments="", fmt="%.10g")


# ---------------------------------------------------------------- validation helpers
def _num(value, file, key, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DataError(f"{file}: '{key}' must be a finite number, got {value!r}; fix that key")
    if positive and value <= 0:
        raise DataError(f"{file}: '{key}' must be positive, got {value!r}; fix that key")
    return float(value)


def _interval(value, file, key):
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise DataError(f"{file}: '{key}' must be a list [min, max], got {value!r}; write it as [a, b] with a < b")
    a, b = (_num(v, file, key) for v in value)
    if not b > a:
        raise DataError(f"{file}: '{key}' = [{a}, {b}] has zero or negative extent; write it as [a, b] with a < b")
    return (a, b)


def parse_scenario(raw, file="scenario.yaml") -> Scenario:
    if not isinstance(raw, dict):
        raise DataError(f"{file}: the file must hold a mapping with keys name, domain, v_max, v0, boundaries")
    for key in ("name", "domain", "v_max", "v0", "boundaries"):
        if key not in raw:
            raise DataError(f"{file}: the key '{key}' is missing; add it (see the data-set format in the README)")
    dom = raw["domain"]
    if not isinstance(dom, dict) or set(dom) != {"x", "y", "t"}:
        raise DataError(f"{file}: 'domain' must have exactly the keys x, y, t, got {dom!r}; "
                        f"write domain: {{x: [x0, x1], y: [y0, y1], t: [t0, t1]}}")
    domain = {k: _interval(dom[k], file, f"domain.{k}") for k in ("x", "y", "t")}
    v_max = _num(raw["v_max"], file, "v_max", positive=True)
    v0 = raw["v0"]
    if not isinstance(v0, (list, tuple)) or len(v0) != 2:
        raise DataError(f"{file}: 'v0' must be a list [v0x, v0y], got {v0!r}; give a unit direction")
    v0 = tuple(_num(v, file, "v0") for v in v0)
    norm = math.hypot(*v0)
    if abs(norm - 1.0) > 1e-6:
        raise DataError(f"{file}: 'v0' = {list(v0)} has length {norm:.4g}, not 1; give a unit direction "
                        f"(for example [{v0[0] / norm:.4g}, {v0[1] / norm:.4g}])" if norm > 0 else
                        f"{file}: 'v0' is the zero vector; give a unit direction such as [1, 0]")
    bnd = raw["boundaries"]
    if not isinstance(bnd, dict):
        raise DataError(f"{file}: 'boundaries' must map x_min, x_max, y_min, y_max to a boundary kind ({', '.join(BOUNDARY_KINDS.names())})")
    for side in SIDES:
        if side not in bnd:
            raise DataError(f"{file}: 'boundaries.{side}' is missing; set it to one of {', '.join(BOUNDARY_KINDS.names())}")
        if bnd[side] not in BOUNDARY_KINDS.names():
            raise DataError(f"{file}: 'boundaries.{side}' = {bnd[side]!r} is not a boundary type; "
                            f"use one of {', '.join(BOUNDARY_KINDS.names())}")
    unknown = set(bnd) - set(SIDES)
    if unknown:
        raise DataError(f"{file}: 'boundaries' has unknown sides {sorted(unknown)}; valid: {', '.join(SIDES)}")
    rho_max = raw.get("rho_max")
    if rho_max is not None:
        rho_max = _num(rho_max, file, "rho_max", positive=True)
    obstacles = []
    raw_obst = raw.get("obstacles") or []
    if not isinstance(raw_obst, list):
        raise DataError(f"{file}: 'obstacles' must be a list of rectangles [[xa, xb], [ya, yb]], got {raw_obst!r}")
    for i, rect in enumerate(raw_obst):
        if not isinstance(rect, (list, tuple)) or len(rect) != 2:
            raise DataError(f"{file}: 'obstacles[{i}]' must be [[xa, xb], [ya, yb]], got {rect!r}")
        obstacles.append((_interval(rect[0], file, f"obstacles[{i}].x"), _interval(rect[1], file, f"obstacles[{i}].y")))
    truth = raw.get("truth")
    if truth is not None:
        if not isinstance(truth, dict):
            raise DataError(f"{file}: 'truth' must map parameter names to numbers, got {truth!r}")
        truth = {k: _num(v, file, f"truth.{k}", positive=True) for k, v in truth.items()}
    known = {"name", "domain", "v_max", "v0", "boundaries", "rho_max", "obstacles", "truth"}
    extra = {k: v for k, v in raw.items() if k not in known}
    return Scenario(str(raw["name"]), domain, v_max, v0, dict(bnd), rho_max, obstacles, truth, extra)


def read_table(path: Path, scenario: Scenario | None = None, min_rows: int = 1) -> np.ndarray:
    """Read and validate one observation CSV; returns (N, 6) float64 in COLUMNS order."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # spreadsheets' "CSV UTF-8" starts with a byte-order mark
    except FileNotFoundError:
        raise DataError(f"{path}: file not found; a data set needs observations.csv and scenario.yaml") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a UTF-8 text file; write it as CSV with header {','.join(COLUMNS)}") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise DataError(f"{path}: the file is empty; write a header {','.join(COLUMNS)} and one row per observation")
    if ";" in lines[0] and "," not in lines[0]:
        raise DataError(f"{path}: the file uses ';' to separate columns; columns must be separated by ',' "
                        f"(save it as CSV with ',' as the separator and '.' as the decimal mark)")
    header = [h.strip() for h in lines[0].split(",")]
    if all(_is_number(h) for h in header):
        raise DataError(f"{path}: the first line has no header; add the header line {','.join(COLUMNS)}")
    missing = [c for c in COLUMNS if c not in header]
    extra = [h for h in header if h not in COLUMNS]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)}; the header must be {','.join(COLUMNS)}")
    if extra:
        raise DataError(f"{path}: unexpected column(s) {', '.join(extra)}; the header must be {','.join(COLUMNS)}")
    if len(set(header)) != len(header):
        raise DataError(f"{path}: duplicated column names in the header; the header must be {','.join(COLUMNS)}")
    order = [header.index(c) for c in COLUMNS]
    rows = []
    for lineno, ln in enumerate(lines[1:], start=2):
        cells = ln.split(",")
        if len(cells) != len(header):
            raise DataError(f"{path}: line {lineno} has {len(cells)} fields, the header has {len(header)}; fix that row")
        try:
            vals = [float(cells[i]) for i in order]
        except ValueError:
            bad = next(COLUMNS[k] for k, i in enumerate(order) if not _is_number(cells[i]))
            raise DataError(f"{path}: line {lineno}, column '{bad}' is not a number; fix or remove that row") from None
        rows.append(vals)
    if len(rows) < min_rows:
        raise DataError(f"{path}: {len(rows)} data row(s), at least {min_rows} needed; add observations")
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    bad = ~np.isfinite(a)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: line {r + 2}, column '{COLUMNS[c]}' is NaN or infinite; remove or fill that row")
    rho = a[:, 3]
    if (rho < 0).any():
        r = int(np.argmax(rho < 0))
        raise DataError(f"{path}: line {r + 2}, column 'rho' is negative ({rho[r]:g}); density must lie in [0, 1]")
    if (rho > 1).any():
        r = int(np.argmax(rho > 1))
        raise DataError(f"{path}: line {r + 2}, column 'rho' = {rho[r]:g} is above 1; density must be normalized: "
                        f"divide persons/m^2 by rho_max and record rho_max in scenario.yaml")
    _, first = np.unique(a[:, :3], axis=0, return_index=True)
    if len(first) != len(a):
        dup = sorted(set(range(len(a))) - set(first.tolist()))[0]
        raise DataError(f"{path}: line {dup + 2} repeats the (t, x, y) of an earlier row; remove duplicated rows")
    if scenario is not None:
        for k, col in ((0, "t"), (1, "x"), (2, "y")):
            lo, hi = scenario.domain[col]
            tol = 1e-9 * max(1.0, abs(hi - lo))
            out = (a[:, k] < lo - tol) | (a[:, k] > hi + tol)
            if out.any():
                r = int(np.argmax(out))
                raise DataError(f"{path}: line {r + 2}, column '{col}' = {a[r, k]:g} lies outside domain.{col} "
                                f"= [{lo:g}, {hi:g}] of scenario.yaml; drop the row or widen the domain")
    return a


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def read_dataset(path, require_dynamics: bool = True) -> Dataset:
    d = Path(path)
    if not d.is_dir():
        raise DataError(f"{d}: data.path is not a directory; point data.path at a folder holding "
                        f"observations.csv and scenario.yaml")
    sfile = d / "scenario.yaml"
    if not sfile.exists():
        raise DataError(f"{sfile}: file not found; a data set needs observations.csv and scenario.yaml")
    try:
        raw = yaml.safe_load(sfile.read_text(encoding="utf-8-sig"))
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise DataError(f"{sfile}: not valid YAML ({str(e).splitlines()[0]}); fix the syntax") from None
    scenario = parse_scenario(raw, str(sfile))
    obs = read_table(d / "observations.csv", scenario)
    if require_dynamics and len(np.unique(obs[:, 0])) < 2:
        raise DataError(f"{d / 'observations.csv'}: all observations are at a single time; identification of "
                        f"the dynamics needs at least two time slices")
    ds = Dataset(scenario, obs)
    if (d / "heldout.csv").exists():
        ds.heldout = read_table(d / "heldout.csv", scenario)
    if (d / "initial.csv").exists():
        ds.initial = read_table(d / "initial.csv", scenario)
    for side, kind in scenario.boundaries.items():  # required by a kind fed by a series; kept where measured
        if get_boundary(kind).needs_series or (d / series_file(side)).exists():
            ds.series[side] = read_series(d / series_file(side))
    return ds


def write_table(path: Path, a: np.ndarray) -> None:
    np.savetxt(path, a, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.10g")


def write_dataset(path, ds: Dataset, replace: bool = True, extra: dict | None = None,
                  command: str = "crowd_pinn", key: str = "+out") -> Path:
    """Write ``ds`` (and ``extra``: {file name: writer(path)}) to the directory ``path``.

    A new directory is built as a temporary sibling and renamed into place, so no reader ever sees
    half a data set; with ``replace=False`` (a cache filled by parallel jobs) a directory that
    appeared meanwhile is kept and ours dropped. An existing directory is written only when it is
    empty or crowd_pinn wrote it (:mod:`crowd_pinn.owned_dir`): then exactly the files it wrote
    before are replaced, and a directory with anyone else's files is refused before anything is
    written."""
    d = Path(path)
    files = {"observations.csv": lambda p: write_table(p, ds.observations)}
    if ds.heldout is not None:
        files["heldout.csv"] = lambda p: write_table(p, ds.heldout)
    if ds.initial is not None:
        files["initial.csv"] = lambda p: write_table(p, ds.initial)
    for side, series in ds.series.items():
        files[series_file(side)] = lambda p, series=series: write_series(p, series)
    files["scenario.yaml"] = lambda p: p.write_text(yaml.safe_dump(ds.scenario.to_dict(), sort_keys=False))
    files.update(extra or {})
    if d.exists():
        if not replace:
            return d
        return _write_files(OwnedDir(d, command, key), files)
    d.parent.mkdir(parents=True, exist_ok=True)
    tmp = d.parent / f".{d.name}.tmp-{os.getpid()}-{np.random.default_rng().integers(1 << 30)}"
    _write_files(OwnedDir(tmp, command, key), files)
    try:
        tmp.rename(d)  # atomic; fails when another writer put a non-empty copy there first
    except OSError:
        for name in owned_files(tmp) or []:  # remove our own temporary copy, file by file
            (tmp / name).unlink(missing_ok=True)
        (tmp / MANIFEST).unlink(missing_ok=True)
        tmp.rmdir()
        if replace:
            return write_dataset(d, ds, replace, extra, command, key)
    return d


def _write_files(owned: OwnedDir, files: dict) -> Path:
    for name, writer in files.items():
        owned.write(name, writer)
    return owned.close()
