"""Selectors: which candidate effects the residual supports, from their fits on the fitted state
against the noise floor and what they reach by chance on null twins.

A selector is built from ``diagnosis.selector`` ({name, **its rule}) and called as
``select(base, state, base_params, candidates, floor, null, twins)`` -> (first-round ranking with
each row's ``null_explained_fraction`` and ``significant``, the selected names, their parameters).
``null`` holds each candidate's explained fraction on the first twin, ``twins`` every twin's
(state, fitted parameters): independent noise draws of the declared model, fitted as the data were.

``score`` (the default) is a test with a stated false-alarm rate. For a candidate k, z_k is its
signed score on the data (attribution.score: the first-order chi2 the effect would remove, signed
by the direction it would move the residual) and z_k1..z_kK its scores on the K null twins, each
fitted exactly as the data were (a fresh network, the base fit's budget, its own seed). Under the
null a score is near-Gaussian, a linear functional of the residual; its spread depends on the
residual's correlation and on how the fit reconstructs the state, and its mean need not be 0: the
network's own reconstruction error of this flow projects onto the effect's direction in the data
and in every twin alike. Both are measured on the twins, never assumed. The two-sample ratio

    t_k = (z_k - mean_j z_kj) / (sd_j z_kj sqrt(1 + 1/K))

is then Student-t with K - 1 degrees of freedom, so its one-sided p-value is exact for any spread
and any shared offset (a ratio to the twins' root mean square alone is not: an offset of half a
spread raises its tail by 1.6x). With m candidates in a round, one is selected only when the
best has m p_k <= ``false_alarm`` (Bonferroni): on data with no effect, a diagnosis selects
something with probability at most ``false_alarm``. After an effect is selected the remaining
candidates are tested again against the model with the effects selected so far (their
parameters free), until none passes or ``per_round`` / ``max_effects`` are in.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from scipy import stats

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry
from crowd_pinn.diagnosis.attribution import effect_init, fit_parameters, rank, score, with_effects

__all__ = ["SELECTORS", "ForwardStepwise", "ScoreTest", "Selector", "null_ratio", "score_tests"]


class Selector(ABC):
    """What ``diagnosis.selector`` plugs in: ``select`` and the ``rule`` it reports."""

    @property
    @abstractmethod
    def rule(self) -> dict:
        """The selector's name and settings, as the report records them."""

    @abstractmethod
    def select(self, base, state, base_params: dict, candidates, floor: dict, null: dict, twins=()):
        """(first-round ranking, selected names, the selected model's parameters on the state)."""


SELECTORS = Registry("diagnosis.selector", Selector)


@SELECTORS.register("stepwise")
class ForwardStepwise(Selector):
    """Forward stepwise selection: add the best remaining candidate while it removes at least
    ``significance`` noise floors of residual energy, explains at least ``min_explained`` of the
    current residual and at least ``null_factor`` times what it explains on the twin; at most
    ``per_round`` from one fitted state (default: all ``max_effects``). Fixed multiples of the floor:
    no stated false-alarm rate."""

    def __init__(self, significance: float = 0.1, min_explained: float = 0.1, null_factor: float = 5.0,
                 max_effects: int = 2, per_round: int | None = None):
        self.significance, self.min_explained = float(significance), float(min_explained)
        self.null_factor, self.max_effects = float(null_factor), int(max_effects)
        self.per_round = int(per_round) if per_round is not None else self.max_effects  # all from one state

    @property
    def rule(self) -> dict:
        return {"name": "stepwise", "significance": self.significance, "min_explained": self.min_explained,
                "null_factor": self.null_factor, "max_effects": self.max_effects, "per_round": self.per_round}

    def significant(self, row: dict, null_fraction: float) -> bool:
        return (row["removed_floor_units"] >= self.significance
                and row["explained_fraction"] >= max(self.min_explained, self.null_factor * null_fraction))

    def select(self, base, state, base_params: dict, candidates, floor: dict, null: dict, twins=()):
        selected: list[str] = []
        _, first_params, first = rank(base, state, base_params, candidates, floor)
        for row in first:
            row["null_explained_fraction"] = float(null.get(row["effect"], 0.0))
            row["significant"] = bool(self.significant(row, row["null_explained_fraction"]))
        rows, params = first, first_params
        while rows and len(selected) < min(self.max_effects, self.per_round):
            best = rows[0]
            if not self.significant(best, float(null.get(best["effect"], 0.0))):
                break
            selected.append(best["effect"])
            params = best["params"]
            remaining = [k for k in candidates if k not in selected]
            if not remaining:
                break
            _, _, rows = rank(base, state, base_params, remaining, floor, current=selected)
        return first, selected, params


def fitted_with(base, state, params: dict, current, floor: dict) -> dict:
    """The parameters of base + current fitted on ``state`` (chi2), starting from ``params``."""
    if not current:
        return dict(params)
    init = {**{k: v for e in current for k, v in effect_init(e).items()}, **params}
    return fit_parameters(with_effects(base, current), state, init, floor)[0]


def null_ratio(z: float, null_z) -> tuple[float, float]:
    """(t, the spread it divides by) of a score against its K null scores: (z - their mean) over
    their standard deviation times sqrt(1 + 1/K), Student-t with K - 1 degrees of freedom."""
    K = len(null_z)
    spread = float(np.std(null_z, ddof=1) * np.sqrt(1.0 + 1.0 / K))
    shift = z - float(np.mean(null_z))
    return (shift / spread if spread > 0 else (np.inf if shift > 0 else 0.0)), spread


def score_tests(base, state, params: dict, twins, candidates, floor: dict, current=()) -> list[dict]:
    """Each candidate's score on the data and on every twin, against base + ``current`` refitted on
    each; rows {effect, z, null_z, null_spread, t, p} sorted by p (t: null_ratio; p: its one-sided
    Student-t tail with K - 1 degrees of freedom, K = len(twins) >= 2)."""
    model0 = with_effects(base, current)
    p_data = fitted_with(base, state, params, current, floor)
    p_twins = [fitted_with(base, s, p, current, floor) for s, p in twins]
    rows = []
    for k in candidates:
        z = score(model0, state, p_data, k, floor)
        null_z = [score(model0, s, p, k, floor) for (s, _), p in zip(twins, p_twins)]
        t, spread = null_ratio(z, null_z)
        rows.append({"effect": k, "z": z, "null_z": null_z, "null_spread": spread, "t": float(t),
                     "p": float(stats.t.sf(t, len(twins) - 1))})
    rows.sort(key=lambda r: r["p"])
    return rows


@SELECTORS.register("score")
class ScoreTest(Selector):
    """The score test against the twins (module docstring): each effect selected only when its
    Bonferroni-corrected p-value is at most ``false_alarm`` (the probability that a diagnosis of data
    without an effect selects one); at most ``per_round`` from one fitted state (1: each further
    effect is tested on the refit's own residual, pipeline.further_rounds) and ``max_effects`` in all."""

    def __init__(self, false_alarm: float = 0.05, max_effects: int = 2, per_round: int = 1):
        if isinstance(false_alarm, bool) or not isinstance(false_alarm, (int, float)) or not 0 < false_alarm < 1:
            raise ConfigError(f"diagnosis.selector.false_alarm must be a probability between 0 and 1 (e.g. 0.05), "
                              f"got {false_alarm!r}")
        for key, value in (("max_effects", max_effects), ("per_round", per_round)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"diagnosis.selector.{key} must be a whole number of effects (1 or more), got {value!r}")
        self.false_alarm, self.max_effects, self.per_round = float(false_alarm), max_effects, per_round

    @property
    def rule(self) -> dict:
        return {"name": "score", "false_alarm": self.false_alarm, "max_effects": self.max_effects,
                "per_round": self.per_round}

    def critical_t(self, candidates: int, twins: int) -> float:
        """The t a candidate must exceed in a round of ``candidates`` with ``twins`` null draws."""
        return float(stats.t.isf(self.false_alarm / max(candidates, 1), twins - 1))

    def select(self, base, state, base_params: dict, candidates, floor: dict, null: dict, twins=()):
        if len(twins) < 2:
            raise ConfigError(f"the score selector needs at least 2 null twins (diagnosis.twins), got {len(twins)}: "
                              f"the spread of their scores is its yardstick")
        _, first_params, first = rank(base, state, base_params, candidates, floor)
        selected: list[str] = []
        params = first_params
        remaining = [k for k in candidates if k not in base.effects]
        rounds = []
        while remaining and len(selected) < min(self.max_effects, self.per_round):
            tests = score_tests(base, state, first_params, twins, remaining, floor, selected)
            for row in tests:
                row["p_family"] = min(1.0, len(tests) * row["p"])
            rounds.append(tests)
            best = tests[0]
            if best["p_family"] > self.false_alarm:
                break
            selected.append(best["effect"])
            remaining = [k for k in remaining if k != best["effect"]]
        if selected:
            params = fitted_with(base, state, first_params, selected, floor)
        keys = ("z", "null_z", "null_spread", "t", "p", "p_family")
        for row in first:
            row["null_explained_fraction"] = float(null.get(row["effect"], 0.0))
            # the row's test in each round it was in: round 1 against the base model, round r against
            # the base model with the effects of rounds 1..r-1
            row["score"] = [{"round": i + 1, **{k: t[k] for k in keys}}
                            for i, tests in enumerate(rounds) for t in tests if t["effect"] == row["effect"]]
            row["significant"] = bool(row["score"] and row["score"][0]["p_family"] <= self.false_alarm)
        return first, selected, params
