"""Selectors: which candidate effects the residual supports, from their fits on the fitted state
against the noise floor and the fractions they explain on the null twin (chance level).

A selector is built from ``diagnosis.selector`` ({name, **its rule}) and called as
``select(base, state, base_params, candidates, floor, null)`` -> (first-round ranking with each
row's ``null_explained_fraction`` and ``significant``, the selected names, their parameters).
"""
from __future__ import annotations

from crowd_pinn.core.registry import Registry
from crowd_pinn.diagnosis.attribution import rank

__all__ = ["SELECTORS", "ForwardStepwise"]

SELECTORS = Registry("diagnosis.selector")


@SELECTORS.register("stepwise")
class ForwardStepwise:
    """Forward stepwise selection: add the best remaining candidate while it removes at least
    ``significance`` noise floors of residual energy, explains at least ``min_explained`` of the
    current residual and at least ``null_factor`` times what it explains on the twin; at most
    ``max_effects`` effects."""

    def __init__(self, significance: float = 0.1, min_explained: float = 0.1, null_factor: float = 5.0,
                 max_effects: int = 2):
        self.significance, self.min_explained = float(significance), float(min_explained)
        self.null_factor, self.max_effects = float(null_factor), int(max_effects)

    @property
    def rule(self) -> dict:
        return {"name": "stepwise", "significance": self.significance, "min_explained": self.min_explained,
                "null_factor": self.null_factor, "max_effects": self.max_effects}

    def significant(self, row: dict, null_fraction: float) -> bool:
        return (row["removed_floor_units"] >= self.significance
                and row["explained_fraction"] >= max(self.min_explained, self.null_factor * null_fraction))

    def select(self, base, state, base_params: dict, candidates, floor: dict, null: dict):
        selected: list[str] = []
        _, first_params, first = rank(base, state, base_params, candidates, floor)
        for row in first:
            row["null_explained_fraction"] = float(null.get(row["effect"], 0.0))
            row["significant"] = bool(self.significant(row, row["null_explained_fraction"]))
        rows, params = first, first_params
        while rows and len(selected) < self.max_effects:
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
