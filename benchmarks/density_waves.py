"""How the density pattern of a measured run moves: the width-averaged density anomaly (each
cell's deviation from its mean over the steady window) at x against the anomaly at x + d some
time later; the lag of the best correlation gives the speed at which the pattern travels
(positive: downstream, with the walkers; negative: upstream, as stop-and-go waves do).

    python benchmarks/density_waves.py [--runs uo-180-180-070 ...] [--out benchmarks/results/density_waves.md]

Fields as the forecast reads them (conf/data/hermes_corridor.yaml: kernel converter, 0.25 s,
0.2 m), scored interior cells only; the mean walking speed beside it, and how the mean speed
and density change over the window (by eighths).
"""
from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from forecast_study import RUNS, fields_of  # noqa: E402  (the study's fields, not a copy)


def pattern_speed(anomaly: np.ndarray, cells: int, dt: float, dx: float, max_lag: int = 40) -> tuple[float, float]:
    """(speed m/s, correlation) of the best lag between the anomaly at x and at x + cells dx."""
    best_lag, best = 0, -np.inf
    for lag in range(-max_lag, max_lag + 1):
        u = anomaly[max(0, -lag):len(anomaly) - max(0, lag), :-cells]
        v = anomaly[max(0, lag):len(anomaly) - max(0, -lag), cells:]
        corr = np.corrcoef(u.ravel(), v.ravel())[0, 1]
        if corr > best:
            best_lag, best = lag, corr
    return (cells * dx / (best_lag * dt) if best_lag else np.inf), float(best)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="*", default=RUNS)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "density_waves.md"))
    ap.add_argument("--data-root", default=os.environ.get("CROWD_PINN_REAL_DATA", str(
        ROOT.parent / "shared" / "data" / "real" / "hermes-2009-unidirectional-corridor")))
    a = ap.parse_args()
    lines = ["### How the density pattern moves (steady window, width-averaged anomaly)", "",
             "| run | anomaly RMS (rho / rho_max) | mean vx (m/s) | pattern speed over 1 m (corr.) | over 2 m (corr.) |",
             "|---|---|---|---|---|"]
    drift = []
    for run in a.runs:
        f = fields_of(run, "steady", a.data_root)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            inner = np.where(f.interior()[None], f.values, np.nan)
            rho = np.nanmean(inner[:, 0], axis=1)
            vx = float(np.nanmean(inner[:, 1]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rho = rho[:, np.isfinite(rho).any(axis=0)]
            anomaly = np.nan_to_num(rho - np.nanmean(rho, axis=0))  # a slice nobody is in: no anomaly
        dt, dx = float(f.times[1] - f.times[0]), float(f.x[1] - f.x[0])
        speeds = [pattern_speed(anomaly, int(round(d / dx)), dt, dx) for d in (1.0, 2.0)]
        lines.append(f"| {run} | {anomaly.std():.3f} | {vx:.2f} | " + " | ".join(f"{s:.2f} ({c:.2f})" for s, c in speeds) + " |")
        drift.append(f"| {run} | " + " | ".join(f"{v:.2f} / {r:.2f}" for v, r in eighths(inner, f.scenario.rho_max or 1.0)) + " |")
        print(lines[-1], flush=True)
    lines += ["", "### Mean vx (m/s) / mean density (persons/m^2) over the scored cells, by eighths of the steady window", "",
              "| run | " + " | ".join(f"{k}/8" for k in range(1, 9)) + " |", "|---|" + "---|" * 8] + drift
    Path(a.out).write_text("\n".join(lines) + "\n")


def eighths(inner: np.ndarray, rho_max: float) -> list[tuple[float, float]]:
    """(mean vx, mean density in persons/m^2) over each eighth of the window's slices."""
    parts = np.array_split(np.arange(len(inner)), 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return [(float(np.nanmean(inner[k, 1])), float(np.nanmean(inner[k, 0]) * rho_max)) for k in parts]


if __name__ == "__main__":
    main()
