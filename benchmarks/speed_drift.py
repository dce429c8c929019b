"""What the calibrated diagram cannot follow on the measured corridor (docs/real-data.md, "The loop
on measured data"): per 1.8 m HERMES run, the walking speed and the density, averaged across the
corridor and over 2 s, near the entrance, in the middle and near the exit of the box, over the
steady window. A speed that drifts while the density stays put is no function of the density.

    python benchmarks/speed_drift.py [--runs uo-145-180-180 ...]

Writes benchmarks/results/speed_drift.json and docs/figures/real_speed_drift.png. The fields are
those crowd-pinn-forecast reads (benchmarks/forecast_study.py converts and caches them).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from forecast_study import RUNS, fields_of  # noqa: E402  (benchmarks/forecast_study.py)

ROOT = Path(__file__).resolve().parents[1]
PLACES = {"entrance": 0.1, "middle": 0.5, "exit": 0.9}  # where along the box, as a share of its length
AVERAGE_S = 2.0


def drift(run: str, data_root: str) -> dict:
    """{place: {t, speed, density}} of one run: width averages over AVERAGE_S blocks."""
    f = fields_of(run, "steady", data_root)
    dt = float(f.times[1] - f.times[0])
    block = max(1, int(round(AVERAGE_S / dt)))
    n = len(f.times) // block
    out = {"run": run, "x": {}, "places": {}}
    for place, share in PLACES.items():
        j = int(round(share * (len(f.x) - 1)))
        column = f.values[: n * block, :, :, j]  # (t, field, y)
        # cells nobody is near carry no observation (NaN): the means are over the observed ones
        speed = np.nanmean(column[:, 1].reshape(n, block * column.shape[2]), axis=1)
        density = np.nanmean(np.nan_to_num(column[:, 0]).reshape(n, block * column.shape[2]), axis=1)
        out["x"][place] = float(f.x[j])
        out["places"][place] = {"speed": speed.tolist(), "density": density.tolist()}
    out["t"] = (f.times[: n * block].reshape(n, block).mean(axis=1)).tolist()
    first, last = (slice(0, max(1, n // 4)), slice(n - max(1, n // 4), n))
    out["change"] = {place: {"speed": float(np.nanmean(v["speed"][last]) - np.nanmean(v["speed"][first])),
                             "density": float(np.mean(v["density"][last]) - np.mean(v["density"][first]))}
                     for place, v in out["places"].items()}
    return out


def plot(records: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(records), figsize=(2.6 * len(records), 4.6), sharey="row", squeeze=False)
    for k, rec in enumerate(records):
        for place, values in rec["places"].items():
            axes[0, k].plot(rec["t"], values["speed"], label=f"{place} (x = {rec['x'][place]:.1f} m)")
            axes[1, k].plot(rec["t"], values["density"])
        axes[0, k].set_title(rec["run"], fontsize=9)
        axes[1, k].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("speed vx (m/s)")
    axes[1, 0].set_ylabel("density (rho_max)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Width-averaged speed and density over the steady window, 2 s means", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", default=RUNS)
    ap.add_argument("--data-root", default=str(ROOT.parent / "shared" / "data" / "real" / "hermes-2009-unidirectional-corridor"))
    args = ap.parse_args(argv)
    records = [drift(run, args.data_root) for run in args.runs]
    out = ROOT / "benchmarks" / "results" / "speed_drift.json"
    out.write_text(json.dumps(records, indent=1))
    plot(records, ROOT / "docs" / "figures" / "real_speed_drift.png")
    for rec in records:
        print(rec["run"], ", ".join(f"{p}: speed {c['speed']:+.2f} m/s, density {c['density']:+.3f}"
                                    for p, c in rec["change"].items()))


if __name__ == "__main__":
    main()
