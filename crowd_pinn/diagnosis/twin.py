"""The null-effect twin of a data set, and the data's own noise level.

The twin answers "what residual would this pipeline leave if the declared model were exactly
true?". It is simulated by the forward solver with the declared model at the fitted parameters,
on the data set's geometry, from a state at t0; it is observed at the same space-time points as
the data, with Gaussian noise at the data's own scatter. Fitting it exactly like the data gives
the residual noise floor and the explained fractions candidates reach by chance.

The state at t0 (``diagnosis.twin.initial``): ``observed`` smooths the data's own initial rows
onto the twin's grid at their own noise (:func:`observed_state`), and observes the twin at t0 where
those rows are, with that noise; ``fitted`` takes the fitted network's state there.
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
from scipy.spatial.distance import cdist

from crowd_pinn.data.dataset import Dataset, Scenario
from crowd_pinn.model import CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid

__all__ = ["MAX_CELLS", "MAX_SNAPSHOTS", "MIN_INITIAL_ROWS", "initial_noise", "observed_state", "quadratic_design",
           "scatter_noise", "smoothing_spline", "smoothing_splines", "thin_plate_spectrum", "twin_dataset", "twin_datasets"]

MAX_CELLS = 40_000      # the twin's grid is coarsened beyond this many cells
MAX_SNAPSHOTS = 1_000   # and its snapshots spread out beyond this many (memory)
MIN_INITIAL_ROWS = 50   # fewer observed initial rows than this: the twin starts from the fitted state
MAX_SPLINE_ROWS = 3_000  # a spline through more rows takes an even subsample (the kernel's dense n x n spectrum)


def scatter_noise(obs: np.ndarray, domain: dict, k: int = 40, axes=("x", "y", "t")) -> dict[str, float]:
    """Noise standard deviation of rho, vx, vy from the data themselves: the residual of a local
    quadratic fit over each point's k nearest neighbours in the coordinates ``axes``, each divided
    by its extent (x/Lx, y/Ly, t/T), with the quadratic's degrees of freedom accounted for (the
    median over 2,000 points; what a quadratic cannot follow makes it an upper bound)."""
    column = {"t": 0, "x": 1, "y": 2}
    L = np.array([domain[a][1] - domain[a][0] for a in axes], float)
    P = obs[:, [column[a] for a in axes]] / L
    n = len(P)
    take = np.random.default_rng(0).choice(n, min(n, 2000), replace=False)
    _, nb = cKDTree(P).query(P[take], k=min(k, n))
    out = {}
    for i, name in enumerate(("rho", "vx", "vy")):
        res = []
        for j, row in zip(take, nb):
            A = quadratic_design(P[row] - P[j])
            y = obs[row, 3 + i]
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            r = y - A @ coef
            res.append(float(r @ r) / max(len(row) - A.shape[1], 1))
        out[name] = float(np.sqrt(np.median(res)))
    return out


def quadratic_design(d: np.ndarray) -> np.ndarray:
    """The columns of a full quadratic in the offsets ``d`` (n x m): 1, d_a, d_a d_b (a <= b)."""
    m = d.shape[1]
    return np.stack([np.ones(len(d))] + [d[:, a] for a in range(m)]
                    + [d[:, a] * d[:, b] for a in range(m) for b in range(a, m)], 1)


def initial_noise(initial: np.ndarray, domain: dict) -> dict[str, float]:
    """The noise of the data's initial rows (t0 only, so in x and y): :func:`scatter_noise` over 20
    neighbours, a 2-D quadratic's 6 degrees of freedom. Synthetic initial rows are exact (about 5e-5
    on the corridors, what a quadratic cannot follow); measured ones carry their scatter."""
    return scatter_noise(initial, domain, k=20, axes=("x", "y"))


def smoothing_spline(xy: np.ndarray, values: np.ndarray, sigma: float, scale: np.ndarray):
    """The thin-plate smoothing spline through ``values`` at ``xy`` whose misfit at the rows has the
    root mean square ``sigma`` (Morozov's discrepancy principle: it follows the rows no closer than
    their noise), on coordinates divided by ``scale``; ``sigma`` = 0 interpolates. As a function
    (x, y) -> values."""
    return smoothing_splines(xy, np.asarray(values, float)[:, None], [sigma], scale)[0]


def smoothing_splines(xy: np.ndarray, columns: np.ndarray, sigmas, scale: np.ndarray) -> list:
    """:func:`smoothing_spline` for each column of ``columns`` (n x m) at its ``sigmas[j]``, the
    rows shared. The smoothing lam of each is found by bisection on its logarithm (the misfit grows
    with lam) on the spectrum of the kernel, computed once for all columns:
    with the kernel matrix K, the linear part's matrix P and an orthonormal basis Q2 of the
    vectors P^T leaves at zero, the spline's coefficients are c = Q2 (Q2^T K Q2 + lam)^-1 Q2^T y and
    its misfit at the rows is lam c (the first block row of the system). So with Q2^T K Q2 = V mu V^T
    and z = (Q2 V)^T y, the misfit's mean square is sum (lam z / (mu + lam))^2 / n: each trial costs
    O(n), not a dense solve. The spline itself is scipy's RBFInterpolator at the chosen lam."""
    P = xy / scale
    W, mu = thin_plate_spectrum(P)
    out = []
    for j, sigma in enumerate(sigmas):
        z = W.T @ columns[:, j]

        def misfit(log_lam: float) -> float:
            lam = 10.0 ** log_lam
            return float(np.sqrt(np.sum((lam * z / (mu + lam)) ** 2) / len(P)))

        lo, hi = -12.0, 2.0  # log10 of the smoothing
        if sigma <= 0.0 or misfit(lo) >= sigma:
            chosen = lo
        elif misfit(hi) <= sigma:
            chosen = hi
        else:
            for _ in range(50):  # to round-off in the logarithm
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if misfit(mid) < sigma else (lo, mid)
            chosen = 0.5 * (lo + hi)
        fitted = RBFInterpolator(P, columns[:, j], kernel="thin_plate_spline", smoothing=10.0 ** chosen)
        out.append(lambda x, y, f=fitted: f(np.c_[x, y] / scale))
    return out


def thin_plate_spectrum(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q2 V, mu) of :func:`smoothing_splines` for the rows ``P``: the thin-plate kernel
    r^2 log r restricted to what the spline's linear part cannot carry, diagonalised. Positive
    there (the kernel is conditionally positive definite of order 2); round-off is clipped."""
    r = cdist(P, P)
    K = np.where(r > 0.0, r ** 2 * np.log(np.where(r > 0.0, r, 1.0)), 0.0)
    linear = np.c_[np.ones(len(P)), P]
    Q, _ = np.linalg.qr(linear, mode="complete")
    Q2 = Q[:, linear.shape[1]:]
    mu, V = np.linalg.eigh(Q2.T @ K @ Q2)
    return Q2 @ V, np.clip(mu, 0.0, None)


def observed_state(initial: np.ndarray | None, domain: dict):
    """The state at t0 from the data's initial rows (t, x, y, rho, vx, vy): per field a smoothing
    spline (:func:`smoothing_spline`) at the rows' own noise (:func:`initial_noise`). Returns (the
    state as a function (x, y) -> (rho, vx, vy), the complete rows, their noise), or None where the
    data hold fewer than MIN_INITIAL_ROWS rows with all fields."""
    if initial is None:
        return None
    key = (hashlib.sha256(np.ascontiguousarray(initial, dtype=np.float64).tobytes()).hexdigest(),
           json.dumps(domain, sort_keys=True, default=str))
    if key not in _OBSERVED:  # every twin of a diagnosis (null, injected, later rounds) starts from the same rows
        _OBSERVED.clear()
        _OBSERVED[key] = observed_splines(initial, domain)
    return _OBSERVED[key]


_OBSERVED: dict = {}


def observed_splines(initial: np.ndarray, domain: dict):
    """:func:`observed_state`, computed."""
    rows = initial[np.isfinite(initial[:, 1:6]).all(axis=1)]
    if len(rows) < MIN_INITIAL_ROWS:
        return None
    sigma = initial_noise(rows, domain)
    fit_rows = rows[:: max(1, int(math.ceil(len(rows) / MAX_SPLINE_ROWS)))]
    scale = np.array([domain["x"][1] - domain["x"][0], domain["y"][1] - domain["y"][0]], float)
    splines = smoothing_splines(fit_rows[:, 1:3], fit_rows[:, 3:6], [float(sigma[k]) for k in ("rho", "vx", "vy")],
                                scale)
    return (lambda x, y: tuple(s(x, y) for s in splines)), rows, sigma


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
                  constants=None, initial_rows: np.ndarray | None = None,
                  initial_sigma: dict | None = None) -> tuple[list[Dataset], dict]:
    """As :func:`twin_dataset`, one simulation observed once per seed in ``seeds``: independent
    noise draws of the same twin (the null draws of the score test, selection.py). The twin's
    initial rows are observed where the data's were (``initial_rows``, x and y in columns 1 and 2)
    with their noise ``initial_sigma``; without them, noise-free on about 2,000 of its cells.
    Why: the initial rows anchor the network at t0, so a twin anchored by other rows (more, or
    exact where the data's are noisy) is fitted unlike the data."""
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

    def observe(pts, rng, noise=sigma):
        vals = sol.sample(pts[:, 0], pts[:, 1], pts[:, 2])
        for i, k in enumerate(("rho", "vx", "vy")):
            vals[:, i] += rng.normal(0.0, float(noise[k]), len(vals))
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
        start = init[::stride] if initial_rows is None else \
            observe(np.c_[np.full(len(initial_rows), t0), initial_rows[:, 1:3]], rng, initial_sigma or sigma)
        sets.append(Dataset(twin_sc, observe(points, rng), observe(heldout, rng) if len(heldout) else None, start))
    return sets, info
