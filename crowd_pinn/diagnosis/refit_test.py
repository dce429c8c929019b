"""The refit is a test, not a formality: an effect the selector picked on the residual is kept
only if the augmented model predicts the held-out observations better than the base model, and
its fitted parameters lie inside the effect's plausible range (Effect.plausible). Otherwise it
is reported as tried and rejected, and the model after the diagnosis stays the base model.

The held-out comparison is paired, point by point: with e_i the squared error of observation i
summed over the fields, each field scaled by its spread over the held-out set,

    d_i = e_i(base) - e_i(augmented),    gain = mean(d),    se = std(d) / sqrt(n),

and the augmented model wins when gain > z se (z = diagnosis.refit_z, 2 by default): better
beyond what the choice of held-out points alone would give. A gain inside that band, or a loss,
rejects the effect. (The spread between fits from other seeds is not in se: it would cost one
more pair of fits per seed.)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from crowd_pinn.model import get_effect

__all__ = ["RefitTest", "heldout_gain", "implausible", "refit_test"]


@dataclass
class RefitTest:
    kept: bool
    gain: float | None            # mean paired decrease of the scaled squared held-out error
    gain_se: float | None
    heldout_mse_base: float | None
    heldout_mse_after: float | None
    implausible: dict = field(default_factory=dict)  # {parameter: (value, low, high)}
    why: str = ""

    def record(self) -> dict:
        return asdict(self)


def heldout_gain(pred_base: np.ndarray, pred_after: np.ndarray, observed: np.ndarray) -> tuple[float, float, float, float]:
    """(gain, its standard error, scaled MSE of the base, of the augmented model) at the held-out
    rows; predictions and observations are (n, 3) (rho, vx, vy)."""
    scale = np.maximum(observed.std(axis=0), 1e-12)
    e_base = (((pred_base - observed) / scale) ** 2).sum(axis=1)
    e_after = (((pred_after - observed) / scale) ** 2).sum(axis=1)
    d = e_base - e_after
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))), float(e_base.mean()), float(e_after.mean())


def implausible(effects, params: dict) -> dict:
    """{parameter: (value, low, high)} of the effects' fitted parameters outside their range."""
    out = {}
    for name in effects:
        for key, (low, high) in get_effect(name).plausible.items():
            if key in params and not low <= float(params[key]) <= high:
                out[key] = (float(params[key]), low, high)
    return out


def refit_test(effects, params_after: dict, pred_base, pred_after, heldout, z: float = 2.0) -> RefitTest:
    """The verdict on the refit with ``effects`` added (module docstring)."""
    outside = implausible(effects, params_after)
    if heldout is None or len(heldout) < 3:
        why = "no held-out observations to test the refit on: the selection stands untested"
        return RefitTest(not outside, None, None, None, None, outside, why if not outside else why + "; implausible values")
    gain, se, mse_base, mse_after = heldout_gain(pred_base, pred_after, heldout[:, 3:6])
    better = gain > z * se
    reasons = []
    if not better:
        reasons.append(f"the augmented model does not predict the held-out observations better (gain {gain:.3g} "
                       f"< {z:g} x its standard error {se:.3g}; scaled MSE {mse_base:.4g} -> {mse_after:.4g})")
    reasons += [f"{k} = {v:.3g} lies outside its plausible range [{lo:g}, {hi:g}]" for k, (v, lo, hi) in outside.items()]
    kept = better and not outside
    why = "kept: held-out error lower beyond its standard error, values plausible" if kept else "rejected: " + "; ".join(reasons)
    return RefitTest(kept, gain, se, mse_base, mse_after, outside, why)
