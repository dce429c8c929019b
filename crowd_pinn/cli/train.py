"""crowd-pinn-train: compose the config, build the run, fit, log to MLflow, return the metric.

    crowd-pinn-train [optimizer=natgrad] [data=hermes_corridor] [trainer.iterations=N] [-m sweeps]
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from crowd_pinn.training.build import build_problem, build_stages, check_trainer, iteration_budget, load_data
from crowd_pinn.cli.entry import (CONFIG_PATH, check_paths, hydra_context, hydra_log, overridden_keys, run_command,
                                  torch_threads)
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.owned_dir import claim_run_dir
from crowd_pinn.core.runtime import configure
from crowd_pinn.tracking.store import RUN_DIR_TAG, job_experiment
from crowd_pinn.training import checkpoint as ckpt
from crowd_pinn.training.tracked_fit import FitPlan, tracked_fit

__all__ = ["OBJECTIVES", "RUN_FILES", "check_objective", "data_label", "hydra_main", "main", "objective", "prefer_command_line",
           "refuse_sweep_without_multirun", "run"]

log = logging.getLogger("crowd_pinn")

# what a training run writes into its run directory (tracked_fit, training.loop.fit)
RUN_FILES = ["config.yaml", "result.json", "history.csv", "checkpoint.pt", "checkpoint.pt.tmp", "convergence.png",
             "fundamental_diagram.png", "initial_density.png", "collocation_points.png"]
OBJECTIVES = ("rel_error_sum", "heldout_rmse_sum")


def refuse_sweep_without_multirun():
    """An experiment preset that defines a sweep (hydra.sweeper.params) run without -m would run one
    default job and look like the study: refuse it in one sentence."""
    try:
        hc = HydraConfig.get()
    except ValueError:
        return
    params = hc.sweeper.get("params") if hc.sweeper is not None else None
    if hc.mode == RunMode.RUN and params:
        which = ", ".join(f"{k}={v}" for k, v in hc.runtime.choices.items()
                          if k in ("experiment", "hparams_search") and v is not None) or "this config"
        raise ConfigError(f"{which} defines a sweep over {', '.join(params)}; run it as a multirun: add -m "
                          "to the command line")


def data_label(data_cfg: dict) -> str | None:
    """The data set's own name for run names and tags: data.path's or data.run's last part."""
    for key in ("path", "run"):
        if data_cfg.get(key):
            return f"data.{key}={Path(str(data_cfg[key])).name}"
    return None


def check_objective(name, truth: dict | None, n_heldout: int) -> str | None:
    """The metric the command returns to a sweeper (optimized_metric), resolved before training:
    null takes rel_error_sum where the truth is known, else heldout_rmse_sum where rows are held
    out, else None (nothing to return). A named metric the run cannot compute is refused."""
    if name is None:
        return "rel_error_sum" if truth else "heldout_rmse_sum" if n_heldout else None
    valid = list(OBJECTIVES) + [f"rel_error_{k}" for k in (truth or {})] + [f"heldout_rmse_{k}" for k in ("rho", "vx", "vy")]
    if name.startswith("rel_error") and not truth:
        raise ConfigError(f"optimized_metric={name} needs the true parameters, and this data set has none "
                          "(no truth in scenario.yaml); use optimized_metric=heldout_rmse_sum")
    if name.startswith("heldout_rmse") and not n_heldout:
        raise ConfigError(f"optimized_metric={name} needs held-out observations, and none are held out; set "
                          "data.heldout_fraction or data.heldout_window")
    if name not in valid:
        raise ConfigError(f"optimized_metric={name} is unknown; valid: {', '.join(valid)}")
    return name


def objective(name: str | None, result: dict) -> float | None:
    if name is None:
        return None
    if name == "rel_error_sum":
        return float(sum(result["rel_error"].values()))
    if name == "heldout_rmse_sum":
        return float(sum(result["heldout_rmse"].values()))
    group, key = ("rel_error", name[len("rel_error_"):]) if name.startswith("rel_error_") else \
        ("heldout_rmse", name[len("heldout_rmse_"):])
    return float(result[group][key])


def run_tags(config: dict, choices: dict, run_name: str, resumed_from: str | None, parent: str | None,
             run_dir: Path | None = None):
    """(run name, tags): the config group choices, the data set's own name, the run directory, resume
    and sweep links."""
    tags = {k: str(v) for k, v in choices.items() if not k.startswith("hydra")}
    if run_dir is not None:
        tags[RUN_DIR_TAG] = str(Path(run_dir).resolve())
    label = data_label(config["data"])
    if label:  # data.path is left out of the override string (it would nest run directories)
        run_name = f"{run_name},{label}" if run_name != "reference" else label
        tags["data.name"] = label.split("=", 1)[1]
    if resumed_from:
        tags["resumed_from"] = str(Path(resumed_from).resolve())
    if parent:
        tags["mlflow.parentRunId"] = parent
    return run_name, tags


def prefer_command_line(config: dict, given: set[str]) -> list[str]:
    """A trainer.iterations or trainer.log_every typed on the command line wins over the optimizer's
    own budget (kfac's 3,000 iterations, natgrad's 1,000), unless the optimizer's is typed too.
    Changes ``config`` in place; returns what it says to the user."""
    notes = []
    for key in ("iterations", "log_every"):
        own = config["optimizer"].get(key)
        if f"trainer.{key}" in given and f"optimizer.{key}" not in given and own is not None:
            config["optimizer"][key] = None
            notes.append(f"trainer.{key}={config['trainer'][key]} from the command line replaces optimizer.{key}={own}")
    return notes


def run(cfg: DictConfig) -> float | None:
    # compose: the config, checked, and where the run writes
    config = OmegaConf.to_container(cfg, resolve=True)
    tr = config["trainer"] = check_trainer(config["trainer"])
    refuse_sweep_without_multirun()
    for note in prefer_command_line(config, overridden_keys()):
        log.info(note)
    iterations, log_every = iteration_budget(config)
    if config["optimizer"].get("iterations") is not None:
        log.info(f"optimizer.iterations={iterations} replaces trainer.iterations (set optimizer.iterations=null to use it)")
    configure(torch_threads(tr.get("threads")), tr.get("allocator", "tuned"))
    out_dir, choices, run_name = hydra_context()
    check_paths(out_dir.resolve(), config["tracking"]["uri"])
    claim_run_dir(out_dir, "crowd-pinn-train", RUN_FILES, hydra_log())
    if not tr.get("resume") and ckpt.requeued_checkpoint(out_dir):
        tr["resume"] = str(ckpt.requeued_checkpoint(out_dir))
        log.info(f"this job was requeued (SLURM_RESTART_COUNT={os.environ['SLURM_RESTART_COUNT']}): it continues "
                 f"from {tr['resume']}")
    # build: data, problem, optimizer stages (and a checkpoint to resume from)
    data = load_data(config, tr["seed"])
    data.log_notes(log)
    metric = check_objective(config.get("optimized_metric"), data.dataset.scenario.truth, len(data.heldout))
    problem = build_problem(config, data, tr["seed"])
    stages = build_stages(config, problem, iterations)
    start = ckpt.restore(problem, stages, ckpt.load(tr["resume"])) if tr.get("resume") else None
    if start is not None:
        log.info(f"resuming from {tr['resume']} at iteration {start[0]}")
    # run: one tracked fit
    from mlflow.tracking import MlflowClient

    exp_id, parent = job_experiment(config["tracking"]["uri"], config["tracking"]["experiment"])
    run_name, tags = run_tags(config, choices, run_name, tr.get("resume") if start is not None else None, parent,
                              out_dir)
    plan = FitPlan(iterations, log_every, bool(tr.get("progress", True)), tr["checkpoint_every"], tr.get("max_wall_s"),
                   start, bool(tr.get("figures", True)))
    result = tracked_fit(config, cfg, data, problem, stages, plan, out_dir, MlflowClient(config["tracking"]["uri"]), exp_id,
                         run_name, tags)
    # report
    errs = result["rel_error"]
    summary = ", ".join(f"{k} = {v:.5f}" + (f" ({100 * errs[k]:.3f} %)" if k in errs else "")
                        for k, v in result["params"].items())
    log.info(f"done in {result['wall_s']:.1f} s: {summary}; result: {out_dir / 'result.json'}")
    value = objective(metric, result)
    if value is None:
        log.warning("this run has no objective for a sweeper (no true parameters and no held-out rows)")
    return value


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="train")
def hydra_main(cfg: DictConfig) -> float:
    return run_command(run, cfg)



def main():
    """The console script (crowd_pinn.cli.commands), also for ``python -m crowd_pinn.cli.train``."""
    from crowd_pinn.cli.commands import launch

    return launch("train")

if __name__ == "__main__":
    main()
