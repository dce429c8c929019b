"""crowd-pinn-diagnose: fit the declared model, find the residual it leaves, trace it to the effect
the model lacks, add that effect, and report the error before and after (the method:
crowd_pinn/diagnosis/pipeline.py).

    crowd-pinn-diagnose data=hidden_pressure [diagnosis.candidates=[...]] [diagnosis.selector.max_effects=1]
    crowd-pinn-diagnose data=hermes_corridor data.run=uo-050-180-180.txt   # measured: the simulation fitter
"""
from __future__ import annotations

import logging
import sys
import time

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from crowd_pinn.cli.entry import (CONFIG_PATH, check_paths, hydra_context, hydra_log, run_command,
                                  torch_threads)
from crowd_pinn.core.errors import ConfigError, DataError
from crowd_pinn.core.owned_dir import claim_run_dir
from crowd_pinn.core.runtime import configure, on_device
from crowd_pinn.diagnosis.fits import seed_fit_names, split_threads
from crowd_pinn.diagnosis.pipeline import diagnose, prepare, round_folders, twin_names
from crowd_pinn.reporting.outputs import write_json
from crowd_pinn.tracking.run import tracked_run
from crowd_pinn.tracking.store import job_experiment
from crowd_pinn.training.build import check_trainer

__all__ = ["DIAGNOSIS_FILES", "FITTERS", "chosen_fitter", "hydra_main", "main", "print_table", "run", "run_measured",
           "seed_fit_folders"]

log = logging.getLogger("crowd_pinn")

# what a diagnosis writes into its run directory: one folder per fit, the figures, the report
DIAGNOSIS_FILES = ["base", "twin", "augmented", "control", "bias_twin", "residual_base.png", "candidates.png",
                   "parameters.png", "residual_augmented.png", "detection.png", "diagnosis.json", "config.yaml"]


def print_table(r: dict, stream=sys.stdout):
    w = stream.write
    w(f"\ndiagnosis of {r['dataset']}\n")
    w(f"{'':14s}{'base':>34s}{'augmented':>34s}\n")
    a = r["augmented"]
    fmt = lambda d: ", ".join(f"{k} {v:.4g}" for k, v in d.items())
    w(f"{'params':14s}{fmt(r['base']['params']):>34s}{(fmt(a['params']) if a else '-'):>34s}\n")
    if r.get("bias_correction"):  # the refit's values less the bias its own twin shows
        w(f"{'corrected':14s}{'':>34s}{fmt(r['bias_correction']['corrected']):>34s}\n")
    for key in ("data_rmse", "heldout_rmse", "residual_rms"):
        w(f"{key:14s}{fmt(r['base'][key]):>34s}{(fmt(a[key]) if a else '-'):>34s}\n")
    w(f"noise floor   {fmt(r['noise_floor'])}\n")
    w("candidates    explained  (on twin)  removed/floor  score t  p (family)  significant\n")
    for row in r["candidates"]:
        test = (row.get("score") or [None])[0]
        t = f"{test['t']:9.2f}{test['p_family']:11.3g}" if test else f"{'-':>9s}{'-':>11s}"
        w(f"  {row['effect']:20s}{row['explained_fraction']:8.3f}{row['null_explained_fraction']:10.3f}"
          f"{row['removed_floor_units']:14.3g}{t}  {row['significant']}\n")
    if r.get("twins"):
        w(f"null twins    {r['twins']['count']} ({r['rule']['name']} selector: {rule_words(r['rule'])})\n")
    detection = r.get("detection") or {}
    for lim in detection.get("limits", []):
        lo, hi = lim["limit_range"]
        w(f"  detect      {lim['effect']:20s}{lim['parameter']} >= {lim['limit']:.3g} {lim['unit']} "
          f"(range {lo:.3g}-{hi:.3g}; power {lim['power_goal']:g}; injected {lim['injected']:g}: "
          f"power {lim['power_at_injected']:.2f})\n")
    if detection.get("note"):
        w(f"  detect      {detection['note']}\n")
    w(f"selected      {r['selected'] or 'nothing'}\n")
    if r.get("refit_test"):
        w(f"refit test    {r['refit_test']['why']}\n")
    if r.get("bias_correction"):
        w(f"bias twin     the correction is {r['bias_correction'].get('why', 'applied')}\n")
    if r.get("unused_fits"):  # run ahead in a second process, not needed by the verdict
        w(f"unused fits   {', '.join(sorted(r['unused_fits']))} (diagnosis.json: unused_fits says why)\n")
    w(f"unexplained   {r['unexplained_fraction']:.3f} of the excess residual; region {r['unexplained_region']}\n")
    if "rel_error" in r:
        for k in ("base", "augmented", "corrected"):
            if r["rel_error"].get(k):
                w(f"rel. error    {k}: " + ", ".join(f"{n} {100 * v:.2f} %" for n, v in r["rel_error"][k].items()) + "\n")
    w(f"verdict       {r['verdict']}\n")
    w(f"wall          {r['wall_s']:.0f} s\n")


def rule_words(rule: dict) -> str:
    if rule.get("name") == "score":
        return f"false-alarm rate {rule['false_alarm']:g} per diagnosis, at most {rule['max_effects']} effects"
    return ", ".join(f"{k} {v}" for k, v in rule.items() if k != "name")


def parent_metrics(report: dict) -> dict:
    metrics = {"unexplained_fraction": report["unexplained_fraction"], "n_selected": len(report["selected"]),
               "wall_s": report["wall_s"]}
    for role in ("base", "augmented"):
        if report[role]:
            for key in ("heldout_rmse", "data_rmse", "residual_rms"):
                metrics.update({f"{role}_{key}_{k}": v for k, v in report[role][key].items()})
    if report.get("bias_correction"):
        metrics.update({f"corrected_{k}": v for k, v in report["bias_correction"]["corrected"].items()})
    for lim in (report.get("detection") or {}).get("limits", []):  # inf (never seen) is no metric
        if np.isfinite(lim["limit"]):
            metrics[f"detection_limit_{lim['effect']}"] = lim["limit"]
    return metrics


def seed_fit_folders(config: dict) -> list[str]:
    """The folders of the fits whose number the config sets, which the run directory's manifest lists
    too: the refit test's base fits from other seeds (base_seed<K>), the null twins after the first
    (twin2, ...), the injected twins of the detection limits (inject_<effect>) and each further
    round's twins, refit and control (twin_r2, augmented_r2, control_r2, ...). A bad count lists
    none: prepare() refuses it."""
    dg = config["diagnosis"]
    seeds, first, twins = dg.get("refit_seeds", 0), config["trainer"]["seed"], dg.get("twins", 1)
    folders = []
    if not isinstance(seeds, bool) and isinstance(seeds, int) and isinstance(first, int):
        folders += seed_fit_names(first, seeds)
    if not isinstance(twins, bool) and isinstance(twins, int) and twins >= 1:
        folders += twin_names(twins)[1:]
        rounds = (dg.get("selector") or {}).get("max_effects", 2)
        if not isinstance(rounds, bool) and isinstance(rounds, int):  # the rounds after a kept refit
            folders += round_folders(twins, rounds)
    inject = (dg.get("detection") or {}).get("inject") if isinstance(dg.get("detection"), dict) else None
    if isinstance(inject, dict):
        folders += [f"inject_{k}" for k in inject]
    return folders


FITTERS = ("auto", "pinn", "simulation")


def chosen_fitter(config: dict) -> str:
    """diagnosis.fitter, with auto resolved: the simulation for measured trajectories and for a data
    set of fields on a grid, the PINN for scattered data."""
    fitter = config["diagnosis"].get("fitter", "auto")
    if fitter not in FITTERS:
        raise ConfigError(f"diagnosis.fitter = {fitter!r} is not one of {', '.join(FITTERS)}")
    if fitter != "auto":
        return fitter
    kind = config["data"].get("kind")
    if kind == "trajectories":
        return "simulation"
    if kind == "dataset" and config["data"].get("path"):
        from crowd_pinn.data.sources import open_source
        from crowd_pinn.forecast import GridFields
        try:
            GridFields.of(open_source(config["data"])[0])
        except DataError:
            return "pinn"
        return "simulation"
    return "pinn"


def run_measured(config: dict, cfg: DictConfig) -> dict:
    """The loop with the simulation fitter (crowd_pinn/forecast/loop_run.py): one MLflow run."""
    from crowd_pinn.cli.forecast import calibration_runs, prepare_measured
    from crowd_pinn.forecast.loop_run import LOOP_FILES, base_spec, loop_figure, loop_markdown, simulation_loop

    settings, dg = config["forecast"], config["diagnosis"]
    # build: the data, the base model and the candidates, checked before any run opens
    out_dir, choices, fields, split, device = prepare_measured(config, "crowd-pinn-diagnose", LOOP_FILES)
    loop = dg.get("simulation") or {}
    base_spec(settings, loop.get("base", "fundamental_diagram"))
    runs, ends = calibration_runs(config, fields)
    from crowd_pinn.forecast.loop_fitter import loop_candidates, validation_split
    loop_candidates(loop.get("candidates"))
    for e in ends or [split]:
        validation_split(e, float(loop.get("validation_share", 0.25)))
    from mlflow.tracking import MlflowClient

    exp_id, sweep_parent = job_experiment(config["tracking"]["uri"], config["tracking"]["experiment"])
    client = MlflowClient(config["tracking"]["uri"])
    tags = {**{k: str(v) for k, v in choices.items() if not k.startswith("hydra")}, "command": "diagnose",
            "diagnosis.fitter": "simulation"}
    if sweep_parent:
        tags["mlflow.parentRunId"] = sweep_parent
    with tracked_run(client, exp_id, "diagnose", tags, params=config) as tracked, on_device(device):
        start = time.time()
        record = simulation_loop(fields, split, settings, loop, float(dg.get("refit_z", 2.0)),
                                 int(dg["selector"].get("max_effects", 2)), runs, ends, log.info)
        record.update(wall_s=time.time() - start, mlflow_run_id=tracked.run_id)
        outputs = [write_json(out_dir / "diagnosis.json", record), out_dir / "diagnosis.md"]
        outputs[1].write_text(loop_markdown(record), encoding="utf-8")
        outputs.append(loop_figure(record, out_dir / "loop_residual.png"))
        ba = record["before_after"]
        tracked.metrics.add({f"{role}_{k}": v for role in ("before", "after") for k, v in ba[role].items()
                             if isinstance(v, float)}, 0)
        tracked.set_tag("selected", ",".join(record["loop"]["kept"]) or "none")
        tracked.log_outputs(outputs)
    print(loop_markdown(record))
    log.info(f"diagnosis: {out_dir / 'diagnosis.json'}")
    return {**record, "unexplained_fraction": record["loop"]["unexplained_share"]}


def run(cfg: DictConfig) -> dict:
    # compose
    config = OmegaConf.to_container(cfg, resolve=True)
    if chosen_fitter(config) == "simulation":
        return run_measured(config, cfg)
    config["trainer"] = check_trainer(config["trainer"])
    threads = torch_threads(config["trainer"].get("threads"))
    configure(threads, config["trainer"].get("allocator", "tuned"))
    out_dir, choices, _ = hydra_context()
    check_paths(out_dir.resolve(), config["tracking"]["uri"])
    claim_run_dir(out_dir, "crowd-pinn-diagnose", DIAGNOSIS_FILES + seed_fit_folders(config), hydra_log())
    # build: the candidates, the selector and the data, checked before any run opens
    prepared = prepare(config)
    split = split_threads(threads, config["diagnosis"].get("workers", 1))  # resolved once, here
    from mlflow.tracking import MlflowClient

    uri = config["tracking"]["uri"]
    exp_id, sweep_parent = job_experiment(uri, config["tracking"]["experiment"])
    client = MlflowClient(uri)
    tags = {**{k: str(v) for k, v in choices.items() if not k.startswith("hydra")}, "diagnosis.role": "parent"}
    if sweep_parent:
        tags["mlflow.parentRunId"] = sweep_parent
    # run: the loop, its fits as child runs of this one
    with tracked_run(client, exp_id, "diagnose", tags, params=config) as parent:
        # the composed config, resolved here: a fit's own process has no Hydra to resolve ${hydra:...}
        composed = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        report, figs = diagnose(prepared, composed, out_dir, client, exp_id, parent.run_id, split)
        report["mlflow_run_id"] = parent.run_id
        write_json(out_dir / "diagnosis.json", report)
        parent.metrics.add(parent_metrics(report), 0)
        parent.set_tag("selected", ",".join(report["selected"]) or "none")
        parent.log_artifact(out_dir / "diagnosis.json")
        parent.log_outputs(figs)
    # report
    print_table(report)
    log.info(f"diagnosis: {out_dir / 'diagnosis.json'}")
    return report


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="diagnose")
def hydra_main(cfg: DictConfig) -> float:
    return float(run_command(run, cfg, "the MLflow runs are marked KILLED")["unexplained_fraction"])



def main():
    """The console script (crowd_pinn.cli.commands), also for ``python -m crowd_pinn.cli.diagnose``."""
    from crowd_pinn.cli.commands import launch

    return launch("diagnose")

if __name__ == "__main__":
    main()
