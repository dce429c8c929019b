"""Forecast errors on the scored cells: RMSE per field over a window, and over forecast time."""
from __future__ import annotations

import numpy as np

__all__ = ["FIELD_NAMES", "error_over_time", "rmse"]

FIELD_NAMES = ("rho", "vx", "vy")


def rmse(forecast: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """{rho, vx, vy: RMSE} over the slices of ``truth`` (nt, 3, ny, nx) and the cells in ``mask``
    (ny, nx) where the truth is observed (rho normalized, velocities in m/s)."""
    out = {}
    for k, name in enumerate(FIELD_NAMES):
        err = (forecast[:, k] - truth[:, k])[:, mask]
        ok = np.isfinite(err)
        out[name] = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else float("nan")
    return out


def error_over_time(forecast: np.ndarray, truth: np.ndarray, mask: np.ndarray, field: int = 0) -> np.ndarray:
    """(nt,) RMSE of one field at each forecast slice."""
    err = (forecast[:, field] - truth[:, field])[:, mask]
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.nanmean(err ** 2, axis=1))
