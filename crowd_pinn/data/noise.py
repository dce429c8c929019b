"""Observation noise models (applied to training observations only; held-out data stay as read).

gaussian (eq. 15 of the paper): z~ = z + eta sigma_z xi, xi ~ N(0, 1), sigma_z the empirical
    standard deviation of z over the observations, for z in (rho, vx, vy).
outliers: sensor glitches; a fraction ``fraction`` of the rows get an error of ``scale`` sigma_z
    on every field, on top of gaussian noise of level ``level``.
correlated: a calibration drift common to all sensors: xi(t) is a smooth random process in t
    (a sum of random cosines with frequencies ~ N(0, 1/tau^2)), correlation time ``tau`` (s).
"""
from __future__ import annotations

import numpy as np

from crowd_pinn.core.config_checks import fraction as in_unit_range
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry

__all__ = ["FIELDS", "NOISE", "correlated", "gaussian", "no_noise", "outliers"]

NOISE = Registry("noise")
FIELDS = slice(3, 6)


def _sigma(obs):
    return obs[:, FIELDS].std(axis=0)


def _level(level: float) -> float:
    """eta of eq. 15: a fraction of each field's standard deviation, 0 to 1 (0.2 is 20 % noise)."""
    return in_unit_range(level, "noise.level")


@NOISE.register("none")
def no_noise(level: float = 0.0):
    if level != 0:
        raise ConfigError(f"noise=none adds no noise, so noise.level={level!r} would be ignored; "
                          f"choose noise=gaussian (or outliers, correlated) to add noise of that level")
    def apply(obs, rng):
        return obs.copy()
    return apply


@NOISE.register("gaussian")
def gaussian(level: float = 0.0):
    level = _level(level)

    def apply(obs, rng):
        out = obs.copy()
        out[:, FIELDS] += level * _sigma(obs) * rng.standard_normal((len(obs), 3))
        return out
    return apply


@NOISE.register("outliers")
def outliers(level: float = 0.0, fraction: float = 0.02, scale: float = 5.0):
    level, share = _level(level), in_unit_range(fraction, "noise.fraction")
    if scale < 0:
        raise ConfigError(f"noise.scale must be >= 0, got {scale!r}")

    def apply(obs, rng):
        out = gaussian(level)(obs, rng)
        hit = rng.random(len(obs)) < share
        out[hit, 3:6] += scale * _sigma(obs) * rng.standard_normal((hit.sum(), 3))
        return out
    return apply


@NOISE.register("correlated")
def correlated(level: float = 0.0, tau: float = 1.0):
    level = _level(level)
    if not tau > 0:
        raise ConfigError(f"noise.tau must be positive (a correlation time in s), got {tau!r}")

    def apply(obs, rng):
        # xi(t) = sum_j a_j cos(w_j t + phi_j): a random smooth process with correlation time ~ tau
        n_modes = 16
        w = rng.standard_normal(n_modes) / max(tau, 1e-9)
        phi = rng.uniform(0, 2 * np.pi, (n_modes, 3))
        xi = np.sqrt(2.0 / n_modes) * np.cos(obs[:, :1, None] * w[None, None, :].transpose(0, 2, 1) + phi[None]).sum(1)
        out = obs.copy()
        out[:, FIELDS] += level * _sigma(obs) * xi
        return out
    return apply
