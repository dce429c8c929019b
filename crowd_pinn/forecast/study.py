"""The forecast table of one run: the baselines, Weidmann's LWR and the calibrated models, each
forecasting the held-out window from the same measured start state, scored on the same cells.

Rows:
    persistence        every cell keeps its last calibration-window value
    per_cell_mean      every cell keeps its mean over the calibration window
    weidmann           LWR with Weidmann's published diagram (gamma = 1.913 1/m^2, jam density
                       5.4 1/m^2, v0 = 1.34 m/s; in the model's units c = gamma / rho_max and
                       rho_jam = 5.4 / rho_max),
                       simulated by the same solver with the same initial and boundary data
    the model ladder   the calibrated models in order (forecast.models): each adds one piece
                       (v_max free, a pressure law, an exit capacity, ...) to the one before;
                       a piece is kept when it lowers the calibration cost by at least
                       ``min_gain`` (the held-out window is never used to choose); each step
                       is fitted from the configured start and from the last kept step's
                       values, and the lower calibration cost wins

A model row is a claim only against the baseline rows: the table gives each row's RMSE over
the best baseline's.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from crowd_pinn.core.registry import Registry
from crowd_pinn.forecast.calibrate import PLAUSIBLE, Calibration, ModelSpec, bootstrap, calibrate
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.forecast.scoring import FIELD_NAMES, error_over_time, rmse
from crowd_pinn.forecast.simulate import Window, simulate_windows
from crowd_pinn.forecast.workers import SERIAL, Task, Workers

__all__ = ["BASELINES", "FAR_FROM_ENDS_M", "WEIDMANN", "Row", "baseline_rows", "best_baseline", "far_distance", "chosen_intervals", "ladder_specs", "ladder_step", "model_forecast",
           "over_time", "plausible_note", "run_table"]

BASELINES = Registry("forecast baseline")
FAR_FROM_ENDS_M = 2.0  # the far cells' default distance from the open sides (m)
WEIDMANN_GAMMA, WEIDMANN_RHO_MAX, WEIDMANN_SPEED = 1.913, 5.4, 1.34
WEIDMANN = ModelSpec("weidmann", True, (), (), {"alpha": 1.0, "c": WEIDMANN_GAMMA / WEIDMANN_RHO_MAX,
                                                 "v_max": WEIDMANN_SPEED})


@dataclass
class Row:
    name: str
    kind: str                    # baseline | published | calibrated
    forecast: np.ndarray         # (L + 1, 3, ny, nx) from the last calibration slice
    scores: dict = field(default_factory=dict)
    far_scores: dict = field(default_factory=dict)  # on the cells far from the open sides (far_cells)
    calibration: Calibration | None = None
    kept: bool = True

    def record(self, best: dict, best_far: dict | None = None) -> dict:
        out = {"name": self.name, "kind": self.kind, **{f"rmse_{k}": v for k, v in self.scores.items()},
               **{f"ratio_{k}": self.scores[k] / best[k] for k in ("rho", "vx") if best.get(k)}}
        if self.far_scores:
            out.update({f"rmse_far_{k}": v for k, v in self.far_scores.items()})
            out.update({f"ratio_far_{k}": self.far_scores[k] / best_far[k] for k in ("rho", "vx")
                        if best_far and best_far.get(k)})
        if self.calibration is not None:
            cal = self.calibration
            out.update(parameters=cal.theta, calibration_cost=cal.cost, evaluations=cal.evaluations,
                       at_bound=cal.at_bound, kept=self.kept, converged=cal.converged, stop=cal.stop,
                       optimality=cal.optimality,
                       effects=list(cal.spec.effects), first_order=cal.spec.first_order)
        return out


@BASELINES.register("persistence")
def persistence(f: GridFields, split: int) -> np.ndarray:
    return np.repeat(f.values[split - 1:split], len(f.times) - split + 1, axis=0)


@BASELINES.register("per_cell_mean")
def per_cell_mean(f: GridFields, split: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a cell never observed stays NaN
        mean = np.nanmean(f.values[:split], axis=0)
    return np.repeat(mean[None], len(f.times) - split + 1, axis=0)


def model_forecast(f: GridFields, split: int, spec: ModelSpec, theta: dict, exit: str) -> np.ndarray:
    """The held-out forecast of ``spec`` at ``theta``: one simulation from slice split - 1."""
    model, params, capacity = spec.build(theta, f.scenario.v0, f.scenario.rho_max or 1.0)
    window = Window(0, split - 1, len(f.times) - split)
    return simulate_windows([f], [window], model, params, exit, spec.first_order, capacity)[0]


def baseline_rows(f: GridFields, split: int, exit: str) -> list[Row]:
    rows = [Row(name, "baseline", BASELINES.get(name)(f, split)) for name in BASELINES.names()]
    scale = f.scenario.rho_max or WEIDMANN_RHO_MAX
    weidmann = ModelSpec(WEIDMANN.name, True, (), (), {**WEIDMANN.values, "c": WEIDMANN_GAMMA / scale,
                                                       "rho_jam": min(1.0, WEIDMANN_RHO_MAX / scale)})
    rows.append(Row("weidmann_lwr", "published", model_forecast(f, split, weidmann, {}, exit)))
    return rows


def ladder_specs(models: dict, start: dict) -> list[ModelSpec]:
    """forecast.models ({name: {first_order, effects, free}}) as specs, in order."""
    return [ModelSpec(name, bool(m.get("first_order", False)), tuple(m.get("effects") or ()), tuple(m.get("free") or ()),
                      dict(start)) for name, m in models.items()]


def calibrate_twice(runs, ends, spec: ModelSpec, warm: dict, exit: str, calibration: dict,
                    workers: Workers = SERIAL, start_fit: Task | None = None) -> Calibration:
    """The better (lower calibration cost) of two fits: from the configured start and from the
    last kept step's values (so a nested step cannot end worse than the step it extends, and a
    poor local minimum of the last step is not inherited). The configured-start fit goes to
    ``workers`` (or is ``start_fit``, submitted earlier) while this process fits from ``warm``."""
    start_fit = start_fit or workers.submit(calibrate, runs, ends, spec, exit=exit, **calibration)
    fits = []
    if warm and any(abs(value - spec.values.get(name, 0.0)) > 1e-12 for name, value in warm.items()):
        warm_spec = ModelSpec(spec.name, spec.first_order, spec.effects, spec.free, {**spec.values, **warm})
        fits.append(calibrate(runs, ends, warm_spec, exit=exit, **calibration))
    fits.insert(0, start_fit.result())
    best = min(fits, key=lambda c: c.cost)
    best.evaluations = sum(c.evaluations for c in fits)  # the cost of the step; the convergence is the best fit's
    return best


def run_table(f: GridFields, split: int, specs: list[ModelSpec], exit: str, calibration: dict, min_gain: float,
              progress=print, runs: list[GridFields] | None = None, ends: list[int] | None = None,
              extra: dict | None = None, workers: Workers = SERIAL,
              far_from_ends: float | None = None) -> tuple[list[Row], str]:
    """All rows scored on the held-out window; returns (rows, the name of the chosen model).
    ``runs``/``ends`` calibrate on other runs instead (leave-one-run-out); ``extra`` adds
    forecasts made elsewhere ({name: array}, e.g. the PINN's extrapolation)."""
    truth, mask = f.values[split - 1:], f.interior()
    rows = baseline_rows(f, split, exit) + [Row(name, "extrapolation", a) for name, a in (extra or {}).items()]
    chosen, best_cost, warm = None, np.inf, {}
    # the configured-start fits of the later steps wait on nothing: submitted now, they run on the
    # workers while this process walks the chain of warm starts (the first step's is fitted here)
    ahead = [Task(calibrate, (runs or [f], ends or [split], specs[0]), {"exit": exit, **calibration})] if specs else []
    ahead += [workers.submit(calibrate, runs or [f], ends or [split], spec, exit=exit, **calibration) for spec in specs[1:]]
    for spec, start_fit in zip(specs, ahead):
        row = ladder_step(f, split, spec, exit, calibration, min_gain, best_cost, warm, runs, ends, workers, start_fit)
        if row.kept:
            chosen, best_cost, warm = spec.name, row.calibration.cost, dict(row.calibration.theta)
        rows.append(row)
        progress(f"{f.name}: {spec.name} calibrated, cost {row.calibration.cost:.4f}, "
                 + ", ".join(f"{k} = {v:.3g}" for k, v in row.calibration.theta.items())
                 + f" ({row.calibration.convergence()})")
    far = f.far_cells(far_distance(f, far_from_ends))
    for row in rows:
        row.scores = rmse(row.forecast[1:], truth[1:], mask)
        row.far_scores = rmse(row.forecast[1:], truth[1:], far) if far.any() else {}
    return rows, chosen


def far_distance(f: GridFields, far_from_ends: float | None = None) -> float:
    """The distance from the open sides beyond which cells count as far: ``far_from_ends``
    (forecast.far_from_ends_m, default 2 m), or the boundary data's reach where that is larger."""
    return max(FAR_FROM_ENDS_M if far_from_ends is None else float(far_from_ends), f.sensor_reach or 0.0)


def ladder_step(f: GridFields, split: int, spec: ModelSpec, exit: str, calibration: dict, min_gain: float,
                best_cost: float, warm: dict, runs=None, ends=None, workers: Workers = SERIAL,
                start_fit: Task | None = None) -> Row:
    """One step of the ladder: ``spec`` calibrated (from its start and from ``warm``, the last kept
    step's values), its held-out forecast, and whether it is kept: its calibration cost is at
    least ``min_gain`` below ``best_cost``, the last kept step's. Not scored here."""
    cal = calibrate_twice(runs or [f], ends or [split], spec, warm, exit, calibration, workers, start_fit)
    row = Row(spec.name, "calibrated", model_forecast(f, split, spec, cal.theta, exit), calibration=cal)
    row.kept = cal.cost <= (1.0 - min_gain) * best_cost
    return row


def best_baseline(rows: list[Row], far: bool = False) -> dict:
    """{field: the lowest baseline RMSE} on the scored cells (``far``: on the far cells)."""
    base = [r for r in rows if r.kind in ("baseline", "published")]
    if far and not all(r.far_scores for r in base):
        return {}
    return {k: min((r.far_scores if far else r.scores)[k] for r in base) for k in FIELD_NAMES}


def over_time(rows: list[Row], f: GridFields, split: int) -> dict:
    truth, mask = f.values[split - 1:], f.interior()
    return {r.name: error_over_time(r.forecast, truth, mask) for r in rows}


def plausible_note(cal: Calibration) -> str:
    if not cal.at_bound:
        return ""
    return "; ".join(f"{k} = {cal.theta[k]:.3g} {PLAUSIBLE[k][2]} sits on the edge of its plausible range "
                     f"[{PLAUSIBLE[k][0]:g}, {PLAUSIBLE[k][1]:g}]: not identified inside it" for k in cal.at_bound)


def chosen_intervals(rows: list[Row], chosen: str | None, runs: list[GridFields], ends: list[int], replicates: int,
                     calibration: dict, exit: str, workers: Workers = SERIAL) -> dict:
    """{parameter: {low, high, identified, why}}: the block-bootstrap intervals of the chosen model."""
    row = next((r for r in rows if r.name == chosen), None)
    if row is None or not replicates:
        return {}
    spans = bootstrap(runs, ends, row.calibration, replicates, calibration, exit, workers=workers)
    return {k: {"low": v.low, "high": v.high, "identified": v.identified, "why": v.why} for k, v in spans.items()}
