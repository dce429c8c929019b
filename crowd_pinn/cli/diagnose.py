"""crowd-pinn-diagnose: fit the declared model, find the residual it leaves, trace it to the effect
the model lacks, add that effect, and report the error before and after.

1. base fit: the declared model (identify.effects, usually none), exactly as crowd-pinn-train.
2. residual: f1, f2x, f2y of the declared model on the *fitted state* at ``diagnosis.n_eval`` Sobol
   points. All fits of a diagnosis weight the PDE term by ``diagnosis.pde_weight`` (0.1) times
   loss.weights.pde, so the state follows the data more closely than the declared model would like
   and the residual shows what the model lacks instead of being absorbed into a misfit. The fitted state is the data's reconstruction that is smooth where the data are sparse,
   with derivatives (and lap v) that noise alone does not drive; a model-free interpolant of scattered
   noisy data would put the noise into every derivative. The price is that the fit has pulled the
   state towards the declared model, so the residual is measured against the same pipeline run on a
   null-effect *twin* (twin.py): its residual RMS is the noise floor, and the candidates' explained
   fractions on it are what they reach by chance.
3. trace: least-squares fits of each library candidate on the state and forward stepwise selection
   with a stopping rule (attribution.py).
4. refit: the PINN again with the selected effects' parameters trainable, warm-started from the base
   fit and the regression's parameter estimates.
5. report: diagnosis.json, residual maps, parameter trajectories, the candidate ranking, a table on
   stdout; in MLflow one parent run with child runs base, twin and augmented.
"""
from __future__ import annotations

import copy
import json
import logging
import os
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from scipy.stats import qmc

from crowd_pinn.diagnosis import attribution as A
from crowd_pinn.diagnosis import plots as dplots
from crowd_pinn.cli.build import RunData, build_problem, build_stages, check_trainer, declared_model, iteration_budget, load_data
from crowd_pinn.core.errors import ConfigError, run_cli
from crowd_pinn.model.physics import get_effect
from crowd_pinn.core.runtime import configure
from crowd_pinn.cli.entry import CONFIG_PATH, entry
from crowd_pinn.core.owned_dir import claim_run_dir
from crowd_pinn.cli.train import _check_paths, hydra_log, _hydra_context, _threads, fit_and_log
from crowd_pinn.tracking.store import flatten, job_experiment
from crowd_pinn.diagnosis.twin import scatter_noise, twin_dataset

log = logging.getLogger("crowd_pinn")
FIELDS = ("rho", "vx", "vy")


def eval_points(sc, n: int, seed: int) -> np.ndarray:
    """n scrambled-Sobol points (x, y, t) in the domain, obstacles excluded."""
    lo = [sc.domain["x"][0], sc.domain["y"][0], sc.domain["t"][0]]
    hi = [sc.domain["x"][1], sc.domain["y"][1], sc.domain["t"][1]]
    P = qmc.scale(qmc.Sobol(3, seed=seed).random(2 * n), lo, hi)
    ok = np.ones(len(P), bool)
    for (xa, xb), (ya, yb) in sc.obstacles:
        ok &= ~((P[:, 0] >= xa) & (P[:, 0] <= xb) & (P[:, 1] >= ya) & (P[:, 1] <= yb))
    return P[ok][:n]


def _rmse(problem, rows: np.ndarray) -> dict:
    if rows is None or not len(rows):
        return {}
    err = problem.predict(rows[:, :3]) - rows[:, 3:6]
    return {k: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, k in enumerate(FIELDS)}


# what a diagnosis writes into its run directory: one folder per fit, the figures, the report
DIAGNOSIS_FILES = ["base", "twin", "augmented", "residual_base.png", "candidates.png", "parameters.png",
                   "residual_augmented.png", "diagnosis.json", "config.yaml"]


class _Fits:
    """The child fits of one diagnosis, each an MLflow run under the parent."""

    def __init__(self, c, cfg, out_dir: Path, client, exp_id, parent_id, seed):
        self.c, self.cfg, self.out, self.client, self.exp, self.parent, self.seed = c, cfg, out_dir, client, exp_id, parent_id, seed

    def __call__(self, name: str, data: RunData, c=None, warm=None):
        c = c or self.c
        iterations, log_every = iteration_budget(c)
        problem = build_problem(c, data, self.seed)
        if warm is not None:
            problem.net.load_state_dict(warm.net.state_dict())
        d = self.out / name
        d.mkdir(parents=True, exist_ok=True)
        key = fit_key(c, data, name)
        if c["diagnosis"].get("reuse") and (d / "net.pt").exists() and (d / "result.json").exists():
            state = torch.load(d / "net.pt", weights_only=True)
            if state.get("key") != key:
                log.info(f"[{name}] the fit in {d} was made from other data or another config; fitting again")
            elif set(state["raw"]) == set(problem.raw):
                problem.net.load_state_dict(state["net"])
                with torch.no_grad():
                    for k, v in state["raw"].items():
                        problem.raw[k].copy_(v)
                log.info(f"[{name}] reusing the fit in {d} (diagnosis.reuse=true)")
                return problem, json.loads((d / "result.json").read_text())
        stages = build_stages(c, problem, iterations)
        log.info(f"[{name}] fitting {', '.join(problem.model.parameter_names)} on {data.source}")
        result = fit_and_log(c, self.cfg, data, problem, stages, iterations, log_every, d, self.client, self.exp,
                             name, {"mlflow.parentRunId": self.parent, "diagnosis.role": name})
        torch.save({"net": problem.net.state_dict(), "raw": {k: v.detach() for k, v in problem.raw.items()},
                    "key": key}, d / "net.pt")
        return problem, result


def fit_key(c: dict, data: RunData, name: str) -> str:
    """A fingerprint of one fit: its config (all but the keys that cannot change the fit) and the
    bytes of its data (training, held-out and initial rows). diagnosis.reuse loads a saved fit only
    when this matches, so a rerun on other data into the same directory fits again."""
    import hashlib

    cfg = {k: v for k, v in c.items() if k not in ("tracking", "hydra")}
    cfg["trainer"] = {k: v for k, v in cfg["trainer"].items() if k not in ("progress", "threads", "resume")}
    cfg["diagnosis"] = {k: v for k, v in cfg["diagnosis"].items() if k != "reuse"}
    h = hashlib.sha256(json.dumps({"name": name, "config": cfg}, sort_keys=True, default=str).encode())
    for rows in (data.train, data.heldout, data.initial):
        h.update(np.ascontiguousarray(rows, dtype=np.float64).tobytes() if rows is not None else b"none")
    return h.hexdigest()


def _summary(problem, data: RunData, model, s: A.State, floor=None) -> dict:
    f = A.residual(model, s, problem.values())
    out = {"params": problem.values(), "data_rmse": _rmse(problem, problem_train(problem)),
           "heldout_rmse": _rmse(problem, data.heldout), "residual_rms": A.rms(f)}
    return out, f


def problem_train(problem) -> np.ndarray:
    """The training observations as the problem holds them (t, x, y, rho, vx, vy; noise included)."""
    X = problem.X_obs.double().cpu().numpy()
    return np.c_[X[:, 2], X[:, 0], X[:, 1], problem.u_obs.double().cpu().numpy()]


def _floor(f: dict) -> dict:
    r = A.rms(f)
    top = max(r.values())
    return {k: max(v, 1e-3 * top, 1e-12) for k, v in r.items()}


def diagnose(c: dict, cfg, out_dir: Path, client, exp_id: str, parent_id: str) -> dict:
    dg = c["diagnosis"]
    seed = c["trainer"]["seed"]
    unknown = [k for k in dg["candidates"] if k not in _effect_names()]
    if unknown:
        raise ConfigError(f"diagnosis.candidates: unknown effect '{unknown[0]}'; valid names: {', '.join(_effect_names())}")
    t_all = time.perf_counter()
    c = copy.deepcopy(c)
    c["loss"]["weights"]["pde"] = float(c["loss"]["weights"].get("pde", 1.0)) * float(dg["pde_weight"])
    data = load_data(c, seed)
    for n in data.notes:
        log.info(n)
    sc = data.dataset.scenario
    fits = _Fits(c, cfg, out_dir, client, exp_id, parent_id, seed)
    base_model = declared_model(c["identify"], sc)
    X = eval_points(sc, int(dg["n_eval"]), seed)

    # 1-2. the base fit and its residual on the fitted state
    pb, rb = fits("base", data)
    sb = A.evaluate_state(pb.net, X)
    base, fb = _summary(pb, data, base_model, sb)

    # the twin: the declared model at the fitted parameters, observed like the data
    sigma = scatter_noise(data.train, sc.domain)
    sigma = {k: min(sigma[k], base["data_rmse"][k]) for k in FIELDS}
    twin_ds, twin_info = twin_dataset(sc, lambda x, y: _at_t0(pb, sc, x, y), pb.values(), base_model.effects,
                                      data.train, data.heldout, sigma, float(dg["twin"]["cell"]),
                                      float(dg["twin"]["snapshot_dt"]), seed, base_model.constants)
    twin_data = RunData(twin_ds, twin_ds.observations, twin_ds.heldout if twin_ds.heldout is not None else np.empty((0, 6)),
                        twin_ds.initial, f"twin of {data.source}", [])
    twin_info.pop("solution")
    pt, _ = fits("twin", twin_data)
    st = A.evaluate_state(pt.net, X)
    floor = _floor(A.residual(base_model, st, pt.values()))

    # 3. trace: candidates on the twin (chance level) and on the data
    rule = {k: dg[k] for k in ("significance", "min_explained", "null_factor", "max_effects")}
    _, _, null_rows = A.rank(base_model, st, pt.values(), dg["candidates"], floor)
    null = {r["effect"]: r["explained_fraction"] for r in null_rows}
    ranking, selected, reg_params = A.stepwise(base_model, sb, pb.values(), dg["candidates"], floor, null, rule)
    chi2_base = A.chi2(fb, floor)
    excess_base = chi2_base - len(A.COMPONENTS)
    at_floor = excess_base < float(dg["floor_excess"]) * len(A.COMPONENTS)  # within the twin's chance spread

    # 4. refit with the selected effects
    augmented, fa, pa, model_a = None, fb, pb, base_model
    if selected:
        ca = copy.deepcopy(c)
        ca["identify"]["effects"] = list(base_model.effects) + selected
        model_a = declared_model(ca["identify"], sc)
        init = {**ca["identify"]["init"], **pb.values()}
        for e in selected:
            for k in get_effect(e).parameters:
                if k in model_a.parameter_names:
                    init[k] = max(float(reg_params.get(k, 0.0)), 0.1 * A.effect_init(e)[k])
        ca["identify"]["init"] = init
        pa, ra = fits("augmented", data, ca, warm=pb if dg.get("warm_start", True) else None)
        sa = A.evaluate_state(pa.net, X)
        augmented, fa = _summary(pa, data, model_a, sa)
    chi2_after = A.chi2(fa, floor)
    e_after = A.energy(fa, floor)
    if excess_base <= 0 or (at_floor and not selected):
        unexplained = 0.0  # nothing above the noise floor to explain
    else:
        unexplained = float(np.clip((chi2_after - len(A.COMPONENTS)) / excess_base, 0.0, 1.0)) if selected else 1.0
    share = float(dg["region_share"])
    base["unexplained_fraction"] = 0.0 if (excess_base <= 0 or at_floor) else 1.0
    base["residual_region"] = A.region(X, A.energy(fb, floor), share)
    if augmented:
        augmented["unexplained_fraction"] = unexplained
        augmented["residual_region"] = A.region(X, e_after, share)
    truth = sc.truth or {}
    report = {
        "dataset": data.source,
        "residual_state": "fitted PINN state (see crowd_pinn/diagnose.py for why)",
        "base": base, "noise_floor": floor,
        "noise_floor_method": "residual RMS of the same fit on a null-effect twin (declared model at the "
                              "fitted parameters, same points, noise at the data's scatter)",
        "data_noise_estimate": sigma, "twin": {**twin_info, "params": pt.values()},
        "chi2_base": chi2_base, "chi2_after": chi2_after,
        "candidates": [{k: r[k] for k in ("effect", "explained_fraction", "null_explained_fraction",
                                          "removed_floor_units", "params", "significant")} for r in ranking],
        "selected": selected,
        "regression_params": reg_params if selected else None,
        "augmented": augmented,
        "unexplained_fraction": unexplained,
        "unexplained_region": A.region(X, e_after, share),
        "base_excess_floor_units": excess_base / len(A.COMPONENTS),
        "verdict": _verdict(selected, unexplained, at_floor, float(dg["unexplained_warn"])),
        "rule": rule, "wall_s": None,
    }
    if truth:
        final = augmented["params"] if augmented else base["params"]
        report["truth"] = truth
        report["rel_error"] = {"base": _rel(base["params"], truth),
                               "augmented": _rel(augmented["params"], truth) if augmented else None,
                               "final": _rel(final, truth)}
    # 5. figures
    times = np.linspace(*sc.domain["t"], int(dg["map_times"]) + 2)[1:-1]
    figs = [dplots.residual_maps(pb.net, base_model, pb.values(), floor, sc, times, out_dir / "residual_base.png",
                                 "base model"),
            dplots.ranking(ranking, rule, out_dir / "candidates.png"),
            dplots.trajectories([out_dir / "base" / "history.csv"] + ([out_dir / "augmented" / "history.csv"] if selected else []),
                                truth, out_dir / "parameters.png")]
    if selected:
        figs.append(dplots.residual_maps(pa.net, model_a, pa.values(), floor, sc, times,
                                         out_dir / "residual_augmented.png", "augmented: + " + ", ".join(selected)))
    report["wall_s"] = time.perf_counter() - t_all
    report["figures"] = [p.name for p in figs]
    return report, figs


def _at_t0(problem, sc, x, y):
    t0 = sc.domain["t"][0]
    u = problem.predict(np.c_[np.full(len(x), t0), x, y])
    return u[:, 0], u[:, 1], u[:, 2]


def _rel(values, truth):
    return {k: abs(values[k] - truth[k]) / abs(truth[k]) for k in values if k in truth and truth[k]}


def _effect_names():
    from crowd_pinn.model.physics import EFFECTS
    return sorted(EFFECTS)


def _verdict(selected, unexplained, at_floor, warn) -> str:
    if at_floor and not selected:
        return ("the base residual is within diagnosis.floor_excess noise floors of the twin's: nothing to explain, "
                "nothing selected")
    if not selected:
        return "the base residual exceeds the noise floor but no candidate explains it significantly: an effect outside the library"
    if unexplained > warn:
        return (f"{', '.join(selected)} explain part of the residual, but {100 * unexplained:.0f} % of its excess over "
                f"the noise floor remains (above {100 * warn:.0f} %): the model still lacks an effect, see unexplained_region")
    return f"{', '.join(selected)} explain the residual: {100 * unexplained:.0f} % of its excess over the noise floor remains"


def print_table(r: dict, stream=sys.stdout):
    w = stream.write
    w(f"\ndiagnosis of {r['dataset']}\n")
    w(f"{'':14s}{'base':>34s}{'augmented':>34s}\n")
    a = r["augmented"]
    fmt = lambda d: ", ".join(f"{k} {v:.4g}" for k, v in d.items())
    w(f"{'params':14s}{fmt(r['base']['params']):>34s}{(fmt(a['params']) if a else '-'):>34s}\n")
    for key in ("data_rmse", "heldout_rmse", "residual_rms"):
        w(f"{key:14s}{fmt(r['base'][key]):>34s}{(fmt(a[key]) if a else '-'):>34s}\n")
    w(f"noise floor   {fmt(r['noise_floor'])}\n")
    w("candidates    explained  (on twin)  removed/floor  significant\n")
    for c in r["candidates"]:
        w(f"  {c['effect']:20s}{c['explained_fraction']:8.3f}{c['null_explained_fraction']:10.3f}"
          f"{c['removed_floor_units']:14.3g}  {c['significant']}\n")
    w(f"selected      {r['selected'] or 'nothing'}\n")
    w(f"unexplained   {r['unexplained_fraction']:.3f} of the excess residual; region {r['unexplained_region']}\n")
    if "rel_error" in r:
        for k in ("base", "augmented"):
            if r["rel_error"][k]:
                w(f"rel. error    {k}: " + ", ".join(f"{n} {100 * v:.2f} %" for n, v in r["rel_error"][k].items()) + "\n")
    w(f"verdict       {r['verdict']}\n")
    w(f"wall          {r['wall_s']:.0f} s\n")


def run(cfg: DictConfig) -> dict:
    c = OmegaConf.to_container(cfg, resolve=True)
    c["trainer"] = check_trainer(c["trainer"])
    configure(_threads(c["trainer"].get("threads")), c["trainer"].get("allocator", "tuned"))
    out_dir, choices, _ = _hydra_context()
    _check_paths(out_dir.resolve(), c["tracking"]["uri"])
    claim_run_dir(out_dir, "crowd-pinn-diagnose", DIAGNOSIS_FILES, hydra_log())
    from mlflow.entities import Param
    from mlflow.tracking import MlflowClient

    uri = c["tracking"]["uri"]
    exp_id, parent = job_experiment(uri, c["tracking"]["experiment"])
    client = MlflowClient(uri)
    tags = {k: str(v) for k, v in choices.items() if not k.startswith("hydra")}
    tags["diagnosis.role"] = "parent"
    if parent:
        tags["mlflow.parentRunId"] = parent
    run_id = client.create_run(exp_id, run_name="diagnose", tags=tags).info.run_id
    try:
        items = [(k, str(v)[:6000]) for k, v in flatten(c).items()]
        for i in range(0, len(items), 100):
            client.log_batch(run_id, params=[Param(k, v) for k, v in items[i:i + 100]])
        report, figs = diagnose(c, cfg, out_dir, client, exp_id, run_id)
        report["mlflow_run_id"] = run_id
        (out_dir / "diagnosis.json").write_text(json.dumps(report, indent=2))
        metrics = {"unexplained_fraction": report["unexplained_fraction"], "n_selected": len(report["selected"]),
                   "wall_s": report["wall_s"]}
        for role in ("base", "augmented"):
            if report[role]:
                for key in ("heldout_rmse", "data_rmse", "residual_rms"):
                    metrics.update({f"{role}_{key}_{k}": v for k, v in report[role][key].items()})
        for k, v in metrics.items():
            client.log_metric(run_id, k, float(v))
        client.set_tag(run_id, "selected", ",".join(report["selected"]) or "none")
        client.log_artifact(run_id, str(out_dir / "diagnosis.json"))
        for p in figs:
            client.log_artifact(run_id, str(p), artifact_path="figures")
        client.set_terminated(run_id, "FINISHED")
    except KeyboardInterrupt:
        client.set_terminated(run_id, "KILLED")
        raise
    except BaseException:
        client.set_terminated(run_id, "FAILED")
        raise
    print_table(report)
    log.info(f"diagnosis: {out_dir / 'diagnosis.json'}")
    return report


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def _main(cfg: DictConfig) -> float:
    try:
        return float(run_cli(run, cfg)["unexplained_fraction"])
    except KeyboardInterrupt as e:
        print(f"crowd-pinn: interrupted ({e or 'Ctrl-C'}); the MLflow runs are marked KILLED", file=sys.stderr)
        sys.exit(130)


main = entry(_main)

if __name__ == "__main__":
    main()
