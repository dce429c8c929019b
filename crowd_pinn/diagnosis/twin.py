"""The null-effect twin of a data set, and the data's own noise level.

The twin answers "what residual would this pipeline leave if the declared model were exactly
true?". It is simulated by the forward solver with the declared model at the fitted parameters,
on the data set's geometry, from a state at t0; it is observed at the same space-time points as
the data, with Gaussian noise at the data's own scatter. Fitting it exactly like the data gives
the residual noise floor and the explained fractions candidates reach by chance.

The state at t0 (``diagnosis.twin.initial``): ``observed`` smooths the data's own initial rows
onto the twin's grid (:func:`observed_state`), ``fitted`` takes the fitted network's state there.
Why the observed one where the data have it: the data were made from a state that no fit
produced, and a twin started from the network's own state is easier for the next network to
follow, so its residual is not the one the data leave (a score offset the test reads as an effect).
"""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np
from scipy.interpolate import RBFInterpolator
from scipy.spatial import cKDTree

from crowd_pinn.data.dataset import Dataset, Scenario
from crowd_pinn.model import CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid

__all__ = ["MAX_CELLS", "MAX_SNAPSHOTS", "MIN_INITIAL_ROWS", "observed_state", "scatter_noise", "smoothing_spline",
           "twin_dataset", "twin_datasets"]

MAX_CELLS = 40_000      # the twin's grid is coarsened beyond this many cells
MAX_SNAPSHOTS = 1_000   # and its snapshots spread out beyond this many (memory)
MIN_INITIAL_ROWS = 50   # fewer observed initial rows than this: the twin starts from the fitted state
MAX_SPLINE_ROWS = 3_000  # a spline through more rows takes an even subsample (a dense solve per trial)


def scatter_noise(obs: np.ndarray, domain: dict, k: int = 40) -> dict[str, float]:
    """Noise standard deviation of rho, vx, vy from the data themselves: the residual of a local
    quadratic fit over each point's k nearest neighbours in (x/Lx, y/Ly, t/T), with the k - 10
    degrees of freedom accounted for (the median over 2,000 points; what a quadratic cannot follow
    makes it an upper bound)."""
    L = np.array([domain["x"][1] - domain["x"][0], domain["y"][1] - domain["y"][0], domain["t"][1] - domain["t"][0]])
    P = obs[:, [1, 2, 0]] / L
    n = len(P)
    take = np.random.default_rng(0).choice(n, min(n, 2000), replace=False)
    _, nb = cKDTree(P).query(P[take], k=min(k, n))
    out = {}
    for i, name in enumerate(("rho", "vx", "vy")):
        res = []
        for j, row in zip(take, nb):
            d = P[row] - P[j]
            A = np.c_[np.ones(len(row)), d, d ** 2, d[:, 0] * d[:, 1], d[:, 0] * d[:, 2], d[:, 1] * d[:, 2]]
            y = obs[row, 3 + i]
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            r = y - A @ coef
            res.append(float(r @ r) / max(len(row) - A.shape[1], 1))
        out[name] = float(np.sqrt(np.median(res)))
    return out


def smoothing_spline(xy: np.ndarray, values: np.ndarray, sigma: float, scale: np.ndarray):
    """The thin-plate smoothing spline through ``values`` at ``xy`` whose misfit at the rows has the
    root mean square ``sigma`` (Morozov's discrepancy principle: it follows the rows no closer than
    their noise), on coordinates divided by ``scale``. The misfit grows with the smoothing, so the
    smoothing is found by bisection on its logarithm; ``sigma`` = 0 interpolates."""
    P = xy / scale

    def spline(smoothing: float):
        return RBFInterpolator(P, values, kernel="thin_plate_spline", smoothing=smoothing)

    def misfit(smoothing: float) -> float:
        return float(np.sqrt(np.mean((spline(smoothing)(P) - values) ** 2)))

    lo, hi = -12.0, 2.0  # log10 of the smoothing
    if sigma <= 0.0 or misfit(10.0 ** lo) >= sigma:
        chosen = 10.0 ** lo
    elif misfit(10.0 ** hi) <= sigma:
        chosen = 10.0 ** hi
    else:
        for _ in range(14):  # a thousandth of a decade
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if misfit(10.0 ** mid) < sigma else (lo, mid)
        chosen = 10.0 ** (0.5 * (lo + hi))
    fitted = spline(chosen)
    return lambda x, y: fitted(np.c_[x, y] / scale)


def observed_state(initial: np.ndarray | None, sigma: dict, domain: dict):
    """The state at t0 from the data's initial rows (t, x, y, rho, vx, vy): per field a smoothing
    spline (:func:`smoothing_spline`) at that field's noise ``sigma``, as a function (x, y) ->
    (rho, vx, vy); None where the data hold fewer than MIN_INITIAL_ROWS rows with all fields."""
    if initial is None:
        return None
    key = (hashlib.sha256(np.ascontiguousarray(initial, dtype=np.float64).tobytes()).hexdigest(),
           tuple(float(sigma[k]) for k in ("rho", "vx", "vy")), json.dumps(domain, sort_keys=True, default=str))
    if key not in _OBSERVED:  # every twin of a diagnosis (null, injected, later rounds) starts from the same rows
        _OBSERVED.clear()
        _OBSERVED[key] = observed_splines(initial, sigma, domain)
    return _OBSERVED[key]


_OBSERVED: dict = {}


def observed_splines(initial: np.ndarray, sigma: dict, domain: dict):
    """:func:`observed_state`, computed."""
    rows = initial[np.isfinite(initial[:, 1:6]).all(axis=1)]
    if len(rows) < MIN_INITIAL_ROWS:
        return None
    rows = rows[:: max(1, int(math.ceil(len(rows) / MAX_SPLINE_ROWS)))]
    scale = np.array([domain["x"][1] - domain["x"][0], domain["y"][1] - domain["y"][0]], float)
    splines = [smoothing_spline(rows[:, 1:3], rows[:, 3 + i], float(sigma[k]), scale)
               for i, k in enumerate(("rho", "vx", "vy"))]
    return lambda x, y: tuple(s(x, y) for s in splines)


def twin_dataset(sc: Scenario, state_t0, params: dict, effects, points: np.ndarray, heldout: np.ndarray,
                 sigma: dict, cell: float = 0.1, snapshot_dt: float = 0.02, seed: int = 0,
                 constants=None) -> tuple[Dataset, dict]:
    """Simulate the declared model from ``state_t0(x, y) -> (rho, vx, vy)`` and observe it at
    ``points`` and ``heldout`` (rows t, x, y, ...) with noise ``sigma``. Returns (data set, info);
    info["solution"] is the solver's solution."""
    sets, info = twin_datasets(sc, state_t0, params, effects, points, heldout, sigma, cell, snapshot_dt, [seed],
                               constants)
    return sets[0], info


def twin_datasets(sc: Scenario, state_t0, params: dict, effects, points: np.ndarray, heldout: np.ndarray,
                  sigma: dict, cell: float = 0.1, snapshot_dt: float = 0.02, seeds=(0,),
                  constants=None) -> tuple[list[Dataset], dict]:
    """As :func:`twin_dataset`, one simulation observed once per seed in ``seeds``: independent
    noise draws of the same twin (the null draws of the score test, selection.py)."""
    (x0, x1), (y0, y1), (t0, t1) = sc.domain["x"], sc.domain["y"], sc.domain["t"]
    cell = max(float(cell), math.sqrt((x1 - x0) * (y1 - y0) / MAX_CELLS))  # large halls: coarser, bounded cost
    nx, ny = max(8, int(round((x1 - x0) / cell))), max(4, int(round((y1 - y0) / cell)))
    grid = Grid((x0, x1), (y0, y1), nx, ny)
    X, Y = grid.centres()
    rho, vx, vy = state_t0(X.ravel(), Y.ravel())
    rho = np.clip(rho, 1e-3, 0.99).reshape(X.shape)
    vx, vy = vx.reshape(X.shape), vy.reshape(X.shape)
    model = CrowdModel(sc.v_max, sc.v0, list(effects), dict(constants or {}))
    solver = FiniteVolumeSolver(model, grid, {**model.fixed(), **params}, sc.boundaries, sc.obstacles)
    n_snap = min(MAX_SNAPSHOTS, max(2, int(math.ceil((t1 - t0) / snapshot_dt)) + 1))
    sol = solver.run(rho, vx, vy, np.linspace(t0, t1, n_snap))

    def observe(pts, rng):
        vals = sol.sample(pts[:, 0], pts[:, 1], pts[:, 2])
        for i, k in enumerate(("rho", "vx", "vy")):
            vals[:, i] += rng.normal(0.0, float(sigma[k]), len(vals))
        return np.concatenate([pts[:, :3], vals], 1)

    fluid = ~sol.solid
    init = np.c_[np.full(fluid.sum(), t0), X[fluid], Y[fluid], sol.states[0][:, fluid].T]
    twin_sc = Scenario(name=f"{sc.name}-twin", domain=sc.domain, v_max=sc.v_max, v0=sc.v0,
                       boundaries=sc.boundaries, rho_max=sc.rho_max, obstacles=sc.obstacles,
                       truth={k: float(v) for k, v in params.items()})
    info = {"grid": [nx, ny], "rho_range": [sol.rho_min, sol.rho_max], "sigma": sigma, "warnings": sol.warnings,
            "solution": sol}
    stride = max(1, int(np.sqrt(len(init) / 2000)))
    sets = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        sets.append(Dataset(twin_sc, observe(points, rng), observe(heldout, rng) if len(heldout) else None,
                            init[::stride]))
    return sets, info
