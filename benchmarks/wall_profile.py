"""The speed of individual pedestrians against their distance to the nearer wall, on the 1.8 m
HERMES corridor runs (steady window, inside the 8 m measurement box): the direct measurement,
without any kernel, of the slow-down near walls that the library's ``wall_slowdown`` effect
models (target speed v_e (1 - wall_drop exp(-d / wall_width))).

    python benchmarks/wall_profile.py [--out benchmarks/results/wall_profile.md]

For each run: the mean walking speed (PedPy individual velocities along the corridor) in 0.15 m
bands of distance d to the nearer wall, over the mean in the central band (d >= 0.6 m), and the
share of pedestrian-frames in each band (the lateral density profile).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
RUNS = ["uo-050-180-180", "uo-060-180-180", "uo-070-180-180", "uo-145-180-180", "uo-180-180-180", "uo-180-180-070",
        "uo-180-180-095"]
BANDS = np.array([0.0, 0.15, 0.3, 0.45, 0.6, 0.9])  # m from the nearer wall; the corridor's half width is 0.9


def band_speeds(run: str, data_root: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """(mean speed per band over the central band's, share of pedestrian-frames per band, frames)."""
    from crowd_pinn.data.trajectories import analysed_frames, load, rotated_states, rotation

    cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "data" / "hermes_corridor.yaml"))
    tr = load(data_root / f"{run}.txt", cfg["unit"], cfg["fps"])
    first, last = analysed_frames(tr.data.data, cfg["box"], cfg["frames"])
    states = rotated_states(tr, rotation(cfg["walking_direction"]), cfg["frame_step"])
    raw = tr.data.data.set_index(["id", "frame"])[["x", "y"]]
    states = states.join(raw, on=["id", "frame"])
    (x0, x1), (y0, y1) = cfg["box"]["x"], cfg["box"]["y"]
    keep = states["frame"].between(first, last) & states["x"].between(x0, x1) & states["y"].between(y0, y1)
    s = states[keep]
    distance = np.minimum(s["x"] - x0, x1 - s["x"]).to_numpy()  # the walls are x = 0 and x = 1.8 in the file
    speed = s["vx"].to_numpy()  # along the corridor (rotated to +x)
    band = np.clip(np.digitize(distance, BANDS) - 1, 0, len(BANDS) - 2)
    means = np.array([speed[band == b].mean() if (band == b).any() else np.nan for b in range(len(BANDS) - 1)])
    share = np.bincount(band, minlength=len(BANDS) - 1) / len(band)
    return means / means[-1], share, last - first + 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "wall_profile.md"))
    ap.add_argument("--data-root", default=os.environ.get("CROWD_PINN_REAL_DATA", str(
        ROOT.parent / "shared" / "data" / "real" / "hermes-2009-unidirectional-corridor")))
    a = ap.parse_args()
    heads = [f"{lo:.2f}-{hi:.2f} m" for lo, hi in zip(BANDS[:-1], BANDS[1:])]
    lines = ["### Walking speed by distance to the nearer wall, over the central band's (share of pedestrian-frames)", "",
             "| run | frames | " + " | ".join(heads) + " |", "|---|---|" + "---|" * len(heads)]
    for run in RUNS:
        ratio, share, frames = band_speeds(run, Path(a.data_root))
        lines.append(f"| {run} | {frames} | " + " | ".join(f"{r:.3f} ({100 * w:.0f} %)" for r, w in zip(ratio, share)) + " |")
        print(lines[-1], flush=True)
    Path(a.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
