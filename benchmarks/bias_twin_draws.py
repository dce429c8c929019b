"""Does a second bias twin cut the correction's scatter? For finished diagnoses with a kept refit,
fit the augmented model's bias twin again with another noise draw (noise seed trainer.seed + 1 +
``--draw``; the diagnosis's own twin is draw 0) from the refit saved in the run directory, exactly
as ``diagnosis/pipeline.py: fit_bias_twin`` does, and set the corrections from the first twin, the
second and their mean against the truth. ``--draw 0`` reproduces the run's own twin to the digit
(a check of this script). Every fit runs at one thread; its folder and MLflow store go under --out.

    python benchmarks/bias_twin_draws.py --out study/twin_draws RUN_DIR [RUN_DIR ...] [--draw 1] [--budget 100]

The first twin's value is read at iteration ``--budget`` of its history.csv (a study may have run
it longer than the default). docs/diagnosis.md has the table for the 17 runs of
study/s19_*.
"""
from __future__ import annotations

import argparse
import copy
import csv
import json
import statistics
from pathlib import Path

from omegaconf import OmegaConf

import crowd_pinn.cli.entry  # noqa: F401  (registers the configs' resolvers)
from crowd_pinn.core.runtime import configure
from crowd_pinn.diagnosis.fits import ChildFits, fit_config, load_state, saved_state
from crowd_pinn.diagnosis.pipeline import Fitted, eval_points, fit_bias_twin, prepare
from crowd_pinn.training.build import build_problem, check_trainer, declared_model


def saved_refit(run: Path, prepared, report: dict) -> Fitted:
    """The kept refit of ``run``, loaded from augmented/net.pt, as the diagnosis held it."""
    c, data = prepared.config, prepared.data
    seed = c["trainer"]["seed"]
    ca = copy.deepcopy(c)
    ca["identify"]["effects"] = list(ca["identify"].get("effects") or []) + report["kept"]
    problem = build_problem(fit_config(ca, "augmented")[0], data, seed)
    load_state(problem, saved_state(run / "augmented"))  # its key holds the regression's start: not checked
    scenario = data.dataset.scenario
    points = eval_points(scenario, int(c["diagnosis"]["n_eval"]), seed)
    return Fitted.of(problem, declared_model(ca["identify"], scenario), points)


def second_twin(run: Path, out: Path, draw: int, budget: int) -> dict:
    """The bias twin of ``run``'s refit with noise draw ``draw``, fitted for ``budget`` iterations."""
    from mlflow.tracking import MlflowClient

    composed = OmegaConf.load(run / "base" / "config.yaml")  # the command's config, as it ran
    c = OmegaConf.to_container(composed, resolve=True)
    c["trainer"] = {**check_trainer(c["trainer"]), "progress": False}
    c["diagnosis"]["fit"]["bias_twin"] = budget
    out.mkdir(parents=True, exist_ok=True)
    c["tracking"]["uri"] = f"sqlite:///{out.resolve()}/mlflow.db"
    prepared = prepare(c)
    report = json.loads((run / "diagnosis.json").read_text())
    refit = saved_refit(run, prepared, report)
    client = MlflowClient(c["tracking"]["uri"])
    experiment = client.create_experiment("bias_twin_draws")
    parent = client.create_run(experiment, run_name=run.name).info.run_id
    seed = prepared.config["trainer"]["seed"]
    fits = ChildFits(prepared.config, OmegaConf.create(c), out, client, experiment, parent, seed)
    return fit_bias_twin(fits, prepared.data, refit, report["data_noise_estimate"], prepared.config["diagnosis"],
                         seed + draw)


def first_twin_at(run: Path, parameter: str, iteration: int) -> float:
    with open(run / "bias_twin" / "history.csv") as f:
        rows = {int(r["iteration"]): r for r in csv.DictReader(f)}
    return float(rows[iteration][parameter])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--draw", type=int, default=1)
    ap.add_argument("--budget", type=int, default=100)
    args = ap.parse_args()
    configure(1, "tuned")
    rows = []
    for run in args.runs:
        report = json.loads((run / "diagnosis.json").read_text())
        values, truth = report["augmented"]["params"], report["truth"]
        parameter = next(k for k in values if k not in ("alpha", "c"))
        twin = second_twin(run, args.out / f"{run.parent.name}__{run.name}", args.draw, args.budget)
        one, two = first_twin_at(run, parameter, args.budget), twin["fitted_on_twin"][parameter]
        error = lambda v: 100 * (v / truth[parameter] - 1)  # noqa: E731
        rows.append((f"{run.parent.name}/{run.name}", parameter, error(values[parameter]),
                     error(2 * values[parameter] - one), error(2 * values[parameter] - two),
                     error(2 * values[parameter] - (one + two) / 2)))
    print("| run | parameter | refit | corrected, first twin | corrected, second twin | corrected, mean of both |")
    print("|---|---|---|---|---|---|")
    for name, parameter, *errors in rows:
        print(f"| {name} | {parameter} | " + " | ".join(f"{e:+.2f} %" for e in errors) + " |")
    for column, label in enumerate(("refit", "first twin", "second twin", "mean of both"), start=2):
        size = [abs(r[column]) for r in rows]
        print(f"{label}: median {statistics.median(size):.2f} %, largest {max(size):.2f} %, "
              f"mean {statistics.mean(size):.2f} % over {len(size)}")


if __name__ == "__main__":
    main()
