"""crowd-pinn-train: compose the config, build the run, fit, log to MLflow, return the metric."""
from __future__ import annotations

import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from crowd_pinn.training import checkpoint as ckpt
from crowd_pinn.reporting import plots
from crowd_pinn.core.runtime import busy_cores, configure, default_threads
from crowd_pinn.cli.build import build_problem, build_stages, check_trainer, iteration_budget, load_data
from crowd_pinn.core.config_checks import positive_int
from crowd_pinn.core.owned_dir import claim_run_dir
from crowd_pinn.cli.entry import CONFIG_PATH, entry
from crowd_pinn.core.errors import ConfigError, CrowdPinnError, run_cli
from crowd_pinn.training.loop import fit, rel_errors
from crowd_pinn.tracking.store import MetricBuffer, flatten, job_experiment, uri_problem

log = logging.getLogger("crowd_pinn")

# what a training run writes into its run directory (fit_and_log, trainer.fit)
RUN_FILES = ["config.yaml", "result.json", "history.csv", "checkpoint.pt", "checkpoint.pt.tmp", "convergence.png",
             "fundamental_diagram.png", "initial_density.png", "collocation_points.png"]


def hydra_log() -> str | None:
    """The name of the log file Hydra writes into the run directory (``<job name>.log``)."""
    try:
        return f"{HydraConfig.get().job.name}.log"
    except ValueError:
        return None


def _hydra_context():
    try:
        hc = HydraConfig.get()
        return Path(hc.runtime.output_dir), dict(hc.runtime.choices), hc.job.override_dirname or "reference"
    except ValueError:  # called outside Hydra (tests, notebooks)
        return Path.cwd(), {}, "reference"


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


OBJECTIVES = ("rel_error_sum", "heldout_rmse_sum")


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


def heldout_rmse(problem, heldout: np.ndarray) -> dict:
    pred = problem.predict(heldout[:, :3])
    err = pred - heldout[:, 3:6]
    return {k: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, k in enumerate(("rho", "vx", "vy"))}


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _check_paths(out_dir: Path, uri: str):
    """Resolve and check where this run will write, before anything is written."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"the run directory {out_dir} is a file; set hydra.run.dir to a directory")
    if uri_problem(uri):
        raise ConfigError(uri_problem(uri))


def _flush_quietly(buf):
    """Keep the metrics of a run that stops early; never mask the reason it stopped."""
    try:
        if buf is not None:
            buf.flush()
    except Exception as e:  # the store itself may be the problem
        log.warning(f"could not write the last metrics: {e}")


def _threads(value) -> int:
    """trainer.threads, or when null: one thread per job under a parallel launcher (joblib), else
    up to 2 (torch's intra-op threads beyond the physical cores only slow this small network down),
    less the cores that other processes keep busy at the start (said in the log)."""
    if value is not None:
        return positive_int(value, "trainer.threads")
    try:
        target = str(HydraConfig.get().launcher.get("_target_", ""))
    except ValueError:  # not under Hydra
        target = ""
    if "Joblib" in target:
        return default_threads(target)
    busy = busy_cores()
    threads, alone = default_threads(target, busy), default_threads(target)
    if threads < alone:
        log.info(f"other processes keep {busy:.1f} of {os.cpu_count()} cores busy: {threads} torch thread "
                 f"(trainer.threads={alone} to use {alone} anyway)")
    return threads


def fit_and_log(c: dict, cfg, data, problem, stages, iterations: int, log_every: int, out_dir: Path, client,
                exp_id: str, run_name: str, tags: dict, start=None, every: int = 0) -> dict:
    """One MLflow run around one fit: params, metric histories, result.json, history.csv and the
    figures in ``out_dir``; the run ends FINISHED, or FAILED / KILLED with what was logged kept.
    Returns the result dict (with the private key ``_errs``: the relative errors)."""
    tr = c["trainer"]
    truth = data.dataset.scenario.truth
    uri = c["tracking"]["uri"]
    tags = {**tags, "data.source": data.source, "torch.threads": str(torch.get_num_threads())}
    run_obj = client.create_run(exp_id, run_name=run_name, tags=tags)
    run_id = run_obj.info.run_id
    log.info(f"MLflow store: {uri} (experiment id {exp_id}, run {run_id}); open it with: mlflow ui --backend-store-uri {uri}")
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    buf = None
    t_start = time.perf_counter()
    try:
        params = {k: str(v)[:6000] for k, v in flatten(c).items()}
        items = list(params.items())
        from mlflow.entities import Param
        for i in range(0, len(items), 100):
            client.log_batch(run_id, params=[Param(k, v) for k, v in items[i:i + 100]])
        (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        client.log_artifact(run_id, str(out_dir / "config.yaml"))
        buf = MetricBuffer(client, run_id)
        hist, terms = fit(problem, stages, iterations, log_every, truth,
                          progress=bool(tr.get("progress", True)), on_log=lambda r: buf.add(r, r["iteration"]),
                          checkpoint=out_dir / "checkpoint.pt", checkpoint_every=every, start=start,
                          max_wall_s=tr.get("max_wall_s"))
        buf.flush()
        wall = time.perf_counter() - t_start
        values = problem.values()
        rmse = heldout_rmse(problem, data.heldout) if len(data.heldout) else {}
        pde = problem.pde_components()
        errs = rel_errors(values, truth)
        result = {"params": values, "rel_error": {k.replace("rel_error_", ""): v for k, v in errs.items()},
                  "loss_terms": terms, "pde_rms": pde, "heldout_rmse": rmse, "iterations": hist.rows[-1]["iteration"],
                  "wall_s": wall, "data": data.source, "notes": data.notes, "mlflow_run_id": run_id,
                  "tracking_uri": uri}
        final = {**{f"heldout_rmse_{k}": v for k, v in rmse.items()}, **{f"pde_rms_{k}": v for k, v in pde.items()},
                 "wall_s": wall, "logging_s": buf.seconds, "logging_fraction": buf.seconds / max(wall, 1e-9)}
        result["logging_fraction"] = final["logging_fraction"]
        result["observed_share"] = float(getattr(problem, "observed_share", 1.0))
        buf.add(final, result["iterations"])  # the last iteration run (a time-boxed fit stops early)
        buf.flush()
        figs = [plots.convergence(hist, truth, out_dir / "convergence.png", tuple(values)),
                plots.fundamental_diagram(values, truth, data.dataset.scenario.v_max, out_dir / "fundamental_diagram.png",
                                          data.train, data.dataset.scenario.rho_max),
                plots.initial_density(data.initial, problem.predict(data.initial[:, :3]), out_dir / "initial_density.png")]
        snaps = getattr(problem.sampler, "snapshots", None)  # adaptive samplers keep their last sets
        if snaps:
            figs.append(plots.collocation_snapshots(snaps, data.dataset.scenario.domain, out_dir / "collocation_points.png"))
        (out_dir / "result.json").write_text(json.dumps(result, indent=2))
        with open(out_dir / "history.csv", "w") as f:
            keys = list(hist.rows[-1])
            f.write(",".join(keys) + "\n")
            for r in hist.rows:
                f.write(",".join(str(r.get(k, "")) for k in keys) + "\n")
        for p in figs + [out_dir / "result.json", out_dir / "history.csv"]:
            client.log_artifact(run_id, str(p), artifact_path="figures" if p.suffix == ".png" else None)
        client.set_terminated(run_id, "FINISHED")
        result["_errs"] = errs
    except KeyboardInterrupt:
        _flush_quietly(buf)
        client.set_terminated(run_id, "KILLED")
        raise
    except BaseException:
        _flush_quietly(buf)
        client.set_terminated(run_id, "FAILED")
        raise
    finally:
        signal.signal(signal.SIGTERM, old_term)
    return result


def run(cfg: DictConfig) -> float:
    c = OmegaConf.to_container(cfg, resolve=True)
    tr = c["trainer"] = check_trainer(c["trainer"])
    refuse_sweep_without_multirun()
    iterations, log_every = iteration_budget(c)
    if c["optimizer"].get("iterations") is not None:
        log.info(f"optimizer.iterations={iterations} replaces trainer.iterations (set optimizer.iterations=null to use it)")
    seed = tr["seed"]
    configure(_threads(tr.get("threads")), tr.get("allocator", "tuned"))
    out_dir, choices, run_name = _hydra_context()
    _check_paths(out_dir.resolve(), c["tracking"]["uri"])
    claim_run_dir(out_dir, "crowd-pinn-train", RUN_FILES, hydra_log())

    data = load_data(c, seed)
    for n in data.notes:
        log.info(n)
    for w in data.warnings:
        log.warning(w)
    metric = check_objective(c.get("optimized_metric"), data.dataset.scenario.truth, len(data.heldout))
    problem = build_problem(c, data, seed)
    stages = build_stages(c, problem, iterations)
    truth = data.dataset.scenario.truth
    start = None
    if tr.get("resume"):
        start = ckpt.restore(problem, stages, ckpt.load(tr["resume"]))
        log.info(f"resuming from {tr['resume']} at iteration {start[0]}")
    every = tr["checkpoint_every"]

    from mlflow.tracking import MlflowClient

    uri = c["tracking"]["uri"]
    exp_id, parent = job_experiment(uri, c["tracking"]["experiment"])
    client = MlflowClient(uri)
    tags = {k: str(v) for k, v in choices.items() if not k.startswith("hydra")}
    label = data_label(c["data"])
    if label:  # data.path is left out of the override string (it would nest run directories)
        run_name = f"{run_name},{label}" if run_name != "reference" else label
        tags["data.name"] = label.split("=", 1)[1]
    if start is not None:
        tags["resumed_from"] = str(Path(tr["resume"]).resolve())
    if parent:
        tags["mlflow.parentRunId"] = parent
    result = fit_and_log(c, cfg, data, problem, stages, iterations, log_every, out_dir, client, exp_id,
                         run_name, tags, start=start, every=every)
    values, errs, rmse, wall = result["params"], result["_errs"], result["heldout_rmse"], result["wall_s"]
    summary = ", ".join(f"{k} = {v:.5f}" + (f" ({100 * errs['rel_error_' + k]:.3f} %)" if f"rel_error_{k}" in errs else "")
                        for k, v in values.items())
    log.info(f"done in {wall:.1f} s: {summary}; result: {out_dir / 'result.json'}")
    value = objective(metric, result)
    if value is None:
        log.warning("this run has no objective for a sweeper (no true parameters and no held-out rows)")
    return value


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def _main(cfg: DictConfig) -> float:
    try:
        return run_cli(run, cfg)
    except KeyboardInterrupt as e:
        print(f"crowd-pinn: interrupted ({e or 'Ctrl-C'}); the MLflow run is marked KILLED", file=sys.stderr)
        sys.exit(130)


main = entry(_main)

if __name__ == "__main__":
    main()
