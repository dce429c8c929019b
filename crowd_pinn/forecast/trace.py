"""Tracing a calibrated simulation's residual to the effects it lacks: a score (Lagrange
multiplier) test per candidate, and where the residual sits.

At the calibrated values theta* of a model, each candidate effect of the library enters with its
strength parameter s at the floor of its plausible range (where the effect is all but absent; its
shape parameters at their initial values). One forward-mode pass through the solver at theta*
gives dr/dtheta, shared by every candidate, and one pass per candidate with a single tangent
gives its residual r and dr/ds there (forecast/calibrate.py): J = [dr/dtheta, dr/ds], the
information at the restricted fit, as the score test takes it. The Gauss–Newton model of the
cost predicts how much of it a step in (theta, s) removes:

    fall(theta, s) = 1/2 g^T (J^T J)^-1 g,     g = J^T r
    explained share = (fall(theta, s) - fall(theta)) / (1/2 r^T r)

fall(theta) is what the base parameters alone could still remove (about 0 at a converged fit),
so the share is the candidate's own: the score statistic over the cost. A step that lowers s below
its floor explains nothing (the effect would need a negative strength). The statistic is the same
in s and in log s (a rescaling of one coordinate), so the ranking does not depend on how the
parameter is written. It is a linearization at the floor: an effect whose residual bends in s
(a pressure law's sound speed grows as sqrt(kappa)) can explain more than it promises, and two
effects with similar terms (a pressure law and anticipation both push against density gradients)
can trade places. So ``refit_top`` refits the best-scored few with their strength free, and ranks
them by the share the refit actually removes.

``residual_split`` says where the residual sits: its share per field (the continuity equation's
rho against the momentum equation's vx, vy) and per position along the corridor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crowd_pinn.forecast.calibrate import (PLAUSIBLE, Calibration, ModelSpec, field_scales, residual_jacobian,
                                          shooting_windows, window_residuals)
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.model import EFFECTS, get_effect

__all__ = ["Trace", "refit_top", "residual_split", "strength_of", "trace_candidates", "trace_lines", "trace_record"]


@dataclass
class Trace:
    effect: str
    parameter: str          # the strength parameter the test frees
    share: float            # the share of the calibration cost its term explains (score test)
    suggested: float        # s after the Gauss–Newton step, clipped to the plausible range
    refit_share: float | None = None  # the share an actual refit with s free removed (refit_top)
    refit: Calibration | None = None

    def record(self) -> dict:
        out = {"effect": self.effect, "parameter": self.parameter, "share": self.share, "suggested": self.suggested,
               "refit_share": self.refit_share}
        if self.refit is not None:
            out.update(refit_parameters=self.refit.theta, refit_cost=self.refit.cost, refit_converged=self.refit.converged)
        return out


def strength_of(effect: str) -> str:
    """The parameter that sets an effect's size (its first one that is not a constant)."""
    e = get_effect(effect)
    return next(p for p in e.parameters if p not in e.constants)


def predicted_fall(J: np.ndarray, r: np.ndarray) -> tuple[float, np.ndarray]:
    """(1/2 g^T (J^T J)^-1 g, the Gauss–Newton step) for g = J^T r."""
    g, H = J.T @ r, J.T @ J
    step = -np.linalg.lstsq(H + 1e-12 * np.trace(H) * np.eye(len(g)), g, rcond=None)[0]
    return float(-(g @ step) - 0.5 * step @ H @ step), step


def trace_candidates(runs: list[GridFields], ends: list[int], cal: Calibration, candidates=None, horizon: int = 16,
                     every: int = 16, exit: str = "measured") -> list[Trace]:
    """The candidates (library effects; default all that ``cal``'s model lacks) ranked by the
    share of ``cal``'s calibration cost their term explains (module docstring), largest first."""
    windows = shooting_windows(runs, ends, horizon, every)
    scales = field_scales(runs, ends)
    names = [n for n in (candidates if candidates is not None else EFFECTS.names()) if n not in cal.spec.effects]
    base_values = {**cal.spec.values, **cal.theta}
    r0, J0 = residual_jacobian(runs, windows, cal.spec, {k: base_values[k] for k in cal.spec.free}, scales, exit)
    base_fall = predicted_fall(J0, r0)[0] if cal.spec.free else 0.0
    cost = 0.5 * float(r0 @ r0)
    out = []
    for name in names:
        effect, s = get_effect(name), strength_of(name)
        lo, hi, _ = PLAUSIBLE[s]
        values = {**base_values, **{k: v for k, v in effect.init.items() if k != s}, **effect.constants, s: lo}
        # one tangent, in s: at its floor the effect is all but absent, so the base parameters'
        # columns are J0's (the information matrix at the restricted fit, as the score test takes it)
        only_s = ModelSpec(f"{cal.spec.name}+{name}", cal.spec.first_order, (*cal.spec.effects, name), (s,), values)
        r, J_s = residual_jacobian(runs, windows, only_s, {s: values[s]}, scales, exit)
        fall, step = predicted_fall(np.hstack([J0, J_s]), r)
        grows = step[-1] > 0  # the step in log s: the effect must get stronger to help
        share = max(fall - base_fall, 0.0) / cost if grows and cost > 0 else 0.0
        out.append(Trace(name, s, share, float(np.clip(lo * np.exp(min(step[-1], 50.0)), lo, hi))))
    return sorted(out, key=lambda t: -t.share)


def residual_split(runs: list[GridFields], ends: list[int], cal: Calibration, horizon: int = 16, every: int = 16,
                   exit: str = "measured") -> dict:
    """Where ``cal``'s calibration residual sits: {"fields": {rho, vx, vy: share of the cost},
    "x": cell centres along the corridor, "along_x": (nx,) share of the cost per column}."""
    windows = shooting_windows(runs, ends, horizon, every)
    scales = field_scales(runs, ends)
    r = window_residuals(runs, windows, cal.spec, {**cal.spec.values, **cal.theta}, scales, exit)[0]
    f0 = runs[0]
    by_field, by_x, at = np.zeros(3), np.zeros(len(f0.x)), 0
    for w in windows:
        mask = runs[w.run].interior()
        n = w.length * 3 * int(mask.sum())
        part = r[at:at + n].reshape(w.length, 3, -1) ** 2
        at += n
        by_field += part.sum(axis=(0, 2))
        columns = np.nonzero(mask)[1]  # the x index of each scored cell, in mask order
        np.add.at(by_x, columns, part.sum(axis=(0, 1)))
    total = max(float(by_field.sum()), 1e-300)
    return {"fields": dict(zip(("rho", "vx", "vy"), (by_field / total).tolist())), "x": f0.x.tolist(),
            "along_x": (by_x / total).tolist()}


def refit_top(runs: list[GridFields], ends: list[int], cal: Calibration, traces: list[Trace], count: int = 2,
              calibration: dict | None = None, exit: str = "measured") -> list[Trace]:
    """The ``count`` best-scored candidates refitted from ``cal``'s values with their strength (and
    the base parameters) free: each gets ``refit_share`` = 1 - refit cost / base cost. Returns the
    traces, refitted ones first in order of refit share, the others after in score order."""
    from crowd_pinn.forecast.calibrate import calibrate

    settings = dict(calibration or {})
    done = []
    for t in [t for t in traces if t.share > 0][:count]:
        effect = get_effect(t.effect)
        values = {**cal.spec.values, **cal.theta, **{k: v for k, v in effect.init.items()}, **effect.constants}
        spec = ModelSpec(f"{cal.spec.name}+{t.effect}", cal.spec.first_order, (*cal.spec.effects, t.effect),
                         (*cal.spec.free, t.parameter), values)
        t.refit = calibrate(runs, ends, spec, exit=exit, **settings)
        t.refit_share = 1.0 - t.refit.cost / cal.cost if cal.cost > 0 else 0.0
        done.append(t)
    rest = [t for t in traces if t not in done]
    return sorted(done, key=lambda t: -t.refit_share) + rest


def trace_record(runs, ends, cal: Calibration, settings: dict, calibration: dict, exit: str) -> dict:
    """forecast.trace for the chosen model: the candidates scored, the best ``refits`` refitted,
    and where the residual sits; a record for forecast.json."""
    candidates = settings.get("candidates")
    traces = trace_candidates(runs, ends, cal, candidates, calibration["horizon"], calibration["every"], exit)
    ranked = refit_top(runs, ends, cal, traces, int(settings.get("refits", 2)), calibration, exit)
    return {"model": cal.spec.name, "cost": cal.cost, "candidates": [t.record() for t in ranked],
            "residual": residual_split(runs, ends, cal, calibration["horizon"], calibration["every"], exit)}


def trace_lines(trace: dict) -> list[str]:
    """The markdown section of a trace record."""
    fields = trace["residual"]["fields"]
    x, along = np.array(trace["residual"]["x"]), np.array(trace["residual"]["along_x"])
    order = np.argsort(-along)
    half = order[:int(np.searchsorted(np.cumsum(along[order]), 0.5)) + 1]  # the columns holding half the cost
    lines = ["", f"Trace of {trace['model']}'s calibration residual (cost {trace['cost']:.4f}): "
             f"rho {fields['rho']:.0%}, vx {fields['vx']:.0%}, vy {fields['vy']:.0%} of it; half of it in "
             f"{len(half)} of {len(x)} columns, x = {x[half].min():.1f} to {x[half].max():.1f} m.", "",
             "| candidate | parameter | score test: share explained | refit: share removed | refit value |",
             "|---|---|---|---|---|"]
    for c in trace["candidates"]:
        refit = "-" if c["refit_share"] is None else f"{c['refit_share']:.1%}"
        value = f"{c['refit_parameters'][c['parameter']]:.3g}" if c.get("refit_parameters") else "-"
        lines.append(f"| {c['effect']} | {c['parameter']} | {c['share']:.1%} | {refit} | {value} |")
    return lines
