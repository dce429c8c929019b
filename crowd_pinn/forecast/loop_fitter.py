"""The simulation fitter of the loop (diagnosis/loop.py): calibration by simulation on measured
fields, the score test as the ranking, and a validation forecast as the refit test's data.

Each run's calibration window [0, end) is split once more: the fits see its first part
[0, end - n_val) and the loop judges them on its last part, n_val = ``validation_share`` of the
window's slices, forecast by one simulation from slice end - n_val - 1 with the measured boundary
series, as the table's forecast is made. The table's own forecast window [end, ...) is never seen
by the loop: after the loop, crowd-pinn-diagnose recalibrates the base and the final model on the
whole calibration window and scores both there beside the baselines.

The validation points are the interior cells where all three fields are observed, at every
validation slice; they are dependent (an error made at one slice is carried to the next), so
the refit test's standard error is a block bootstrap over time blocks of ``block_s`` seconds.

Candidates: every library effect (ranked by the score test at its plausible floor,
forecast/trace.py), and the exit capacity (a flux limit at the downstream side: the limit has no
derivative where it does not bind, so no score exists where the effect is absent; it is refitted
every round instead, marked "not scoreable").
"""
from __future__ import annotations

import numpy as np

from crowd_pinn.diagnosis.loop import Candidate, Fit, Fitter, Validation
from crowd_pinn.forecast.calibrate import PLAUSIBLE, Calibration, ModelSpec, calibrate
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.forecast.simulate import Window, simulate_windows
from crowd_pinn.forecast.study import calibrate_twice
from crowd_pinn.forecast.trace import residual_split, strength_of, trace_candidates
from crowd_pinn.forecast.workers import SERIAL, Workers
from crowd_pinn.model import EFFECTS, get_effect

__all__ = ["EXIT_CAPACITY", "SimulationFitter", "loop_candidates", "validation_split"]

EXIT_CAPACITY = "exit_capacity"  # a candidate of the simulation fitter outside the effect library


def loop_candidates(names) -> list[str]:
    """The candidates a simulation loop tries (``names``, or None: every library effect and the
    exit capacity), checked."""
    known = [*EFFECTS.names(), EXIT_CAPACITY]
    names = list(known if names is None else names)
    unknown = [n for n in names if n not in known]
    if unknown:
        from crowd_pinn.core.errors import ConfigError
        raise ConfigError(f"diagnosis.simulation.candidates: '{unknown[0]}' is neither a library effect nor "
                          f"{EXIT_CAPACITY}; choose from {', '.join(known)}")
    return names


def validation_split(end: int, share: float) -> int:
    """The first validation slice of a calibration window [0, end): its last ``share`` of slices
    (at least 2 on each side)."""
    n_val = int(round(share * end))
    if not 0.0 < share < 1.0 or n_val < 2 or end - n_val < 3:
        from crowd_pinn.core.errors import DataError
        raise DataError(f"diagnosis.simulation.validation_share = {share} leaves fewer than two slices to fit or "
                        f"to validate in a calibration window of {end} slices; choose a share nearer 0.25")
    return end - n_val


class SimulationFitter(Fitter):
    """Calibration by simulation of ``base`` (a ModelSpec) plus effects on ``runs`` (module docstring)."""

    name = "simulation"

    def __init__(self, runs: list[GridFields], ends: list[int], base: ModelSpec, calibration: dict,
                 exit: str = "measured", validation_share: float = 0.25, block_s: float = 1.0,
                 workers: Workers = SERIAL):
        self.runs, self.ends, self.base = runs, list(ends), base
        self.fit_ends = [validation_split(e, validation_share) for e in self.ends]
        self.calibration, self.exit, self.block_s, self.workers = dict(calibration), exit, float(block_s), workers
        self._validations: dict = {}

    def spec(self, effects: tuple, values: dict | None = None) -> ModelSpec:
        """The base spec with ``effects`` added: library effects with their parameters free (their
        constants fixed), the exit capacity as a free limit."""
        library = tuple(e for e in effects if e != EXIT_CAPACITY)
        free, start = list(self.base.free), dict(self.base.values)
        for name in library:
            effect = get_effect(name)
            free += [p for p in effect.parameters if p not in effect.constants and p not in free]
            start = {**effect.init, **effect.constants, **start}
        if EXIT_CAPACITY in effects and EXIT_CAPACITY not in free:
            free.append(EXIT_CAPACITY)
            start[EXIT_CAPACITY] = self.exit_flow()
        name = "+".join([self.base.name, *effects])
        return ModelSpec(name, self.base.first_order, (*self.base.effects, *library), tuple(free),
                         {**start, **(values or {})})

    def exit_flow(self) -> float:
        """The start of an exit capacity's fit (1/(m s)): the 90th percentile over the fitting slices
        of the measured specific flow rho v.n through the column next to the exit, clipped into the
        plausible range. Why not the configured start: a limit that does not bind has no derivative,
        so a fit started above every measured flow never moves; a capacity that limits the flow
        shows as a plateau of the measured outflow near it."""
        flows = []
        for f, end in zip(self.runs, self.fit_ends):
            column = -1 if f.scenario.v0[0] >= 0 else 0
            specific = f.values[:end, 0, :, column] * f.values[:end, 1, :, column]
            seen = np.isfinite(specific).any(axis=1)  # slices where someone was at the exit (an empty box: none)
            flow = np.nanmean(specific[seen], axis=1) * np.sign(f.scenario.v0[0] or 1.0) * (f.scenario.rho_max or 1.0)
            flows.append(flow)
        lo, hi, _ = PLAUSIBLE[EXIT_CAPACITY]
        flows = np.concatenate(flows)
        return float(np.clip(np.percentile(flows, 90), lo * 1.05, hi * 0.95)) if len(flows) else float(np.sqrt(lo * hi))

    def fit(self, effects: tuple, warm: Fit | None = None) -> Fit:
        """The base model with ``effects`` calibrated on the fitting slices: the base model from the
        configured start and ``warm``'s values (the better of the two), a trial from ``warm``'s
        values with the added effect at its start (a trial nests the model it extends, so it
        starts where that one ended)."""
        if warm is None:
            cal = calibrate_twice(self.runs, self.fit_ends, self.spec(tuple(effects)), {}, self.exit,
                                  self.calibration, self.workers)
        else:
            cal = calibrate(self.runs, self.fit_ends, self.spec(tuple(effects), warm.parameters), exit=self.exit,
                            **self.calibration)
        return Fit(tuple(effects), dict(cal.theta), float(cal.cost), bool(cal.converged), list(cal.at_bound), cal)

    def rank(self, fit: Fit, candidates: list[str]) -> list[Candidate]:
        library = [c for c in candidates if c != EXIT_CAPACITY]
        cal: Calibration = fit.detail
        traces = trace_candidates(self.runs, self.fit_ends, cal, library, self.calibration["horizon"],
                                  self.calibration["every"], self.exit) if library else []
        out = [Candidate(t.effect, t.share, t.parameter) for t in traces]
        if EXIT_CAPACITY in candidates:
            out.append(Candidate(EXIT_CAPACITY, None, EXIT_CAPACITY))
        return out

    def validate(self, fit: Fit) -> Validation:
        key = (fit.effects, tuple(sorted(fit.parameters.items())))
        if key not in self._validations:
            self._validations[key] = self.validation_of(fit.detail.spec, fit.parameters)
        return self._validations[key]

    def validation_of(self, spec: ModelSpec, theta: dict) -> Validation:
        """One forecast per run over its validation slices; the points where all fields are observed."""
        predicted, observed, blocks = [], [], []
        for k, (f, start, end) in enumerate(zip(self.runs, self.fit_ends, self.ends)):
            model, params, capacity = spec.build(theta, f.scenario.v0, f.scenario.rho_max or 1.0)
            window = Window(0, start - 1, end - start)
            forecast = simulate_windows([f], [window], model, params, self.exit, spec.first_order, capacity)[0][1:]
            truth = f.values[start:end]
            mask = f.interior()
            pred = np.moveaxis(forecast[:, :, mask], 1, 2)   # (slices, cells, 3)
            obs = np.moveaxis(truth[:, :, mask], 1, 2)
            ok = np.isfinite(obs).all(axis=2) & np.isfinite(pred).all(axis=2)
            dt = float(np.median(np.diff(f.times)))
            slice_block = (np.arange(end - start) * dt // self.block_s).astype(int)
            predicted.append(pred[ok])
            observed.append(obs[ok])
            blocks.append((k * 1_000_000 + np.broadcast_to(slice_block[:, None], ok.shape))[ok])
        return Validation(np.concatenate(predicted), np.concatenate(observed), np.concatenate(blocks))

    def residual(self, fit: Fit) -> dict:
        return residual_split(self.runs, self.fit_ends, fit.detail, self.calibration["horizon"],
                              self.calibration["every"], self.exit)

    def ranges(self, effect: str) -> dict | None:
        if effect == EXIT_CAPACITY:
            return {EXIT_CAPACITY: PLAUSIBLE[EXIT_CAPACITY][:2]}
        return None

    def strength(self, effect: str) -> str | None:
        return EXIT_CAPACITY if effect == EXIT_CAPACITY else strength_of(effect)
