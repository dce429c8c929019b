"""One fit as one MLflow run: the config as params, the metric history, result.json, history.csv
and the figures beside the run and in MLflow (tracking.tracked_run ends it FINISHED, KILLED or
FAILED with what was logged kept). crowd-pinn-train runs one; a diagnosis runs one per fit."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import OmegaConf

from crowd_pinn.reporting.outputs import fit_figures, write_history, write_json
from crowd_pinn.tracking.run import tracked_run
from crowd_pinn.training.loop import fit
from crowd_pinn.training.metrics import field_rmse, relative_errors

__all__ = ["FitPlan", "tracked_fit"]

log = logging.getLogger("crowd_pinn")


@dataclass
class FitPlan:
    """How long and how a fit runs: its iterations, logging, checkpoints and time budget."""

    iterations: int
    log_every: int
    progress: bool = True
    checkpoint_every: int = 0
    max_wall_s: float | None = None
    start: tuple | None = None  # a restored checkpoint (ckpt.restore)
    figures: bool = True  # trainer.figures


def tracked_fit(config: dict, composed, data, problem, stages, plan: FitPlan, out_dir: Path, client,
                experiment_id: str, run_name: str, tags: dict) -> dict:
    """Run the fit inside a tracked run; returns result.json's record."""
    uri = config["tracking"]["uri"]
    tags = {**tags, "data.source": data.source, "torch.threads": str(torch.get_num_threads())}
    with tracked_run(client, experiment_id, run_name, tags, params=config) as run:
        log.info(f"MLflow store: {uri} (experiment id {experiment_id}, run {run.run_id}); open it with: "
                 f"mlflow ui --backend-store-uri {uri}")
        (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(composed, resolve=True))
        run.log_artifact(out_dir / "config.yaml")
        t_start = time.perf_counter()
        history, terms = fit(problem, stages, plan.iterations, plan.log_every, data.dataset.scenario.truth,
                             progress=plan.progress, on_log=lambda r: run.metrics.add(r, r["iteration"]),
                             checkpoint=out_dir / "checkpoint.pt", checkpoint_every=plan.checkpoint_every,
                             start=plan.start, max_wall_s=plan.max_wall_s)
        run.metrics.flush()
        result = fit_record(problem, data, history, terms, time.perf_counter() - t_start, run, uri)
        values = result["params"]
        outputs = fit_figures(out_dir, history, problem, data, values) if plan.figures else []
        outputs += [write_json(out_dir / "result.json", result), write_history(out_dir / "history.csv", history.rows)]
        run.log_outputs(outputs)
    return result


def fit_record(problem, data, history, terms, wall: float, run, uri: str) -> dict:
    """result.json's record of a finished fit; its final metrics go to the run at the last
    iteration run (a time-boxed fit stops early)."""
    values = problem.values()
    rmse = field_rmse(problem, data.heldout)
    pde = problem.pde_components()
    result = {"params": values, "rel_error": relative_errors(values, data.dataset.scenario.truth),
              "loss_terms": terms, "pde_rms": pde, "heldout_rmse": rmse, "iterations": history.rows[-1]["iteration"],
              "wall_s": wall, "data": data.source, "notes": data.notes, "mlflow_run_id": run.run_id,
              "tracking_uri": uri}
    final = {**{f"heldout_rmse_{k}": v for k, v in rmse.items()}, **{f"pde_rms_{k}": v for k, v in pde.items()},
             "wall_s": wall, "logging_s": run.metrics.seconds,
             "logging_fraction": run.metrics.seconds / max(wall, 1e-9)}
    result["logging_fraction"] = final["logging_fraction"]
    result["observed_share"] = float(problem.observed_share)
    run.metrics.add(final, result["iterations"])
    run.metrics.flush()
    return result
