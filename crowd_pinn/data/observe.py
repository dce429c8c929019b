"""What is observed: which fields at which training points (the paper's future work, partial data).

Each option returns (rows kept, mask): the mask (N, 3) is 1 where (rho, vx, vy) is observed and 0
where it is not, so the data residual r_data = mask * (u(X) - u_obs) puts no weight on what the
data do not hold (and the per-point block structure of the curvature methods is kept).

full:          every field at every point (the paper).
density_only:  rho only (head counts from cameras); velocity is unobserved.
velocity_only: vx, vy only, at a ``fraction`` of the points (tracked individuals).
sensors:       every field, only inside a few small fixed areas ``boxes`` [[xa, xb], [ya, yb]],
               at all times (cameras over a corridor).
gap:           every field, except in the time window ``window`` [ta, tb].
"""
from __future__ import annotations

import numpy as np

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry
from crowd_pinn.model import inside_boxes

__all__ = ["OBSERVATIONS", "density_only", "full", "gap", "observed_share", "sensors", "velocity_only"]

OBSERVATIONS = Registry("observe")


@OBSERVATIONS.register("full")
def full():
    return lambda obs, rng: (obs, np.ones((len(obs), 3)))


@OBSERVATIONS.register("density_only")
def density_only():
    return lambda obs, rng: (obs, np.tile([1.0, 0.0, 0.0], (len(obs), 1)))


@OBSERVATIONS.register("velocity_only")
def velocity_only(fraction: float = 1.0):
    if not 0 < float(fraction) <= 1:
        raise ConfigError(f"observe.fraction must lie in (0, 1], got {fraction}")

    def apply(obs, rng):
        keep = np.sort(rng.choice(len(obs), max(1, int(round(fraction * len(obs)))), replace=False))
        return obs[keep], np.tile([0.0, 1.0, 1.0], (len(keep), 1))
    return apply


@OBSERVATIONS.register("sensors")
def sensors(boxes=()):
    if not boxes:
        raise ConfigError("observe=sensors needs observe.boxes: a list of [[xa, xb], [ya, yb]] areas")

    def apply(obs, rng):
        inside = inside_boxes(obs[:, 1], obs[:, 2], boxes)
        if not inside.any():
            raise ConfigError(f"observe.boxes {boxes} contain no observation; put them inside the domain")
        return obs[inside], np.ones((int(inside.sum()), 3))
    return apply


@OBSERVATIONS.register("gap")
def gap(window=(1.0, 2.0)):
    ta, tb = (float(v) for v in window)
    if not tb > ta:
        raise ConfigError(f"observe.window must be [ta, tb] with ta < tb, got {list(window)}")

    def apply(obs, rng):
        keep = (obs[:, 0] < ta) | (obs[:, 0] > tb)
        return obs[keep], np.ones((int(keep.sum()), 3))
    return apply


def observed_share(mask: np.ndarray, n_full: int) -> float:
    """Observed field values over those of the full data set (N_full x 3)."""
    return float(mask.sum() / (3 * max(n_full, 1)))
