"""The loop, on any fitter: fit the base model, rank every candidate effect by the share of the
residual its term explains, add the best, refit, and keep it only if it forecasts data the fits
never saw better beyond their spread, with values inside their plausible range; repeat while
effects are kept.

    fit_0 = fitter.fit(())                        the base model
    round k:  ranked = fitter.rank(fit_k, rest)   the candidates' shares (a score test, or None:
                                                  not scoreable, refitted anyway)
              for the best ``refits`` of them:    trial = fitter.fit(fit_k.effects + (e,), warm=fit_k)
                                                  verdict = judge_refit(trial against fit_k on the
                                                  validation data, blocked), and a gain of at
                                                  least min_gain of the validation error
              the kept trial of largest validation gain becomes fit_k+1; no kept trial
                                                  ends the loop

A fitter supplies the fits and the data they are judged on (``Fitter``); the refit test is the one
the PINN diagnosis uses (refit_verdict.judge_refit), with its standard error from a block bootstrap
where the validation points are dependent (a forecast's cells and time slices). The simulation
fitter (forecast/loop_fitter.py) calibrates by simulation on the first part of a calibration window
and validates on its last part: the forecast window that a table scores is never seen by the loop.

Why the validation gain picks among kept trials, not the calibration cost: the loop is for the
forecast, and a term that fits the calibration window's noise lowers the cost without forecasting
better (on a measured run, pressure lowered the cost more than anticipation while anticipation
removed more of the validation error).

Why a trial is refitted, not taken from its score: the score test is a linearization where the
effect is all but absent; an effect whose term bends in its strength can do more or less than it
promised, and two effects with similar terms trade places (forecast/trace.py).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from crowd_pinn.diagnosis.refit_verdict import RefitVerdict, judge_refit

__all__ = ["Candidate", "Fit", "Fitter", "LoopResult", "LoopStep", "Validation", "close_loop", "loop_lines"]


@dataclass
class Fit:
    """A fitted model: its added effects, its parameter values and calibration cost."""

    effects: tuple
    parameters: dict
    cost: float
    converged: bool = True
    at_bound: list = field(default_factory=list)
    detail: object = None  # the fitter's own record (a Calibration, a problem)


@dataclass
class Candidate:
    effect: str
    share: float | None      # share of the residual its term explains (score test); None: not scoreable
    parameter: str | None = None


@dataclass
class Validation:
    """Predictions and observations (n, 3: rho, vx, vy) at the validation points, and their
    dependent blocks (a label per point; None: independent points)."""

    predicted: np.ndarray
    observed: np.ndarray
    blocks: np.ndarray | None = None


class Fitter(ABC):
    """What the loop needs of a fitter (declared, as the optimizers' base class is)."""

    name = "fitter"

    @abstractmethod
    def fit(self, effects: tuple, warm: Fit | None = None) -> Fit:
        """The base model with ``effects`` added, fitted (from ``warm``'s values where given)."""

    @abstractmethod
    def rank(self, fit: Fit, candidates: list[str]) -> list[Candidate]:
        """``candidates`` scored on ``fit``'s residual, best first (unscoreable ones last)."""

    @abstractmethod
    def validate(self, fit: Fit) -> Validation:
        """``fit``'s predictions at the data no fit saw."""

    @abstractmethod
    def residual(self, fit: Fit) -> dict:
        """Where ``fit``'s residual sits (per field, per place): a record."""

    def ranges(self, effect: str) -> dict | None:
        """Plausible ranges of what the fitter adds outside the effect library (None: the library's)."""
        return None

    def strength(self, effect: str) -> str | None:
        """The parameter that sets the effect's size: a trial with it on its range's edge is not
        identified inside the range (None: do not check)."""
        return None


@dataclass
class LoopStep:
    round: int
    effect: str
    share: float | None          # the score test's share
    cost_before: float
    cost_after: float
    verdict: RefitVerdict
    parameters: dict
    kept: bool

    @property
    def cost_fall(self) -> float:
        return 1.0 - self.cost_after / self.cost_before if self.cost_before > 0 else 0.0

    def record(self) -> dict:
        return {"round": self.round, "effect": self.effect, "share": self.share, "cost_before": self.cost_before,
                "cost_after": self.cost_after, "cost_fall": self.cost_fall, "parameters": self.parameters,
                "kept": self.kept, "why": self.verdict.why, "validation": self.verdict.record()}


@dataclass
class LoopResult:
    fitter: str
    base: Fit
    final: Fit
    steps: list[LoopStep]
    rankings: list[list[Candidate]]
    residual_before: dict
    residual_after: dict

    def record(self) -> dict:
        fit = lambda f: {"effects": list(f.effects), "parameters": f.parameters, "cost": f.cost,
                         "converged": f.converged, "at_bound": list(f.at_bound)}
        return {"fitter": self.fitter, "base": fit(self.base), "final": fit(self.final),
                "kept": list(self.final.effects[len(self.base.effects):]),
                "unexplained_share": self.final.cost / self.base.cost if self.base.cost > 0 else 0.0,
                "steps": [s.record() for s in self.steps],
                "rankings": [[{"effect": c.effect, "share": c.share, "parameter": c.parameter} for c in r]
                             for r in self.rankings],
                "residual_before": self.residual_before, "residual_after": self.residual_after}


def judge(fitter: Fitter, current: Fit, trial: Fit, effect: str, z: float, min_gain: float = 0.0) -> RefitVerdict:
    """The refit test of ``trial`` (``current`` + ``effect``) on the fitter's validation data, the
    added strength's edge check, and the gain's size: at least ``min_gain`` of the current
    model's validation error. Why the last: the paired differences of two nearly equal
    forecasts are nearly deterministic, so an effect that changes nothing can win by many
    standard errors of nothing (a linear drag at 0.01 1/s, cost unchanged to five digits)."""
    before, after = fitter.validate(current), fitter.validate(trial)
    heldout = np.concatenate([np.zeros_like(after.observed), after.observed], axis=1)  # judge_refit's layout
    ranges = fitter.ranges(effect)
    verdict = judge_refit([effect], trial.parameters, before.predicted, after.predicted, heldout, z,
                          blocks=after.blocks, ranges={effect: ranges} if ranges else None)
    strength = fitter.strength(effect)
    if strength is not None and strength in trial.at_bound:
        why = (f"{strength} = {trial.parameters[strength]:.3g} sits on the edge of its plausible range: "
               f"the effect is not identified inside it")
        verdict.kept = False
        verdict.why = (verdict.why + "; " + why) if verdict.why.startswith("rejected") else "rejected: " + why
    if verdict.kept and verdict.gain is not None and verdict.gain < min_gain * verdict.heldout_mse_base:
        verdict.kept = False
        verdict.why = (f"rejected: its validation gain is {100 * verdict.gain / verdict.heldout_mse_base:.2f} % of the "
                       f"validation error, below the {100 * min_gain:g} % an added effect must bring "
                       f"(diagnosis.simulation.min_gain)")
    if not trial.converged and verdict.kept:
        verdict.kept = False
        verdict.why = "rejected: the refit did not converge"
    return verdict


def close_loop(fitter: Fitter, candidates, refits: int = 2, max_effects: int = 3, z: float = 2.0,
               progress=print, min_gain: float = 0.0) -> LoopResult:
    """The loop (module docstring); ``refits``: how many of each round's best-ranked candidates
    are refitted (every unscoreable one is, besides); ``min_gain``: the smallest share of the
    validation error a kept trial must remove (:func:`judge`)."""
    base = fitter.fit(())
    progress(f"{fitter.name}: base model fitted, cost {base.cost:.5g}")
    current, steps, rankings, round_ = base, [], [], 0
    while len(current.effects) - len(base.effects) < max_effects:
        rest = [c for c in candidates if c not in current.effects]
        if not rest:
            break
        round_ += 1
        progress(f"{fitter.name}: round {round_}, scoring {len(rest)} candidates on the residual")
        ranked = fitter.rank(current, rest)
        rankings.append(ranked)
        progress(f"{fitter.name}: round {round_}, " + ", ".join(
            f"{c.effect} {'not scoreable' if c.share is None else f'{c.share:.1%}'}" for c in ranked))
        scored = [c for c in ranked if c.share is not None and c.share > 0][:refits]
        tries = scored + [c for c in ranked if c.share is None]
        kept = None
        for cand in tries:
            trial = fitter.fit(current.effects + (cand.effect,), warm=current)
            verdict = judge(fitter, current, trial, cand.effect, z, min_gain)
            step = LoopStep(round_, cand.effect, cand.share, current.cost, trial.cost, verdict, trial.parameters,
                            verdict.kept)
            steps.append(step)
            progress(f"{fitter.name}: round {round_}, + {cand.effect}: cost {current.cost:.5g} -> {trial.cost:.5g}, "
                     f"{verdict.why}")
            if verdict.kept and (kept is None or verdict.gain > kept[1].verdict.gain):
                kept = (trial, step)
        if kept is None:
            break
        for s in steps:  # of this round's kept trials only the one that forecasts the validation data best
            if s.round == round_ and s is not kept[1] and s.kept:
                s.kept = False
                s.verdict.why = (f"passed the test, but {kept[1].effect} passed too and forecast the validation "
                                 f"data better (gain {kept[1].verdict.gain:.3g} against {s.verdict.gain:.3g})")
        current = kept[0]
    return LoopResult(fitter.name, base, current, steps, rankings, fitter.residual(base),
                      fitter.residual(current) if current is not base else fitter.residual(base))


def loop_lines(record: dict) -> list[str]:
    """The loop's table in markdown: each trial with its score, its cost fall, its validation gain
    and the verdict's reason."""
    lines = ["| round | effect | score-test share | calibration cost fall | validation MSE before → after | verdict |",
             "|---|---|---|---|---|---|"]
    for s in record["steps"]:
        v = s["validation"]
        share = "not scoreable" if s["share"] is None else f"{s['share']:.1%}"
        mse = "-" if v["heldout_mse_base"] is None else f"{v['heldout_mse_base']:.4g} → {v['heldout_mse_after']:.4g}"
        lines.append(f"| {s['round']} | {s['effect']} | {share} | {s['cost_fall']:.1%} | {mse} | "
                     f"{'**kept**' if s['kept'] else 'rejected'}: {s['why'].removeprefix('kept: ').removeprefix('rejected: ')} |")
    kept = record["kept"] or ["nothing"]
    lines += ["", f"Kept: {', '.join(kept)}; the final model leaves {record['unexplained_share']:.1%} of the base "
                  f"model's calibration cost."]
    return lines
