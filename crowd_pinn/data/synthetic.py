"""Synthetic scenarios: initial state, forward solve, refinement check, sampled data set, cache.

A scenario config (``conf/data/synthetic.yaml``) declares the domain, the known constants, the
true parameters and the initial state. The solver runs at ``grid: [nx, ny]`` and again at
``[2 nx, 2 ny]``; the RMS difference of (rho, vx, vy) between the two is recorded in
scenario.yaml (``refinement``) with a warning above ``refinement_tol``. Observations are drawn at
random space-time points from the n-cell solution (bilinear in space, linear in time).
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np
import torch

from crowd_pinn.data.dataset import Dataset, Scenario, read_dataset, write_dataset
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.model import CrowdModel, equilibrium_speed
from crowd_pinn.solver import FiniteVolumeSolver, Grid, Solution, direction_field, grid_field, refinement_difference
from crowd_pinn.model import inside_boxes
from crowd_pinn.data.unmodelled import smooth_box, unmodelled_forcing

__all__ = ["cache_key", "default_cache_dir", "generate", "generate_with_solution", "initial_state", "load_or_generate", "scenario_model", "simulate", "slow_zones"]

log = logging.getLogger(__name__)


def initial_state(spec: dict, grid: Grid, v_max: float, c: float, direction=(1.0, 0.0)):
    """rho0 = background + ridges + blobs; v(0) = f v_e(rho0) v0 + a sin(pi (y - y0)/Ly) e_y.

    ridge: a exp(-(y - yc)^2 / (2 sy^2)) / (1 + exp((x - x_front)/w)), dense upstream of x_front,
           monotone in x so that the flow is expansive along x;
    blob:  a exp(-((x - xc)^2 + (y - yc)^2) / (2 s^2)).
    """
    X, Y = grid.centres()
    rho = np.full_like(X, float(spec.get("background", 0.05)))
    for r in spec.get("ridges", []) or []:
        rho += r["amplitude"] * np.exp(-(Y - r["y"]) ** 2 / (2 * r["sigma_y"] ** 2)) / (1 + np.exp((X - r["x_front"]) / r["width"]))
    for b in spec.get("blobs", []) or []:
        rho += b["amplitude"] * np.exp(-((X - b["x"]) ** 2 + (Y - b["y"]) ** 2) / (2 * b["sigma"] ** 2))
    ve = equilibrium_speed(torch.from_numpy(rho), c, v_max).numpy()
    dx, dy = direction if not callable(direction) else direction
    f = float(spec.get("velocity_fraction", 1.0))
    Ly = grid.y[1] - grid.y[0]
    vx = f * ve * dx
    vy = f * ve * dy + float(spec.get("vy_amplitude", 0.0)) * np.sin(np.pi * (Y - grid.y[0]) / Ly)
    return rho, vx, vy


def _scenario_from_cfg(cfg: dict) -> Scenario:
    return Scenario(name=cfg["name"], domain={k: tuple(cfg["domain"][k]) for k in ("x", "y", "t")},
                    v_max=float(cfg["v_max"]), v0=tuple(cfg["v0"]), boundaries=dict(cfg["boundaries"]),
                    obstacles=[tuple(map(tuple, r)) for r in cfg.get("obstacles") or []],
                    truth={k: float(v) for k, v in cfg["truth"].items()})


def slow_zones(direction, zones):
    """An effect outside every library entry, for testing the diagnosis: inside each zone
    {box: [[xa, xb], [ya, yb]], factor: f, edge: w} the desired velocity v0 is scaled by f (people
    slow down there, e.g. at a shop window), with tanh edges of width w (m) so the solution stays
    resolved. Simulator-only: no model of the library describes it."""
    def v0(x, y):
        if callable(direction):
            dx, dy = direction(x, y)
        else:
            dx, dy = torch.full_like(x, float(direction[0])), torch.full_like(x, float(direction[1]))
        s = torch.ones_like(x)
        for z in zones:
            s = s - (1 - float(z["factor"])) * smooth_box(x, y, z["box"], float(z.get("edge", 0.5)))
        return dx * s, dy * s
    return v0


def scenario_model(cfg: dict, sc: Scenario, direction) -> tuple[CrowdModel, dict]:
    """The data-generating model: the scenario's ``effects`` (crowd_pinn.model.EFFECTS names, parameters in
    ``truth``, constants defaulted) plus the declared regularization ``viscosity: mu`` (the
    viscosity effect, kept out of ``truth`` since it is not a quantity to identify)."""
    effects = list(cfg.get("effects", []) or [])
    params = dict(sc.truth)
    visc = float(cfg.get("viscosity", 0.0) or 0.0)
    if visc > 0:
        if "viscosity" in effects:
            raise ConfigError("the scenario declares both 'viscosity: mu' and the viscosity effect; keep one")
        effects.append("viscosity")
        params["mu"] = visc
    try:
        model = CrowdModel(sc.v_max, direction, effects)
    except KeyError as e:
        raise ConfigError(f"data.effects: {e.args[0]}") from None
    for k, v in model.fixed().items():
        params.setdefault(k, v)
    missing = [k for k in model.parameter_names if k not in params]
    if missing:
        raise ConfigError(f"data.truth has no value for {', '.join(missing)}; add data.truth.{missing[0]}=VALUE")
    return model, params


def simulate(cfg: dict, nx: int, ny: int) -> tuple[Scenario, Solution]:
    """Run the forward solver for a scenario config at nx x ny cells."""
    sc = _scenario_from_cfg(cfg)
    grid = Grid(sc.domain["x"], sc.domain["y"], nx, ny)
    exits = cfg.get("exits")
    if exits:
        fx, fy = direction_field(grid, exits, sc.obstacles)
        direction = grid_field(grid, fx, fy)
        dirs = (fx, fy)
    else:
        direction, dirs = sc.v0, sc.v0
    if cfg.get("slow_zones"):
        direction = slow_zones(direction, cfg["slow_zones"])
    model, params = scenario_model(cfg, sc, direction)
    solver = FiniteVolumeSolver(model, grid, params, sc.boundaries, sc.obstacles,
                                cfl=float(cfg.get("cfl", 0.4)), limiter=cfg.get("limiter", "vanleer"),
                                forcing=unmodelled_forcing(cfg.get("unmodelled")))
    rho, vx, vy = initial_state(cfg["initial"], grid, sc.v_max, sc.truth["c"], dirs)
    t0, t1 = sc.domain["t"]
    n_snap = int(round((t1 - t0) / float(cfg.get("snapshot_dt", 0.05)))) + 1
    return sc, solver.run(rho, vx, vy, np.linspace(t0, t1, n_snap))


def _random_points(rng, sc: Scenario, n: int) -> np.ndarray:
    pts = []
    need = n
    while need > 0:
        t = rng.uniform(*sc.domain["t"], size=2 * need)
        x = rng.uniform(*sc.domain["x"], size=2 * need)
        y = rng.uniform(*sc.domain["y"], size=2 * need)
        ok = ~inside_boxes(x, y, sc.obstacles)
        p = np.stack([t, x, y], 1)[ok][:need]
        pts.append(p)
        need -= len(p)
    return np.concatenate(pts)


def generate(cfg: dict) -> Dataset:
    """Simulate, check the refinement, and sample observations, held-out points and the initial state."""
    return generate_with_solution(cfg)[0]


def generate_with_solution(cfg: dict) -> tuple[Dataset, Solution]:
    """:func:`generate`, also returning the n-cell solver solution the data were sampled from."""
    nx, ny = cfg["grid"]
    sc, sol = simulate(cfg, nx, ny)
    notes = list(sol.warnings)
    refinement = None
    if cfg.get("refinement_check", True):
        _, fine = simulate(cfg, 2 * nx, 2 * ny)
        refinement = refinement_difference(sol, fine)
        tol = float(cfg.get("refinement_tol", 2e-3))
        refinement = {**refinement, "tol": tol, "grids": [[nx, ny], [2 * nx, 2 * ny]],
                      "passed": bool(max(refinement[k] for k in ("rho", "vx", "vy")) <= tol)}
        if not refinement["passed"]:
            msg = (f"scenario '{sc.name}' fails the refinement check: RMS difference between {nx}x{ny} and "
                   f"{2 * nx}x{2 * ny} cells is rho {refinement['rho']:.2e}, vx {refinement['vx']:.2e}, "
                   f"vy {refinement['vy']:.2e} > {tol:g}; the data do not resolve the model")
            log.warning(msg)
            notes.append(msg)
    rng = np.random.default_rng(int(cfg.get("seed", 0)))
    n_obs, n_held = int(cfg["n_observations"]), int(cfg.get("n_heldout", 2000))
    pts = _random_points(rng, sc, n_obs + n_held)
    vals = sol.sample(pts[:, 0], pts[:, 1], pts[:, 2])
    table = np.concatenate([pts, vals], 1)
    X, Y = sol.grid.centres()
    fluid = ~sol.solid
    stride = max(1, int(np.sqrt(fluid.sum() / float(cfg.get("n_initial", 2000)))))
    sel = np.zeros_like(fluid)
    sel[::stride, ::stride] = True
    sel &= fluid
    init = np.concatenate([np.full((sel.sum(), 1), sol.times[0]), X[sel][:, None], Y[sel][:, None],
                           sol.states[0][:, sel].T], 1)
    sc.rho_max = cfg.get("rho_max")
    sc.extra = {"provenance": {"generator": "crowd_pinn.data.synthetic", "grid": [nx, ny],
                               "solver": "MUSCL-" + cfg.get("limiter", "vanleer") + "/Rusanov/SSP-RK3",
                               "viscosity": float(cfg.get("viscosity", 0.0)),
                               "effects": list(cfg.get("effects", []) or []),
                               "unmodelled": list(cfg.get("unmodelled", []) or []),
                               "rho_range": [sol.rho_min, sol.rho_max], "steps": sol.steps}}
    if refinement is not None:
        sc.extra["refinement"] = refinement
    heldout = table[n_obs:] if n_held > 0 else None  # no held-out rows: no heldout.csv (an empty one is unreadable)
    return Dataset(sc, table[:n_obs], heldout, init, notes), sol


def cache_key(cfg: dict) -> str:
    blob = json.dumps(cfg, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def default_cache_dir() -> Path:
    return Path(os.environ.get("CROWD_PINN_CACHE", Path.home() / ".cache" / "crowd_pinn"))


def load_or_generate(cfg: dict, cache_dir=None) -> tuple[Dataset, Path, bool]:
    """The scenario's data set from the cache, generated on first use. Returns (data, dir, generated)."""
    keys = ("name", "domain", "v_max", "v0", "boundaries", "truth", "initial", "grid")
    for k in keys:
        if k not in cfg:
            raise ConfigError(f"data config: key '{k}' is missing from the synthetic scenario; add it under data")
    cache_dir = Path(cache_dir) if cache_dir else default_cache_dir()
    sim_cfg = {k: v for k, v in cfg.items() if k not in ("kind", "cache_dir", "heldout_fraction", "heldout_window")}
    d = cache_dir / f"{cfg['name']}-{cache_key(sim_cfg)}"
    if (d / "scenario.yaml").exists():
        return read_dataset(d), d, False
    ds = generate(sim_cfg)
    write_dataset(d, ds, replace=False)  # parallel jobs: the first complete copy stays
    return read_dataset(d), d, True
