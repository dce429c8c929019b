"""crowd-pinn-forecast: calibrate models by simulation on the first part of a measured run and
forecast the held-out rest from its measured start state and boundary data, beside the baselines
(persistence, per-cell mean, Weidmann's LWR). The method: crowd_pinn/forecast/.

    crowd-pinn-forecast data=hermes_corridor data.run=uo-180-180-095.txt [forecast.exit=free]
    crowd-pinn-forecast data=dataset data.path=DIR            # a converted data set (crowd-pinn-convert)
    crowd-pinn-forecast ... forecast.pinn_run=RUN_DIR          # adds the PINN's extrapolation row
    crowd-pinn-forecast ... data.runs=[A.txt,B.txt]            # calibrated on A and B together, forecasts data.run
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from crowd_pinn.cli.entry import CONFIG_PATH, check_paths, hydra_context, hydra_log, run_command, torch_threads
from crowd_pinn.core.owned_dir import claim_run_dir
from crowd_pinn.core.runtime import configure, on_device, resolve_device
from crowd_pinn.data.sources import check_serves, open_source
from crowd_pinn.forecast import GridFields, forecast_boundaries
from crowd_pinn.forecast.calibrate import check_jacobian
from crowd_pinn.forecast.pinn_row import pinn_extrapolation
from crowd_pinn.forecast.report import FORECAST_FILES, forecast_figures, forecast_record, markdown_table
from crowd_pinn.forecast.study import chosen_intervals, ladder_specs, run_table
from crowd_pinn.forecast.trace import trace_record
from crowd_pinn.forecast.workers import Workers
from crowd_pinn.reporting.outputs import write_json
from crowd_pinn.tracking.run import tracked_run
from crowd_pinn.tracking.store import job_experiment

__all__ = ["calibration_runs", "hydra_main", "load_fields", "main", "prepare_measured", "run"]

log = logging.getLogger("crowd_pinn")


def load_fields(data: dict, run_file: str | None = None) -> GridFields:
    """The data config's run (or ``run_file`` in its folder) on its grid."""
    if run_file is not None:
        data = {**data, "run": run_file}
    ds, where, notes = open_source(data)
    for n in notes:
        log.info(n)
    fields = GridFields.of(ds, where)
    fields.name = Path(where).stem
    return fields


def calibration_runs(config: dict, target: GridFields):
    """(runs, ends) to calibrate on: the target's own window, or data.runs (shared parameters)."""
    other = config["data"].get("runs")
    if not other:
        return None, None
    check_serves(config["data"], "several_runs", "data.runs")
    share = float(config["forecast"]["heldout_share"])
    runs = [load_fields(config["data"], name) for name in other]
    return runs, [r.split_index(share) for r in runs]


def prepare_measured(config: dict, command: str, files: list[str]):
    """What a command on measured fields does before any run opens: threads, the run directory
    claimed for ``files``, the data on its grid with its split, the boundary series and the
    Jacobian checked, the device resolved (forecast.device). Returns (out_dir, Hydra choices,
    fields, split, device)."""
    settings = config["forecast"]
    device = resolve_device(settings.get("device", "auto"), "forecast.device")  # a missing GPU: one sentence, no run
    configure(torch_threads(settings.get("threads", 1)), "tuned")
    out_dir, choices, _ = hydra_context()
    check_paths(out_dir.resolve(), config["tracking"]["uri"])
    claim_run_dir(out_dir, command, files, hydra_log())
    fields = load_fields(config["data"])
    split = fields.split_index(float(settings["heldout_share"]))
    forecast_boundaries(fields, settings["exit"])  # an open side without its series: refused before any run
    check_jacobian(settings["calibration"].get("jacobian", "exact"))
    return out_dir, choices, fields, split, device


def run(cfg: DictConfig) -> dict:
    # compose
    config = OmegaConf.to_container(cfg, resolve=True)
    settings = config["forecast"]
    out_dir, choices, fields, split, device = prepare_measured(config, "crowd-pinn-forecast", FORECAST_FILES)
    specs = ladder_specs(settings["models"], settings["start"])
    runs, ends = calibration_runs(config, fields)
    extra = {}
    if settings.get("pinn_run"):
        extra["pinn_extrapolation"] = pinn_extrapolation(settings["pinn_run"], fields, split)
    from mlflow.tracking import MlflowClient

    exp_id, sweep_parent = job_experiment(config["tracking"]["uri"], config["tracking"]["experiment"])
    client = MlflowClient(config["tracking"]["uri"])
    tags = {**{k: str(v) for k, v in choices.items() if not k.startswith("hydra")}, "command": "forecast"}
    if sweep_parent:
        tags["mlflow.parentRunId"] = sweep_parent
    # run
    with tracked_run(client, exp_id, "forecast", tags, params=config) as tracked:
        start = time.time()
        # every tensor the solver makes lands on the device (torch's default-device context), the
        # worker processes' too
        with on_device(device), Workers(int(settings.get("workers", 1)), int(settings.get("threads", 1))) as workers:
            rows, chosen = run_table(fields, split, specs, settings["exit"], settings["calibration"],
                                     float(settings["min_gain"]), log.info, runs, ends, extra, workers,
                                     settings.get("far_from_ends_m"))
            intervals = chosen_intervals(rows, chosen, runs or [fields], ends or [split],
                                         int(settings.get("bootstrap", 0)), settings["calibration"], settings["exit"],
                                         workers)
            trace = chosen_trace(rows, chosen, runs or [fields], ends or [split], settings)
        record = {**forecast_record(fields, split, rows, chosen, settings), "intervals": intervals, "trace": trace,
                  "wall_s": time.time() - start, "mlflow_run_id": tracked.run_id}
        outputs = [write_json(out_dir / "forecast.json", record), out_dir / "forecast.md"]
        outputs[1].write_text(markdown_table(record), encoding="utf-8")
        outputs += forecast_figures(out_dir, fields, split, rows, chosen)
        tracked.metrics.add({f"{r['name']}_rmse_{k}": r[f"rmse_{k}"] for r in record["rows"] for k in ("rho", "vx", "vy")}, 0)
        tracked.set_tag("chosen", chosen or "none")
        tracked.log_outputs(outputs)
    # report
    print(markdown_table(record))
    log.info(f"forecast: {out_dir / 'forecast.json'}")
    return record


def chosen_trace(rows, chosen, runs, ends, settings: dict) -> dict | None:
    """forecast.trace.enabled: the chosen model's residual traced to the library's effects."""
    options = settings.get("trace") or {}
    row = next((r for r in rows if r.name == chosen), None)
    if not options.get("enabled") or row is None or row.calibration is None:
        return None
    log.info(f"tracing {chosen}'s calibration residual to the library's effects")
    return trace_record(runs, ends, row.calibration, options, settings["calibration"], settings["exit"])


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="forecast")
def hydra_main(cfg: DictConfig) -> float:
    record = run_command(run, cfg)
    return float(min(r["rmse_rho"] for r in record["rows"]))



def main():
    """The console script (crowd_pinn.cli.commands), also for ``python -m crowd_pinn.cli.forecast``."""
    from crowd_pinn.cli.commands import launch

    return launch("forecast")

if __name__ == "__main__":
    main()
