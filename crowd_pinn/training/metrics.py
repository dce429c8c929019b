"""What a fit is scored by, defined once: relative parameter errors against a known truth and the
RMSE of the fitted fields at held-out observations."""
from __future__ import annotations

import numpy as np

__all__ = ["FIELDS", "field_rmse", "rel_errors", "relative_errors"]

FIELDS = ("rho", "vx", "vy")


def relative_errors(values: dict, truth: dict | None) -> dict[str, float]:
    """{parameter: |value - truth| / |truth|} for each parameter with a known truth; where the truth
    is 0 no relative error exists, and the absolute error |value| stands in for it."""
    if not truth:
        return {}
    return {k: abs(values[k] - truth[k]) / (abs(truth[k]) if truth[k] != 0 else 1.0) for k in values if k in truth}


def rel_errors(values: dict, truth: dict | None) -> dict[str, float]:
    """:func:`relative_errors` keyed as metrics: rel_error_<parameter>."""
    return {f"rel_error_{k}": v for k, v in relative_errors(values, truth).items()}


def field_rmse(problem, rows: np.ndarray | None) -> dict[str, float]:
    """RMSE of the problem's fitted (rho, vx, vy) at observation rows (t, x, y, rho, vx, vy); {} for
    no rows."""
    if rows is None or not len(rows):
        return {}
    err = problem.predict(rows[:, :3]) - rows[:, 3:6]
    return {k: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, k in enumerate(FIELDS)}
