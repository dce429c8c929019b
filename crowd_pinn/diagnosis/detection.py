"""Detection limits: how strong each library effect must be for this diagnosis to select it on
these data, so that "nothing selected" says what could not have been seen.

The score test (selection.py) selects candidate k when t_k = (z_k - mean z_kj) / s_k exceeds t*,
the Student-t quantile (K - 1 degrees of freedom) of its round at the stated false-alarm rate, with
z_kj its scores on the K null twins and s_k = sd_j z_kj sqrt(1 + 1/K). To learn what an effect of
magnitude m does to z_k, it is injected into the twin: the declared model plus k at m_inj
(``diagnosis.detection.inject``), simulated from the base fit's state, observed like the data with
the twin's noise and fitted as the twins were. Its score, less the twins' mean,

    z_inj - mean_j z_kj = g m_inj + e

measures the gain g, the score one unit of magnitude adds through everything the pipeline does to
it (the PINN's reconstruction takes part of an effect into the state). To first order in m, t_k is
then noncentral t with K - 1 degrees of freedom and noncentrality g m / s_k, and

    power(m) = P(T_{K-1}(g m / s_k) > t*).

The detection limit is the m at ``diagnosis.detection.power`` (0.8). Its range comes from g's own
error, s_k / m_inj (one injected draw). The limit is that of the test; a selected effect must then
still pass the refit test (refit_verdict.py).
"""
from __future__ import annotations

import numpy as np
from scipy import optimize, stats

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.diagnosis.attribution import effect_init, magnitude
from crowd_pinn.diagnosis.selection import null_ratio
from crowd_pinn.model import get_effect

__all__ = ["check_detection", "detection_power", "injected_values", "limit_record", "magnitude_at_power"]


def check_detection(detection, candidates) -> dict | None:
    """diagnosis.detection: null (no limits) or {power: (0, 1), inject: {effect: magnitude > 0}};
    one sentence naming the key otherwise."""
    if not detection:
        return None
    power = detection.get("power", 0.8)
    if isinstance(power, bool) or not isinstance(power, (int, float)) or not 0 < power < 1:
        raise ConfigError(f"diagnosis.detection.power must be a probability between 0 and 1 (e.g. 0.8), got {power!r}")
    inject = detection.get("inject") or {}
    for name, value in inject.items():
        if name not in candidates:
            raise ConfigError(f"diagnosis.detection.inject.{name}: '{name}' is not one of diagnosis.candidates "
                              f"({', '.join(candidates)}); remove it or add it there")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ConfigError(f"diagnosis.detection.inject.{name} must be a positive magnitude of "
                              f"{magnitude(name)}, got {value!r}")
    return {"power": float(power), "inject": {k: float(v) for k, v in inject.items()}}


def detection_power(m, gain: float, spread: float, critical: float, twins: int):
    """P(the score test with ``twins`` null draws selects an effect of magnitude m): the noncentral
    t tail (twins - 1 degrees of freedom) above ``critical``."""
    delta = gain * np.asarray(m, dtype=float) / spread
    return stats.nct.sf(critical, twins - 1, delta)


def magnitude_at_power(power: float, gain: float, spread: float, critical: float, twins: int) -> float:
    """The magnitude detected with probability ``power`` (inf when the gain is not positive)."""
    if not gain > 0:
        return float("inf")
    f = lambda m: float(detection_power(m, gain, spread, critical, twins)) - power  # noqa: E731
    hi = spread / gain
    while f(hi) < 0:
        hi *= 2
    return float(optimize.brentq(f, 0.0, hi, xtol=1e-6 * hi))


def injected_values(name: str, m: float) -> dict:
    """The injected effect's parameters: its magnitude at m, the others at their starting values."""
    return {**effect_init(name), magnitude(name): float(m)}


def limit_record(name: str, m_inj: float, z_inj: float, null_z, critical: float, power: float) -> dict:
    """One effect's detection limit from its injected score and its null scores (module docstring)."""
    K = len(null_z)
    _, spread = null_ratio(z_inj, null_z)
    gain = (z_inj - float(np.mean(null_z))) / m_inj
    err = spread / m_inj
    limit = magnitude_at_power(power, gain, spread, critical, K)
    span = [magnitude_at_power(power, gain + err, spread, critical, K),
            magnitude_at_power(power, gain - err, spread, critical, K)]
    grid = np.linspace(0.0, 3.0 * m_inj, 31)
    return {"effect": name, "parameter": magnitude(name), "unit": get_effect(name).units.get(magnitude(name), ""),
            "injected": m_inj, "z_injected": z_inj, "null_spread": spread, "gain": gain, "gain_error": err,
            "critical_t": critical, "twins": K, "power_goal": power,
            "power_at_injected": float(detection_power(m_inj, gain, spread, critical, K)),
            "limit": limit, "limit_range": span,
            "curve": {"magnitude": grid.tolist(),
                      "power": np.atleast_1d(detection_power(grid, gain, spread, critical, K)).tolist()}}
