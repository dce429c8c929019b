"""Trace a residual to candidate effects: the declared model's residual on a fitted state, a
least-squares fit of each candidate's parameters to it, and forward stepwise selection.

On a state u (values, derivatives, lap v at evaluation points) the residual of a model with
parameters theta is r(theta) = (f1, f2x, f2y)(u; theta). Components are whitened by the noise
floor s_c (the residual RMS the same pipeline leaves on a twin data set with no effect), so

    chi2(theta) = sum_c mean(f_c^2) / s_c^2        (= 3 on the twin)

A candidate k is fitted with alpha and c free: chi2_k = min over (alpha, c, theta_k). Its explained
fraction is E_k = 1 - chi2_k / chi2_0 with chi2_0 the base model's minimum over (alpha, c); the
energy it removes, D_k = (chi2_0 - chi2_k) / 3, is counted in units of the whole noise floor.
Forward stepwise (PDE-FIND style sparse regression with an explicit stopping rule): add the best
candidate while D_k >= ``significance`` and E_k >= max(``min_explained``, ``null_factor`` x E_k on
the twin); otherwise stop. The twin is the null hypothesis made concrete: the same fit of data the
declared model generated. There every candidate explains a few per mille to 2 % of the residual
(the PINN's own approximation error has no physics in it), so the defaults (0.1 floors, 10 %, 5x the
twin) leave a wide margin against false discoveries while an effect explaining a tenth of the
residual is kept.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import least_squares

from crowd_pinn.model import CrowdModel, get_effect
from crowd_pinn.pinn.problem import pde_jet

__all__ = ["COMPONENTS", "State", "chi2", "effect_init", "energy", "evaluate_state", "fit_parameters", "magnitude", "rank",
           "region", "residual", "rms", "score", "state_from_solution", "with_effects"]

COMPONENTS = ("f1", "f2x", "f2y")


@dataclass
class State:
    """A fitted state at evaluation points X = (x, y, t): values u (N, 3), input Jacobian du
    (N, 3, 3), (lap vx, lap vy) (N, 2); detached, float64."""

    X: torch.Tensor
    u: torch.Tensor
    du: torch.Tensor
    lap: torch.Tensor


def evaluate_state(net, X: np.ndarray, chunk: int = 4096) -> State:
    """The network's state at ``X``, evaluated where the network lives (its parameters' device and
    dtype: a CUDA fit is evaluated on the GPU) and brought back to the CPU in float64, where the
    attribution's least squares (scipy) run."""
    weight = next(net.parameters())
    parts = []
    for i in range(0, len(X), chunk):
        Xi = torch.as_tensor(X[i:i + chunk], dtype=weight.dtype, device=weight.device)
        u, du, lap = pde_jet(net, Xi, True)
        parts.append(tuple(a.detach().to("cpu", torch.float64) for a in (u, du, lap)))
    return State(torch.as_tensor(X, dtype=torch.float64, device="cpu"), *(torch.cat(p) for p in zip(*parts)))


def residual(model: CrowdModel, s: State, params: dict) -> dict[str, torch.Tensor]:
    p = {k: torch.as_tensor(float(v), dtype=torch.float64, device=s.u.device) for k, v in params.items()}
    return model.residuals(s.u, s.du, s.X[:, 0], s.X[:, 1], p, s.lap)


def rms(f: dict) -> dict[str, float]:
    return {k: float(f[k].pow(2).mean().sqrt()) for k in COMPONENTS}


def chi2(f: dict, floor: dict) -> float:
    return float(sum(f[k].pow(2).mean() / floor[k] ** 2 for k in COMPONENTS))


def energy(f: dict, floor: dict) -> np.ndarray:
    """Per-point whitened residual energy sum_c f_c^2 / s_c^2 (mean 3 on the twin)."""
    return sum((f[k] / floor[k]).pow(2) for k in COMPONENTS).cpu().numpy()


def fit_parameters(model: CrowdModel, s: State, init: dict, floor: dict, max_points: int = 8192):
    """min over the model's parameters of chi2 on the state (scipy trust-region least squares,
    alpha and c bounded away from 0, effect parameters >= 0). Returns (params, chi2)."""
    names = list(model.parameter_names)
    idx = slice(None) if len(s.X) <= max_points else slice(0, max_points)
    sub = State(s.X[idx], s.u[idx], s.du[idx], s.lap[idx])
    n = len(sub.X)
    scale = {k: float(floor[k]) * np.sqrt(n) for k in COMPONENTS}

    def vec(theta):
        f = residual(model, sub, dict(zip(names, theta)))
        return np.concatenate([(f[k] / scale[k]).cpu().numpy() for k in COMPONENTS])

    x0 = np.array([max(float(init.get(k, 0.1)), 1e-3) for k in names])
    lo = np.array([1e-3 if k in ("alpha", "c") else 0.0 for k in names])
    sol = least_squares(vec, x0, bounds=(lo, np.full(len(names), np.inf)), x_scale=np.maximum(np.abs(x0), 1e-2),
                        method="trf", xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=200 * len(names))
    params = dict(zip(names, (float(v) for v in sol.x)))
    return params, chi2(residual(model, s, params), floor)


def with_effects(base: CrowdModel, effects) -> CrowdModel:
    """The base model with ``effects`` added."""
    return CrowdModel(base.v_max, base.v0, list(base.effects) + list(effects), dict(base.constants),
                      tuple(base.train_constants), base.rho_jam, base.wall_distance)


def effect_init(name: str) -> dict:
    e = get_effect(name)
    return {k: float(e.init.get(k, e.constants.get(k, 0.1))) for k in e.parameters}


def magnitude(name: str) -> str:
    """The parameter that sets an effect's strength: its first (the term vanishes at 0)."""
    return get_effect(name).parameters[0]


def score(model0: CrowdModel, s: State, params0: dict, effect: str, floor: dict, max_points: int = 8192) -> float:
    """The signed score of ``effect`` against ``model0`` at its fitted ``params0``.

    With r(theta) the whitened residual vector (chi2 = |r|^2) of model0 + effect, J_0 its Jacobian
    in model0's parameters and j its derivative in the effect's magnitude m at m = 0, both at
    params0, let h = (1 - P_0) j be the part of j that model0's parameters cannot take up (P_0 the
    projection onto J_0's columns). Then

        z = -h.r / |h|

    is the first-order change of chi2's square root along the effect: z^2 is the chi2 the effect
    removes to first order, and z > 0 says a positive m lowers the residual. Under the null (no
    effect) z is a linear functional of the residual, so near-Gaussian with mean 0 whatever the
    residual's correlation; its spread is measured on twins (selection.py), never assumed. The
    effect's other parameters sit at their starting values. Derivatives are exact (forward-mode
    autograd through the residual)."""
    model = with_effects(model0, [effect])
    mag = magnitude(effect)
    free = list(model0.parameter_names) + [mag]
    fixed = {**effect_init(effect), **{k: float(v) for k, v in params0.items()}, mag: 0.0}
    idx = slice(None) if len(s.X) <= max_points else slice(0, max_points)
    sub = State(s.X[idx], s.u[idx], s.du[idx], s.lap[idx])
    n = len(sub.X)
    scale = {k: float(floor[k]) * np.sqrt(n) for k in COMPONENTS}

    def vec(theta: torch.Tensor) -> torch.Tensor:
        p = {k: torch.as_tensor(v, dtype=torch.float64) for k, v in fixed.items() if k in model.parameter_names}
        p.update({k: theta[i] for i, k in enumerate(free)})
        f = model.residuals(sub.u, sub.du, sub.X[:, 0], sub.X[:, 1], p, sub.lap)
        return torch.cat([f[k] / scale[k] for k in COMPONENTS])

    theta = torch.tensor([fixed[k] for k in free], dtype=torch.float64)
    with torch.no_grad():
        r = vec(theta)
    J = torch.autograd.functional.jacobian(vec, theta, vectorize=True, strategy="forward-mode")
    J0, j = J[:, :-1], J[:, -1]
    h = j - J0 @ torch.linalg.lstsq(J0, j.unsqueeze(1)).solution.squeeze(1)
    size = float(h.norm())
    return float(-(h @ r) / size) if size > 0 else 0.0


def rank(base: CrowdModel, s: State, base_params: dict, candidates, floor: dict, current=()):
    """Fit base + current + each candidate; returns (chi2 of base + current, its params, rows
    sorted by explained fraction): rows {effect, explained_fraction, removed_floor_units, params}."""
    model0 = with_effects(base, current)
    init0 = dict(base_params)
    for e in current:
        init0 = {**effect_init(e), **init0}
    p0, c0 = fit_parameters(model0, s, init0, floor)
    rows = []
    for k in candidates:
        if k in current or k in base.effects:
            continue
        pk, ck = fit_parameters(with_effects(model0, [k]), s, {**effect_init(k), **p0}, floor)
        rows.append({"effect": k, "explained_fraction": max(0.0, 1.0 - ck / c0),
                     "removed_floor_units": (c0 - ck) / len(COMPONENTS), "params": pk, "chi2": ck})
    rows.sort(key=lambda r: -r["explained_fraction"])
    return c0, p0, rows


def region(X: np.ndarray, e: np.ndarray, share: float = 0.5) -> dict:
    """The box (x, y, t) where the excess residual energy concentrates: the fewest points carrying
    ``share`` of sum(max(e - 3, 0)), and the 5-95 % range of their coordinates."""
    excess = np.maximum(e - len(COMPONENTS), 0.0)
    if excess.sum() <= 0:
        excess = e
    order = np.argsort(-excess)
    cum = np.cumsum(excess[order])
    top = order[: int(np.searchsorted(cum, share * cum[-1])) + 1]
    q = lambda a: [float(np.percentile(a, 5)), float(np.percentile(a, 95))]
    return {"x": q(X[top, 0]), "y": q(X[top, 1]), "t": q(X[top, 2]), "share": share,
            "points_fraction": float(len(top) / len(X))}


def state_from_solution(sol, X: np.ndarray) -> State:
    """A :class:`State` from a solver solution (the oracle reconstruction): derivatives by central
    differences on the grid and in time, then sampled at X = (x, y, t) like the data."""
    S = sol.states  # (T, 3, ny, nx)
    g = sol.grid
    d_t = np.gradient(S, sol.times, axis=0)
    d_x = np.gradient(S, g.dx, axis=3)
    d_y = np.gradient(S, g.dy, axis=2)
    lap = np.gradient(d_x[:, 1:], g.dx, axis=3) + np.gradient(d_y[:, 1:], g.dy, axis=2)

    def at(field):  # Solution.sample's bilinear / linear interpolation, on any stacked field
        tmp = type(sol)(sol.grid, sol.times, field, sol.solid, 0, 0, 0, sol.outflow)
        return tmp.sample(X[:, 2], X[:, 0], X[:, 1])

    u = at(S)
    du = np.stack([at(d_x), at(d_y), at(d_t)], axis=2)  # (N, 3 fields, 3 inputs)
    lp = at(np.concatenate([lap, lap[:, :1]], axis=1))[:, :2]
    t = lambda a: torch.as_tensor(a, dtype=torch.float64, device="cpu")
    return State(t(X), t(u), t(du), t(lp))
