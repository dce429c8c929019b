"""The continuity residual of converted HERMES fields (docs/real-data.md): central differences of
rho_t + div(rho v) on the converted grid, against the RMS of its two terms, for the kernel
converter (density and flux from one kernel) and PedPy's profiles (density x speed profile).

    python benchmarks/continuity.py [--slice-frames 4 8] [--out benchmarks/results/continuity.json]

Writes the result file and docs/real-data.md's CONTINUITY block.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

__all__ = ["residual", "table"]

ROOT = Path(__file__).resolve().parents[1]
RUNS = ["uo-050-180-180", "uo-060-180-180", "uo-070-180-180", "uo-145-180-180", "uo-180-180-070", "uo-180-180-095",
        "uo-180-180-180"]


def residual(ds) -> tuple[float, float, float]:
    from crowd_pinn.forecast import GridFields
    f = GridFields.of(ds)
    rho, vx, vy = f.values[:, 0], f.values[:, 1], f.values[:, 2]
    qx, qy = rho * vx, rho * vy
    dt, h, k = f.times[1] - f.times[0], f.x[1] - f.x[0], f.y[1] - f.y[0]
    rho_t = (rho[2:, 1:-1, 1:-1] - rho[:-2, 1:-1, 1:-1]) / (2 * dt)
    div = (qx[1:-1, 1:-1, 2:] - qx[1:-1, 1:-1, :-2]) / (2 * h) + (qy[1:-1, 2:, 1:-1] - qy[1:-1, :-2, 1:-1]) / (2 * k)
    rms = lambda a: float(np.sqrt(np.nanmean(a ** 2)))
    return rms(rho_t + div), rms(rho_t), rms(div)


def table(result: dict) -> str:
    """The CONTINUITY block: RMS of the residual and of its two terms, kernel against profiles."""
    lines = ["| run | slice | kernel: residual / rho_t / div | profiles: residual / rho_t / div | "
             "kernel residual / profiles residual |", "|---|---|---|---|---|"]
    for r in result["rows"]:
        k, p = r["kernel"], r["profiles"]
        lines.append(f"| {r['run']} | {r['slice_s']:.2f} s | {k[0]:.4f} / {k[1]:.4f} / {k[2]:.4f} | "
                     f"{p[0]:.4f} / {p[1]:.4f} / {p[2]:.4f} | {k[0] / p[0]:.2f} |")
    return "\n".join(lines) + "\n"


def main():
    from omegaconf import OmegaConf
    from crowd_pinn.data.trajectories import to_dataset
    ap = argparse.ArgumentParser()
    ap.add_argument("--slice-frames", type=int, nargs="*", default=[4, 8])
    ap.add_argument("--data-root", default=os.environ.get("CROWD_PINN_REAL_DATA", str(
        ROOT.parent / "shared" / "data" / "real" / "hermes-2009-unidirectional-corridor")))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "continuity.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "real-data.md")
    a = ap.parse_args()
    base = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "data" / "hermes_corridor.yaml"))
    rows = []
    for run in RUNS:
        for sf in a.slice_frames:
            row = {"run": run, "slice_frames": sf, "slice_s": sf / 16}
            for method in ("kernel", "profiles"):
                d = {**base, "root": a.data_root, "run": f"{run}.txt", "flux_method": method, "slice_frames": sf}
                row[method] = list(residual(to_dataset(d)))
            rows.append(row)
            print(table({"rows": [row]}).splitlines()[-1], flush=True)
    result = {"rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    replace_block(a.docs, "CONTINUITY", table(result))


if __name__ == "__main__":
    main()
