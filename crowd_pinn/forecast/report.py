"""What a forecast writes: the table (markdown and a record), the forecast-against-measurement
maps (width-averaged density over x and forecast time) and the error over forecast time."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from crowd_pinn.forecast.calibrate import PLAUSIBLE, convergence_phrase
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.forecast.study import Row, best_baseline, far_distance, over_time, plausible_note
from crowd_pinn.forecast.trace import trace_lines

__all__ = ["FORECAST_FILES", "fit_phrase", "forecast_figures", "forecast_record", "markdown_table"]

FORECAST_FILES = ["forecast.json", "forecast.md", "forecast_maps.png", "forecast_error.png", "config.yaml"]


def forecast_record(f: GridFields, split: int, rows: list[Row], chosen: str | None, settings: dict) -> dict:
    best, best_far = best_baseline(rows), best_baseline(rows, far=True)
    distance = far_distance(f, settings.get("far_from_ends_m"))
    return {"dataset": f.name, "split_time": float(f.times[split]), "heldout_slices": int(len(f.times) - split),
            "scored_cells": int(f.interior().sum()), "exit": settings["exit"], "chosen": chosen,
            "boundary_data": f.scenario.extra.get("boundary_data"), "sensor_reach_m": f.sensor_reach,
            "far_distance_m": distance, "far_cells": int(f.far_cells(distance).sum()),
            "best_baseline": best, "best_baseline_far": best_far, "rows": [r.record(best, best_far) for r in rows],
            "notes": [n for r in rows if r.calibration is not None for n in [plausible_note(r.calibration)] if n]}


def markdown_table(record: dict) -> str:
    far = record.get("far_distance_m")
    lines = [f"# Forecast of {record['dataset']}: t >= {record['split_time']:.2f} s "
             f"({record['heldout_slices']} slices, {record['scored_cells']} scored cells, exit {record['exit']})", "",
             f"Boundary data: {record.get('boundary_data') or 'as converted'}; far cells: the "
             f"{record.get('far_cells', 0)} scored cells at least {far if far is not None else float('nan'):g} m "
             "from every open side.", "",
             "| forecast | kind | rho | vx | vy | rho / best baseline | vx / best baseline | far: rho / best | far: vx / best "
             "| parameters | fit |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    nan = float("nan")
    for r in record["rows"]:
        params = ", ".join(f"{k} {v:.3g}" for k, v in (r.get("parameters") or {}).items())
        mark = " (chosen)" if r["name"] == record["chosen"] else ""
        lines.append(f"| {r['name']}{mark} | {r['kind']} | {r['rmse_rho']:.4f} | {r['rmse_vx']:.4f} | {r['rmse_vy']:.4f} "
                     f"| {r.get('ratio_rho', nan):.3f} | {r.get('ratio_vx', nan):.3f} | {r.get('ratio_far_rho', nan):.3f} "
                     f"| {r.get('ratio_far_vx', nan):.3f} | {params} | {fit_phrase(r)} |")
    lines += [""] + [f"- {n}" for n in record["notes"]]
    spans = record.get("intervals") or {}
    if spans:
        lines += ["", f"90 % block-bootstrap intervals of {record['chosen']}:", ""]
        for name, v in spans.items():
            verdict = "identified" if v["identified"] else f"NOT identified ({v['why']})"
            lines.append(f"- {name}: [{v['low']:.3g}, {v['high']:.3g}] {PLAUSIBLE[name][2]}, {verdict}")
    if record.get("trace"):
        lines += trace_lines(record["trace"])
    return "\n".join(lines) + "\n"


def fit_phrase(row: dict) -> str:
    """How a calibrated row's fit ended, from its record: converged or not, and why."""
    if row.get("kind") != "calibrated":
        return ""
    if "converged" not in row:  # a record written before fits reported their convergence
        return f"{row.get('evaluations', '?')} simulations, convergence not recorded"
    return convergence_phrase(row["converged"], row["stop"], row["evaluations"], row["optimality"])


def forecast_figures(out_dir: Path, f: GridFields, split: int, rows: list[Row], chosen: str | None) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import warnings

    truth = f.values[split - 1:]
    show = [r for r in rows if r.kind != "calibrated" or r.name == chosen]
    extent = [f.x[0], f.x[-1], f.times[-1], f.times[split - 1]]

    def across(values):  # width-averaged rho (t, x); a cell never observed stays out
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(values[:, 0], axis=1)

    panels = [("measured", across(truth))] + [(r.name, across(r.forecast)) for r in show]
    by_name = {r.name: r for r in rows}
    residual = across(by_name[chosen].forecast) - across(truth) if chosen in by_name else None
    fig, axes = plt.subplots(1, len(panels) + (residual is not None), figsize=(3 * (len(panels) + 1), 4), sharey=True)
    top = max(0.1, float(np.nanmax(truth[:, 0])))
    for ax, (name, profile) in zip(axes, panels):
        ax.imshow(profile, aspect="auto", extent=extent, vmin=0, vmax=top, cmap="viridis")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x (m)")
    if residual is not None:  # where the chosen model's forecast is too dense (red) or too light (blue)
        span = max(1e-6, float(np.nanmax(np.abs(residual))))
        image = axes[-1].imshow(residual, aspect="auto", extent=extent, vmin=-span, vmax=span, cmap="RdBu_r")
        axes[-1].set_title(f"{chosen} - measured", fontsize=9)
        axes[-1].set_xlabel("x (m)")
        fig.colorbar(image, ax=axes[-1], fraction=0.08)
    axes[0].set_ylabel("t (s)")
    fig.suptitle(f"{f.name}: width-averaged density, forecast window")
    fig.tight_layout()
    maps = out_dir / "forecast_maps.png"
    fig.savefig(maps, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    tau = f.times[split - 1:] - f.times[split - 1]
    for name, err in over_time(rows, f, split).items():
        ax.plot(tau[1:], err[1:], label=name, lw=2 if name == chosen else 1)
    ax.set_xlabel("forecast time (s)")
    ax.set_ylabel("rho RMSE (scored cells)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    error = out_dir / "forecast_error.png"
    fig.savefig(error, dpi=110)
    plt.close(fig)
    return [maps, error]
