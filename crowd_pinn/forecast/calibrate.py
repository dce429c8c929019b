"""Calibration by simulation: the parameters that make the solver's forecasts match the
measurement over the calibration window (multiple shooting).

The calibration window is cut into shooting windows of ``horizon`` slices, one starting every
``every`` slices. Each window is simulated from its own measured start state with its own
measured boundary data (forecast/simulate.py) and compared with the measurement on the scored
cells:

    r = [ (forecast - measured)_field / scale_field ]   over windows, slices, cells, fields
    theta* = argmin ||r||^2   (log-parameters inside the plausible range)

The Jacobian dr/d log(theta) is exact by default (``jacobian = "exact"``): one forward-mode pass
through the solver carries every free parameter's tangent at once (solver/tangents.py,
forecast/simulate.py: window_tangents), the adaptive time step included, so it holds at the
ranges' edges where a finite-difference step does not fit. The fit is the bounded structured
Gauss–Newton of forecast/least_squares.py, one such pass per iterate.
``jacobian = "2-point"`` takes scipy's least_squares with forward differences (a step of 5 % in
the log-parameters) instead.

Short windows keep the fit away from the long-horizon instabilities of a wrong model and use the
whole window; the forecast itself then runs the held-out window in one piece. Each field is
scaled by its spread over the calibration window, so density and speed count alike. The same
residual over windows of several runs of one geometry (``runs``) fits shared parameters.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numbers

import torch
from scipy.optimize import least_squares

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.forecast.least_squares import solve_bounded
from crowd_pinn.forecast.simulate import Window, window_tangents
from crowd_pinn.model import EFFECTS, CrowdModel, get_effect
from crowd_pinn.solver.tangents import seeded

__all__ = ["JACOBIANS", "PLAUSIBLE", "STOPS", "Calibration", "convergence_phrase", "Interval", "ModelSpec", "bootstrap",
           "field_scales", "window_residuals",
           "calibrate", "check_jacobian", "residual_jacobian", "residuals", "shooting_windows"]

JACOBIANS = ("exact", "2-point")

# plausible range and unit of each calibrated parameter: the search stays inside it. The
# model's own; each library effect's come from its registry entry (Effect.plausible).
PLAUSIBLE = {
    "alpha": (0.2, 10.0, "1/s"),           # relaxation time 0.1-5 s (pedestrian models: about 0.5 s)
    "c": (0.05, 5.0, "1"),                 # shape of v_e (Weidmann: 0.354)
    "v_max": (0.5, 2.0, "m/s"),            # free walking speed (Weidmann: 1.34)
    "rho_jam": (0.5, 1.0, "rho_max"),      # jam density over the data's density scale
    "exit_capacity": (0.3, 3.0, "1/(m s)"),  # specific flow through the exit (measured: 1.3-1.9)
    **{k: (*get_effect(name).plausible[k], get_effect(name).units.get(k, ""))
       for name in EFFECTS.names() for k in get_effect(name).plausible},
}


@dataclass(frozen=True)
class ModelSpec:
    """A model to calibrate: first order (LWR) or second order (Bellomo–Dogbé), library
    effects, the parameters left free and the values of the others."""

    name: str
    first_order: bool = False
    effects: tuple = ()
    free: tuple = ("alpha", "c")
    values: dict = field(default_factory=lambda: {"alpha": 2.0, "c": 0.354, "v_max": 1.34})

    def build(self, theta: dict, v0, rho_max: float):
        """(CrowdModel, solver parameters, capacity) for parameter values ``theta`` (floats, or
        tensors that the solver differentiates)."""
        p = {**self.values, **theta}
        model = CrowdModel(number(p["v_max"]), tuple(v0), list(self.effects), rho_jam=number(p.get("rho_jam", 1.0)))
        params = {k: number(p[k]) for k in model.parameter_names if k in p}
        missing = [k for k in model.parameter_names if k not in params]
        if missing:
            raise ConfigError(f"model '{self.name}' needs a value for {', '.join(missing)}")
        params.setdefault("alpha", 1.0)
        capacity = None
        if "exit_capacity" in self.free:  # persons/(m s) -> the solver's normalized flux; a start value
            # alone (forecast.start holds one for every model) is no capacity
            side = "x_max" if v0[0] >= 0 else "x_min"
            capacity = {side: number(p["exit_capacity"]) / rho_max}
        return model, params, capacity


def number(value):
    """A parameter value as the solver takes it: a number as a float, anything else (a tensor, a
    Dual carrying derivatives) as it is."""
    return float(value) if isinstance(value, numbers.Real) else value


# scipy.optimize.least_squares's status, in words: 0 is the evaluation budget, the others a tolerance
STOPS = {-1: "improper input", 0: "the evaluation budget ran out", 1: "gradient tolerance (gtol)",
         2: "cost change below ftol", 3: "step below xtol", 4: "cost change below ftol and step below xtol"}


@dataclass
class Calibration:
    spec: ModelSpec
    theta: dict
    cost: float           # mean squared scaled residual at theta
    evaluations: int
    at_bound: list = field(default_factory=list)  # free parameters that ended on their plausible range's edge
    converged: bool = True  # a tolerance stopped the fit, not the evaluation budget
    stop: str = ""          # why it stopped (STOPS)
    optimality: float = 0.0  # first-order optimality at theta: the projected gradient's largest entry

    def convergence(self) -> str:
        return convergence_phrase(self.converged, self.stop, self.evaluations, self.optimality)


def convergence_phrase(converged: bool, stop: str, evaluations: int, optimality: float) -> str:
    """One phrase for a table: converged or not, why, the simulations it took and the gradient left."""
    head = "converged" if converged else "NOT converged"
    return f"{head}: {stop}, {evaluations} simulations, gradient {optimality:.1e}"


def shooting_windows(runs: list[GridFields], ends: list[int], horizon: int, every: int) -> list[Window]:
    """Windows of ``horizon`` slices starting every ``every`` slices inside each run's calibration
    window [0, ends[r]) (the last slice a window reads is ends[r] - 1)."""
    out = [Window(r, s, horizon) for r, end in enumerate(ends) for s in range(0, end - horizon, every)]
    if not out:
        raise ConfigError(f"forecast.calibration.horizon = {horizon} slices does not fit in the calibration window "
                          f"({min(ends)} slices); lower it")
    return out


def field_scales(runs: list[GridFields], ends: list[int]) -> np.ndarray:
    """(3,) spread of rho, vx, vy over the calibration windows' scored cells (floored)."""
    parts = [f.values[:end][:, :, f.interior()] for f, end in zip(runs, ends)]
    return np.maximum(np.array([np.nanstd(np.concatenate([p[:, k] for p in parts])) for k in range(3)]), 1e-3)


def residuals(runs, windows, spec: ModelSpec, theta: dict, scales, exit: str, weights=None) -> np.ndarray:
    """r(theta): the scaled forecast errors over the windows' slices, scored cells and fields."""
    return window_residuals(runs, windows, spec, theta, scales, exit, weights)[0]


def window_residuals(runs, windows, spec: ModelSpec, theta: dict, scales, exit: str, weights=None):
    """(r, dr): the residual and, when values of ``theta`` are Duals (solver/tangents.py), its
    derivatives in their P directions, (len(r), P) (else None). An entry the measurement lacks
    is 0 in both; a simulation that blows up gives the constant residual 10 (derivative 0).
    ``weights[i]``: how many times window i counts (a bootstrap draw's repeats); its block is
    scaled by sqrt(weights[i]), so that 1/2 ||r||^2, its gradient and J^T J are those of the
    window repeated, for one simulation of it."""
    f0 = runs[0]
    model, params, capacity = spec.build(theta, f0.scenario.v0, f0.scenario.rho_max or 1.0)
    masks = {r: runs[r].interior() for r in {w.run for w in windows}}  # once per evaluation, not per window
    root = np.sqrt(np.asarray(weights, float)) if weights is not None else np.ones(len(windows))
    try:
        sims, tangents = window_tangents(runs, windows, model, params, exit, spec.first_order, capacity)
    except FloatingPointError:
        r = np.concatenate([np.full(window_entries(runs, w), 10.0 * k) for w, k in zip(windows, root)])
        duals = [v for v in theta.values() if not isinstance(v, numbers.Real)]
        return r, (np.zeros((len(r), len(duals[0].tangent))) if duals else None)
    out, slopes = [], []
    for w, sim, tangent, k in zip(windows, sims, tangents, root):
        mask = masks[w.run]
        truth = runs[w.run].values[w.start + 1:w.start + w.length + 1][:, :, mask]
        err = k * (sim[1:][:, :, mask] - truth) / scales[None, :, None]
        seen = np.isfinite(err)
        out.append(np.where(seen, err, 0.0).ravel())
        if tangent is not None:  # (P, length + 1, 3, ny, nx)
            part = np.where(seen[None], k * tangent[:, 1:][:, :, :, mask] / scales[None, None, :, None], 0.0)
            slopes.append(part.reshape(len(part), -1))
    return np.concatenate(out), (np.concatenate(slopes, axis=1).T if slopes else None)


def window_entries(runs, w: Window) -> int:
    """How many residual entries window ``w`` gives: its slices x scored cells x 3 fields."""
    return w.length * int(runs[w.run].interior().sum()) * 3


def residual_jacobian(runs, windows, spec: ModelSpec, theta: dict, scales, exit: str,
                      weights=None) -> tuple[np.ndarray, np.ndarray]:
    """(r, J) at ``theta`` (every free parameter's value) with J[:, j] = dr / d log(theta_j),
    exact: one forward-mode pass through the solver with every free parameter's tangent
    (dr/d log theta_j = theta_j dr/d theta_j)."""
    if not spec.free:
        r = residuals(runs, windows, spec, theta, scales, exit, weights)
        return r, np.zeros((len(r), 0))
    r, J = window_residuals(runs, windows, spec, seeded(theta, spec.free), scales, exit, weights)
    return r, J * np.array([float(theta[k]) for k in spec.free])[None, :]


def calibrate(runs: list[GridFields], ends: list[int], spec: ModelSpec, horizon: int = 16, every: int = 8,
              exit: str = "measured", max_evaluations: int = 40, windows: list[Window] | None = None,
              ftol: float = 1e-6, gtol: float = 1e-8, jacobian: str = "exact", weights=None) -> Calibration:
    """Least-squares calibration of ``spec.free`` on the calibration windows of ``runs``. The fit
    stops when the cost changes by less than ``ftol`` of itself, or the projected gradient falls
    below ``gtol``, or after ``max_evaluations`` least-squares evaluations; only the first two
    count as converged. ``evaluations`` counts simulations: residuals and Jacobian passes.
    ``weights``: how many times each window counts (:func:`window_residuals`); the cost is then
    the mean over the windows as repeated."""
    check_jacobian(jacobian)
    windows = windows or shooting_windows(runs, ends, horizon, every)
    scales = field_scales(runs, ends)
    entries = None if weights is None else sum(wt * window_entries(runs, w) for w, wt in zip(windows, weights))

    def mean_square(r: np.ndarray) -> float:
        return float(np.mean(r ** 2)) if entries is None else float(r @ r) / entries

    if not spec.free:
        r = residuals(runs, windows, spec, {}, scales, exit, weights)
        return Calibration(spec, {}, mean_square(r), 1, stop="nothing to fit")
    lo = np.log([PLAUSIBLE[k][0] for k in spec.free])
    hi = np.log([PLAUSIBLE[k][1] for k in spec.free])
    start = np.clip(np.log([spec.values.get(k, get_effect_init(k)) for k in spec.free]), lo + 1e-6, hi - 1e-6)
    calls = [0]

    def fun(z):
        calls[0] += 1
        return residuals(runs, windows, spec, dict(zip(spec.free, np.exp(z))), scales, exit, weights)

    if jacobian == "exact":
        fit = solve_bounded(lambda z: residual_jacobian(runs, windows, spec, dict(zip(spec.free, np.exp(z))), scales, exit,
                                                        weights),
                            start, lo, hi, ftol=ftol, gtol=gtol, max_passes=max_evaluations, residual=fun)
        calls[0] = fit.passes
        stop = fit.message
    else:
        fit = least_squares(fun, start, jac="2-point", bounds=(lo, hi), diff_step=0.05, max_nfev=max_evaluations,
                            x_scale=1.0, ftol=ftol, gtol=gtol)
        stop = STOPS.get(fit.status, str(fit.status))
    theta = {k: float(v) for k, v in zip(spec.free, np.exp(fit.x))}
    edge = [k for k, z, a, b in zip(spec.free, fit.x, lo, hi) if min(z - a, b - z) < 0.02]
    converged = fit.converged if jacobian == "exact" else fit.status > 0
    return Calibration(spec, theta, mean_square(fit.fun), calls[0], edge, converged=converged,
                       stop=stop, optimality=float(fit.optimality))


def check_jacobian(jacobian: str) -> None:
    """Refuse an unknown ``forecast.calibration.jacobian`` in one sentence (ConfigError)."""
    if jacobian not in JACOBIANS:
        raise ConfigError(f"forecast.calibration.jacobian = '{jacobian}' is not one of {', '.join(JACOBIANS)}")


def get_effect_init(name: str) -> float:
    """A start value for a parameter the spec does not set: the effect's own initial value, else
    the geometric middle of its plausible range."""
    from crowd_pinn.model import EFFECTS

    for effect in EFFECTS.names():
        init = getattr(get_effect(effect), "init", None) or {}
        if name in init:
            return float(init[name])
    lo, hi, _ = PLAUSIBLE[name]
    return float(np.sqrt(lo * hi))


@dataclass
class Interval:
    low: float
    high: float
    identified: bool
    why: str = ""


def bootstrap(runs: list[GridFields], ends: list[int], cal: Calibration, replicates: int, calibration: dict | None = None,
              exit: str = "measured", seed: int = 0, level: float = 0.9, workers=None) -> dict[str, Interval]:
    """``level`` intervals of the free parameters from a block bootstrap over time: the shooting
    windows (time blocks of ``horizon`` slices) are drawn with replacement and the model refitted
    from ``cal.theta`` with the table's own fit settings (``calibration``: horizon, every,
    tolerances), to convergence, side by side on ``workers`` (forecast/workers.py). A parameter is
    *not identified* when its interval spans more than a factor 2 or reaches the edge of its
    plausible range."""
    settings = dict(calibration or {})
    windows = shooting_windows(runs, ends, settings.get("horizon", 16), settings.get("every", 8))
    rng = np.random.default_rng(seed)
    spec = ModelSpec(cal.spec.name, cal.spec.first_order, cal.spec.effects, cal.spec.free, {**cal.spec.values, **cal.theta})
    draws_of_windows = [np.bincount(rng.integers(0, len(windows), len(windows)), minlength=len(windows))
                        for _ in range(int(replicates))]
    # a window drawn k times is simulated once and counts k times (weights): the same fit as the
    # draw's windows repeated, for about 63 % of their simulations (1 - 1/e of the windows are drawn)
    calls = [(calibrate, (runs, ends, spec), {"exit": exit, **settings, "windows": [windows[i] for i in np.flatnonzero(k)],
                                               "weights": [int(n) for n in k[k > 0]]}) for k in draws_of_windows]
    fits = workers.run(calls) if workers is not None else [fn(*a, **k) for fn, a, k in calls]
    draws = [fit.theta for fit in fits]
    out = {}
    tail = 50 * (1 - level)
    for name in cal.spec.free:
        values = np.array([d[name] for d in draws])
        low, high = (float(v) for v in np.percentile(values, [tail, 100 - tail]))
        lo_edge, hi_edge, _ = PLAUSIBLE[name]
        why = ("reaches the edge of its plausible range" if low <= lo_edge * 1.02 or high >= hi_edge / 1.02 else
               "spans more than a factor 2" if high > 2 * low else "")
        out[name] = Interval(low, high, not why, why)
    return out
