"""The null-effect twin of a data set, and the data's own noise level.

The twin answers "what residual would this pipeline leave if the declared model were exactly
true?". It is simulated by the forward solver with the declared model at the fitted parameters,
from the fitted state at t0, on the data set's geometry; it is observed at the same space-time
points as the data, with Gaussian noise at the data's own scatter. Fitting it exactly like the
data gives the residual noise floor and the explained fractions candidates reach by chance.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from crowd_pinn.data.dataset import Dataset, Scenario
from crowd_pinn.model import CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid

__all__ = ["MAX_CELLS", "MAX_SNAPSHOTS", "scatter_noise", "twin_dataset", "twin_datasets"]

MAX_CELLS = 40_000      # the twin's grid is coarsened beyond this many cells
MAX_SNAPSHOTS = 1_000   # and its snapshots spread out beyond this many (memory)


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
