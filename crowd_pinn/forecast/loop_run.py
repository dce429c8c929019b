"""crowd-pinn-diagnose on measured fields: the loop (diagnosis/loop.py) with the simulation fitter
(forecast/loop_fitter.py), then the base and the final model recalibrated on the whole calibration
window and scored on the held-out forecast window beside the baselines, on the same cells.

What a user has at forecast time: the loop sees only the calibration window (it fits on its first
part and validates on its last); the forecast window enters only the final table.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.diagnosis.loop import close_loop, loop_lines
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.forecast.loop_fitter import SimulationFitter, loop_candidates
from crowd_pinn.forecast.report import forecast_record, markdown_table
from crowd_pinn.forecast.study import ladder_specs, run_table
from crowd_pinn.forecast.workers import Workers

__all__ = ["LOOP_FILES", "base_spec", "before_after", "loop_figure", "loop_markdown", "simulation_loop"]

LOOP_FILES = ["diagnosis.json", "diagnosis.md", "loop_residual.png", "config.yaml"]


def base_spec(forecast: dict, name: str):
    """The loop's base model: ``name`` of forecast.models, at forecast.start."""
    specs = {s.name: s for s in ladder_specs(forecast["models"], forecast["start"])}
    if name not in specs:
        raise ConfigError(f"diagnosis.simulation.base = '{name}' is not a model of forecast.models; "
                          f"choose one of {', '.join(specs)}")
    return specs[name]


def simulation_loop(fields: GridFields, split: int, forecast: dict, loop: dict, z: float, max_effects: int,
                    runs: list[GridFields] | None = None, ends: list[int] | None = None, progress=print) -> dict:
    """The loop on ``runs``' calibration windows (default: ``fields`` up to ``split``), then the
    before-and-after table on ``fields``' forecast window; returns diagnosis.json's record."""
    base = base_spec(forecast, loop.get("base", "fundamental_diagram"))
    candidates = loop_candidates(loop.get("candidates"))
    calibration = forecast["calibration"]
    with Workers(int(forecast.get("workers", 1)), int(forecast.get("threads", 1))) as workers:
        fitter = SimulationFitter(runs or [fields], ends or [split], base, calibration, forecast["exit"],
                                  float(loop.get("validation_share", 0.25)), float(loop.get("block_s", 1.0)), workers)
        result = close_loop(fitter, candidates, int(loop.get("refits", 2)), max_effects, z, progress,
                            float(loop.get("min_gain", 0.02)))
        # both recalibrated on the whole window, each started from its own loop fit (and the final
        # one also from the base's recalibrated values: run_table's second start)
        start = fitter.spec((), result.base.parameters)
        final = fitter.spec(result.final.effects, result.final.parameters)
        specs = [start] if final.name == start.name else [start, final]
        rows, _ = run_table(fields, split, specs, forecast["exit"], calibration, 0.0, progress, runs, ends, None,
                            workers, forecast.get("far_from_ends_m"))
    table = forecast_record(fields, split, rows, specs[-1].name, forecast)
    record = {"dataset": fields.name, "fitter": "simulation", "loop": result.record(), "forecast": table,
              "before_after": before_after(table, start.name, specs[-1].name)}
    return record


def before_after(table: dict, base: str, final: str) -> dict:
    """The base and the final model's forecast ratios to the best baseline (all scored cells and far)."""
    rows = {r["name"]: r for r in table["rows"]}
    keys = ("ratio_rho", "ratio_vx", "ratio_far_rho", "ratio_far_vx", "rmse_rho", "rmse_vx")
    return {role: {"model": name, **{k: rows[name].get(k) for k in keys}} for role, name in (("before", base),
                                                                                           ("after", final))}


def loop_markdown(record: dict) -> str:
    """diagnosis.md: the loop's table, the before-and-after forecast and the full forecast table."""
    loop, ba = record["loop"], record["before_after"]
    fields = lambda r: ", ".join(f"{k} {100 * v:.0f} %" for k, v in r["fields"].items())
    lines = [f"# The loop on {record['dataset']} (simulation fitter)", "",
             f"Base model: {', '.join(f'{k} {v:.3g}' for k, v in loop['base']['parameters'].items())}; cost "
             f"{loop['base']['cost']:.5g}. Its calibration residual: {fields(loop['residual_before'])}.", ""]
    lines += loop_lines(loop)
    lines += ["", f"Final residual: {fields(loop['residual_after'])}.", "",
              "| forecast window | model | rho / best baseline | vx / best baseline | far: rho / best | far: vx / best |",
              "|---|---|---|---|---|---|"]
    nan = float("nan")
    for role in ("before", "after"):
        r = ba[role]
        lines.append(f"| {role} | {r['model']} | {r.get('ratio_rho') or nan:.3f} | {r.get('ratio_vx') or nan:.3f} | "
                     f"{r.get('ratio_far_rho') or nan:.3f} | {r.get('ratio_far_vx') or nan:.3f} |")
    return "\n".join(lines) + "\n\n" + markdown_table(record["forecast"])


def loop_figure(record: dict, path: Path) -> Path:
    """Where the residual sits along the corridor, before and after the loop, and its split by field."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loop = record["loop"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.6), gridspec_kw={"width_ratios": [3, 1]})
    for key, label in (("residual_before", "base"), ("residual_after", "final")):
        r = loop[key]
        ax.plot(r["x"], r["along_x"], label=f"{label} (cost {loop['base' if label == 'base' else 'final']['cost']:.4g})")
        bx.bar(np.arange(3) + (0.4 if label == "final" else 0.0), list(r["fields"].values()), width=0.4, label=label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("share of the calibration cost per column")
    ax.legend(fontsize=8)
    bx.set_xticks(np.arange(3) + 0.2, ["rho", "vx", "vy"])
    bx.set_ylabel("share by field")
    fig.suptitle(f"{record['dataset']}: the calibration residual before and after the loop "
                 f"(kept: {', '.join(loop['kept']) or 'nothing'})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
