"""The refit is a test, not a formality: an effect the selector picked on the residual is kept
only if the augmented model predicts the held-out observations better than the base model, and
its fitted parameters lie inside the effect's plausible range (Effect.plausible). Otherwise it
is reported as tried and rejected, and the model after the diagnosis stays the base model.

The held-out comparison is paired, point by point: with e_i the squared error of observation i
summed over the fields, each field scaled by its spread over the held-out set,

    d_i = e_i(base) - e_i(augmented),    gain = mean(d),    se = std(d) / sqrt(n),

and the augmented model wins when gain > z se (z = diagnosis.refit_z, 2 by default): better
beyond what the choice of held-out points alone would give. Where the held-out points are not
independent (a forecast's cells and time slices: an error made at one slice is carried to the next),
std(d) / sqrt(n) is far too small; given ``blocks`` (a block label per point, e.g. its time block),
se is the moving-block bootstrap's instead: the spread of mean(d) over resamples of whole blocks
(``block_bootstrap_se``). "base" here is the control: the base
model, from the base fit, trained on for as many iterations as the refit, so that a refit that wins
only by its longer training (an effect whose parameter goes to zero) does not count as a win. It must also win beyond the seed
spread: with base-model fits from other seeds (diagnosis.refit_seeds of them, fresh networks, the
base fit's budget), how much the held-out error moves when nothing but the fit's seed changes,

    s = mean_k |MSE(base) - MSE(base, seed k)| / MSE(base) * MSE(control),

and the gain must exceed it too. A gain inside either band, or a loss, rejects the effect. Why the
last factor: the seed fits stop at the base fit's budget, where the held-out error is still about
twice the control's, while the gain is measured at the control's; the move between seeds is taken
as a share of the error at its own budget and applied at the control's. Unscaled, a gain of 21 % of
the control's error was rejected by a spread of 11 % of the base fit's (viscosity, 4,096
collocation points: docs/diagnosis.md). Why the mean: one seed fit far from the rest is a sample of
the spread, not the spread (the maximum over seeds grows with their number).

It must also describe what the residual shows: the augmented model's own residual must leave at
most ``max_unexplained`` (diagnosis.refit_max_unexplained) of the base residual's excess over the
noise floor. Why: a refit can predict the held-out points a little better by the freedom one more
parameter gives the network while its residual stays as large as before; that is an effect outside
the library absorbed, not found (a mild slow-down zone kept as density relaxation, eta 1.04, with
alpha going from 15 % to 28 % off and 100 % of the excess left: docs/diagnosis.md).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from crowd_pinn.model import get_effect

__all__ = ["RefitVerdict", "block_bootstrap_se", "heldout_gain", "implausible", "judge_refit", "seed_spread"]


@dataclass
class RefitVerdict:
    kept: bool
    gain: float | None            # mean paired decrease of the scaled squared held-out error
    gain_se: float | None
    heldout_mse_base: float | None
    heldout_mse_after: float | None
    implausible: dict = field(default_factory=dict)  # {parameter: (value, low, high)}
    why: str = ""
    seed_spread: float | None = None    # the seed spread at the control's error level; None: no other seed
    heldout_mse_seeds: list = field(default_factory=list)
    heldout_mse_reference: float | None = None  # the base fit's, at the seed fits' budget
    unexplained: float | None = None    # share of the base residual's excess the refit leaves; None: not given

    def record(self) -> dict:
        return asdict(self)


def block_bootstrap_se(d: np.ndarray, blocks: np.ndarray, replicates: int = 2000, seed: int = 0) -> float:
    """The standard error of mean(d) when the points come in dependent blocks (``blocks``: a label
    per point, consecutive labels adjacent in time): the spread of mean(d) over moving-block
    resamples. With B blocks, a resample is ceil(B / k) runs of k consecutive blocks (k = round(B^(1/3)),
    the usual rate for the mean), each run starting at a random block; the points of the chosen
    blocks are pooled. With one point per block and k = 1 this is the ordinary bootstrap of the mean."""
    labels, index = np.unique(blocks, return_inverse=True)
    count = len(labels)
    if count < 2:
        return float("inf")  # one block: no spread can be measured, nothing can win beyond it
    sums, sizes = np.bincount(index, weights=d, minlength=count), np.bincount(index, minlength=count)
    run = max(1, int(round(count ** (1.0 / 3.0))))
    starts = np.random.default_rng(seed).integers(0, count - run + 1, size=(replicates, -(-count // run)))
    chosen = (starts[:, :, None] + np.arange(run)[None, None, :]).reshape(replicates, -1)
    means = sums[chosen].sum(axis=1) / sizes[chosen].sum(axis=1)
    return float(means.std(ddof=1))


def heldout_gain(pred_base: np.ndarray, pred_after: np.ndarray, observed: np.ndarray,
                 blocks: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """(gain, its standard error, scaled MSE of the base, of the augmented model) at the held-out
    rows; predictions and observations are (n, 3) (rho, vx, vy); ``blocks``: the rows' dependent
    blocks (module docstring), None for independent rows."""
    scale = np.maximum(observed.std(axis=0), 1e-12)
    e_base = (((pred_base - observed) / scale) ** 2).sum(axis=1)
    e_after = (((pred_after - observed) / scale) ** 2).sum(axis=1)
    d = e_base - e_after
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if blocks is None else block_bootstrap_se(d, np.asarray(blocks))
    return float(d.mean()), se, float(e_base.mean()), float(e_after.mean())


def implausible(effects, params: dict, ranges: dict | None = None) -> dict:
    """{parameter: (value, low, high)} of the effects' fitted parameters outside their range
    (the library's Effect.plausible; ``ranges`` {effect: {parameter: (low, high)}} for what a
    fitter adds outside the library, such as an exit capacity)."""
    out = {}
    for name in effects:
        plausible = (ranges or {}).get(name) or get_effect(name).plausible
        for key, (low, high) in plausible.items():
            # a relative 1e-9 of slack: a fit bounded in log space ends on exp(log(high)), not on high
            if key in params and not low * (1 - 1e-9) <= float(params[key]) <= high * (1 + 1e-9):
                out[key] = (float(params[key]), low, high)
    return out


def seed_spread(pred_reference, pred_seeds, observed, mse_level: float | None = None) -> tuple[float | None, list[float], float | None]:
    """(spread, [MSE(seed k)], MSE(reference)), scaled as in :func:`heldout_gain`: the mean over
    seeds k of |MSE(reference) - MSE(seed k)|, times ``mse_level`` / MSE(reference) where a level is
    given (module docstring); (None, [], None) without other seeds."""
    if not len(pred_seeds):
        return None, [], None
    mses = [heldout_gain(pred_reference, p, observed)[3] for p in pred_seeds]
    mse_reference = heldout_gain(pred_reference, pred_reference, observed)[2]
    spread = float(np.mean([abs(m - mse_reference) for m in mses]))
    if mse_level is not None:
        spread *= mse_level / max(mse_reference, 1e-300)
    return spread, mses, mse_reference


def judge_refit(effects, params_after: dict, pred_base, pred_after, heldout, z: float = 2.0,
                pred_seeds=(), pred_reference=None, unexplained: float | None = None,
                max_unexplained: float = 1.0, blocks=None, ranges: dict | None = None) -> RefitVerdict:
    """The verdict on the refit with ``effects`` added (module docstring). ``pred_base``: the
    held-out predictions of the model the refit must beat (the pipeline passes the control: the base
    model trained on with the refit's budget); ``pred_seeds``: those of base-model fits from other
    seeds, whose spread is measured against ``pred_reference`` (the base fit with the same budget as
    theirs; default ``pred_base``); ``unexplained``: the share of the base residual's excess the
    refit leaves, rejected above ``max_unexplained``; ``blocks``: the held-out rows' dependent
    blocks (the block bootstrap's standard error); ``ranges``: plausible ranges of what is not a
    library effect (:func:`implausible`)."""
    outside = implausible(effects, params_after, ranges)
    flaws = [f"{k} = {v:.3g} lies outside its plausible range [{lo:g}, {hi:g}]" for k, (v, lo, hi) in outside.items()]
    if unexplained is not None and unexplained > max_unexplained:
        flaws.append(f"it leaves {100 * unexplained:.0f} % of the base residual's excess over the noise floor "
                     f"(above {100 * max_unexplained:.0f} %, diagnosis.refit_max_unexplained): it does not describe "
                     f"what the residual shows")
    if heldout is None or len(heldout) < 3:
        why = "no held-out observations to test the refit on: the selection stands untested"
        return RefitVerdict(not flaws, None, None, None, None, outside, "; ".join([why, *flaws]),
                         unexplained=unexplained)
    observed = heldout[:, 3:6]
    gain, se, mse_base, mse_after = heldout_gain(pred_base, pred_after, observed, blocks)
    reference = pred_base if pred_reference is None else pred_reference
    spread, mse_seeds, mse_reference = seed_spread(reference, pred_seeds, observed, mse_base)
    reasons = []
    if not gain > z * se:
        kind = "its block-bootstrap standard error" if blocks is not None else "its standard error"
        if not np.isfinite(se):
            kind = "its block-bootstrap standard error (the held-out points fill one block: no spread can be measured)"
        reasons.append(f"the augmented model does not predict the held-out observations better (gain {gain:.3g} "
                       f"< {z:g} x {kind} {se:.3g}; scaled MSE {mse_base:.4g} -> {mse_after:.4g})")
    elif spread is not None and not gain > spread:
        reasons.append(f"its held-out gain {gain:.3g} is within the seed spread {spread:.3g} (scaled MSE of the base "
                       f"fit {mse_reference:.4g}, from other seeds {', '.join(f'{m:.4g}' for m in mse_seeds)}, at "
                       f"their budget; of the control {mse_base:.4g})")
    reasons += flaws
    kept = not reasons
    error = "its block-bootstrap standard error" if blocks is not None else "its standard error"
    beyond = f"{error} and the seed spread" if spread is not None else error
    why = f"kept: held-out error lower beyond {beyond}, values plausible" if kept else "rejected: " + "; ".join(reasons)
    return RefitVerdict(kept, gain, se, mse_base, mse_after, outside, why, spread, mse_seeds, mse_reference, unexplained)
