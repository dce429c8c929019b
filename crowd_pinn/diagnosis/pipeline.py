"""The diagnosis: fit the declared model, find the residual it leaves, trace it to the effect the
model lacks, add that effect, and report the error before and after.

1. base fit: the declared model (identify.effects, usually none), exactly as crowd-pinn-train.
2. residual: f1, f2x, f2y of the declared model on the *fitted state* at ``diagnosis.n_eval`` Sobol
   points. All fits of a diagnosis weight the PDE term by ``diagnosis.pde_weight`` (0.1) times
   loss.weights.pde, so the state follows the data more closely than the declared model would like
   and the residual shows what the model lacks instead of being absorbed into a misfit. The fitted
   state is the data's reconstruction that is smooth where the data are sparse, with derivatives
   (and lap v) that noise alone does not drive; a model-free interpolant of scattered noisy data
   would put the noise into every derivative. The price is that the fit has pulled the state
   towards the declared model, so the residual is measured against the same pipeline run on a
   null-effect *twin* (diagnosis/twin.py): its residual RMS is the noise floor, and the candidates' explained
   fractions on it are what they reach by chance.
3. trace: least-squares fits of each library candidate (the effects registry) on the state, and the
   configured selector (selection.py, ``diagnosis.selector``).
4. refit: the PINN again with the selected effects' parameters trainable, warm-started from the base
   fit and the regression's parameter estimates; kept only if it predicts the held-out
   observations better than the control (the base model trained on from the base fit with the
   refit's budget), beyond the spread between base fits from other seeds, and its values are
   plausible (refit_verdict.py); else reported as tried and rejected, the base model staying the result.
5. bias: a kept refit's values have the pipeline's own bias removed (``diagnosis.bias_correction``,
   fit_bias_twin): the augmented model's twin, fitted as the refit was, shows how far the fit moves
   values it knows exactly; the values less that move are reported beside the refit's.
6. report: the record written as diagnosis.json, residual maps, parameter trajectories and the
   candidate ranking; in MLflow one child run per fit (base, twin, augmented, control, base_seedK,
   bias_twin) under the command's.

Where the diagnosis has two processes (diagnosis.workers, fits.py), the seed fits run beside the
base fit and the control beside the refit.
"""
from __future__ import annotations

import copy
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import qmc

from crowd_pinn.training.build import RunData, check_trainer, declared_model, load_data, refuse_simulation_only
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.diagnosis import attribution as A
from crowd_pinn.diagnosis import plots as dplots
from crowd_pinn.diagnosis.detection import check_detection, injected_values, limit_record
from crowd_pinn.diagnosis.fits import ChildFits, Pending, ThreadSplit, check_workers, fit_config, seed_fit_names
from crowd_pinn.diagnosis.refit_verdict import RefitVerdict, implausible, judge_refit
from crowd_pinn.diagnosis.selection import SELECTORS
from crowd_pinn.diagnosis.twin import observed_state, scatter_noise, twin_datasets
from crowd_pinn.model import EFFECTS, get_effect, inside_boxes
from crowd_pinn.training.metrics import FIELDS, field_rmse, relative_errors

__all__ = ["Fitted", "Prepared", "check_command", "check_diagnosis", "detection_limits", "diagnose", "eval_points", "fit_beside", "fit_twins", "further_rounds", "prepare",
           "problem_train", "round_folders", "twin_names", "unseen"]

log = logging.getLogger("crowd_pinn")


def eval_points(sc, n: int, seed: int) -> np.ndarray:
    """n scrambled-Sobol points (x, y, t) in the domain, obstacles excluded."""
    lo = [sc.domain["x"][0], sc.domain["y"][0], sc.domain["t"][0]]
    hi = [sc.domain["x"][1], sc.domain["y"][1], sc.domain["t"][1]]
    P = qmc.scale(qmc.Sobol(3, seed=seed).random(2 * n), lo, hi)
    return P[~inside_boxes(P[:, 0], P[:, 1], sc.obstacles)][:n]


def problem_train(problem) -> np.ndarray:
    """The training observations as the problem holds them (t, x, y, rho, vx, vy; noise included)."""
    X = problem.X_obs.double().cpu().numpy()
    return np.c_[X[:, 2], X[:, 0], X[:, 1], problem.u_obs.double().cpu().numpy()]


@dataclass
class Fitted:
    """One fit seen by the diagnosis: its problem, the model it declares, the state at the
    evaluation points and the residual of that model on it."""

    problem: object
    model: object
    state: A.State
    residual: dict

    @classmethod
    def of(cls, problem, model, points):
        state = A.evaluate_state(problem.net, points)
        return cls(problem, model, state, A.residual(model, state, problem.values()))

    def summary(self, data: RunData) -> dict:
        return {"params": self.problem.values(), "data_rmse": field_rmse(self.problem, problem_train(self.problem)),
                "heldout_rmse": field_rmse(self.problem, data.heldout), "residual_rms": A.rms(self.residual)}


def noise_floor(residual: dict) -> dict:
    """The twin's residual RMS per component (a component at zero gets 1e-3 of the largest)."""
    r = A.rms(residual)
    top = max(r.values())
    return {k: max(v, 1e-3 * top, 1e-12) for k, v in r.items()}


TWIN_STARTS = ("observed", "fitted")  # diagnosis.twin.initial (twin.py)


def twin_data_of(data: RunData, fitted: Fitted, sigma: dict, dg: dict, seeds, label: str, effects=(),
                 values=None) -> tuple[list[RunData], dict]:
    """Twins of the data made by the model ``fitted`` declares (with ``effects`` added at ``values``,
    an injected effect): simulated by the solver at its fitted values from a state at t0 (twin.py,
    diagnosis.twin.initial: the data's observed initial rows smoothed, or the fitted state), observed
    at the data's points (training and held-out) with noise ``sigma``, one noise draw per seed;
    with the observed start also at the data's initial rows, with their own noise.
    Returns (their RunData, the twin's description, with which state it started from)."""
    sc = data.dataset.scenario

    def at_t0(x, y):
        u = fitted.problem.predict(np.c_[np.full(len(x), sc.domain["t"][0]), x, y])
        return u[:, 0], u[:, 1], u[:, 2]

    start, initial, rows, row_noise = at_t0, "fitted state", None, None
    if dg["twin"].get("initial", "fitted") == "observed":
        observed = observed_state(data.initial, sc.domain)
        if observed is not None:
            start, rows, row_noise = observed
            initial = f"observed initial rows ({len(rows)})"
    sets, info = twin_datasets(sc, start, {**fitted.problem.values(), **(values or {})},
                               list(fitted.model.effects) + list(effects), data.train, data.heldout, sigma,
                               float(dg["twin"]["cell"]), float(dg["twin"]["snapshot_dt"]), list(seeds),
                               fitted.model.constants, rows, row_noise)
    info.pop("solution")
    info["initial"] = initial
    if row_noise is not None:
        info["initial_noise"] = row_noise
    runs = [RunData(d, d.observations, d.heldout if d.heldout is not None else np.empty((0, 6)), d.initial,
                    f"{label} of {data.source}", []) for d in sets]
    return runs, info


def twin_names(count: int, suffix: str = "") -> list[str]:
    """The run folders of the ``count`` null twins: twin, twin2, twin3, ... (``suffix``: a later
    round's, e.g. twin_r2)."""
    return [f"{name}{suffix}" for name in ["twin"] + [f"twin{j}" for j in range(2, count + 1)]]


def round_folders(count: int, rounds: int) -> list[str]:
    """The run folders of the further rounds 2..``rounds`` (diagnosis.selector.max_effects): each
    round's twins, refit and control."""
    return [name for r in range(2, rounds + 1)
            for name in [*twin_names(count, f"_r{r}"), f"augmented_r{r}", f"control_r{r}"]]


def twin_seed(seed: int, j: int) -> int:
    """The noise seed of twin j (0, 1, ...): the first twin keeps the run's seed."""
    return seed + 7919 * j


def fit_beside(fits: ChildFits, jobs) -> list:
    """The fits ``jobs`` [(name, data, keyword arguments of a fit)], two at a time where the
    diagnosis has a second process: every other one is started there while this process fits the
    next. Returns their problems, in order."""
    problems, pending = [None] * len(jobs), {}
    for i, (name, run_data, kw) in enumerate(jobs):
        if i % 2 == 0 and i + 1 < len(jobs):
            pending[i] = fits.start(name, run_data, **kw)
        else:
            problems[i] = fits(name, run_data, **kw)[0]
    for i, p in pending.items():
        problems[i] = p.result()
    return problems


def twin_count(dg: dict) -> int:
    count = dg.get("twins", 1)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ConfigError(f"diagnosis.twins must be a whole number of null twins (1 or more; the score selector's "
                          f"test needs 2 and has one degree of freedom fewer), got {count!r}")
    if count < 2 and (dg.get("selector") or {}).get("name") == "score":
        raise ConfigError(f"diagnosis.twins = {count}: the score selector needs at least 2 null twins (the spread "
                          f"of their scores is its yardstick); set diagnosis.twins=2 or more")
    return count


def twin_noise(data: RunData, data_rmse: dict) -> dict:
    """The twins' noise: the data's scatter (twin.py), at most the base fit's misfit."""
    sigma = scatter_noise(data.train, data.dataset.scenario.domain)
    return {k: min(sigma[k], data_rmse[k]) for k in FIELDS}


def fit_twins(fits: ChildFits, data: RunData, fitted: Fitted, sigma: dict, dg: dict, seed: int, points,
              suffix: str = "", refit_from: Fitted | None = None):
    """The null-effect twins of the model ``fitted`` declares: simulated by the solver once at its
    fitted parameters from its fitted state at t0, observed like the data with diagnosis.twins
    independent noise draws ``sigma``, each fitted as ``fitted`` was (own seed; the round's
    ``suffix`` on the folders): the base model's as the base fit, from a fresh network
    (twin.warm_start: false) with its budget; a later round's, whose ``fitted`` is a refit, as
    that refit: its effects trainable, from ``refit_from``'s network (the base fit), with the
    refit's budget. The first twin's residual RMS is the noise floor; all of them are the score
    test's null draws. Returns (their fits, the twin's description)."""
    count = twin_count(dg)
    runs, info = twin_data_of(data, fitted, sigma, dg, [twin_seed(seed, j) for j in range(count)], "twin")
    warm = fitted.problem if dg["twin"].get("warm_start") else None
    config, budget = None, "twin"
    if refit_from is not None:  # a later round's twins are fitted with the effects kept so far, as the refit was
        config = copy.deepcopy(fits.c)
        config["identify"]["effects"] = list(fitted.model.effects)
        config["identify"]["init"] = {**config["identify"]["init"], **fitted.problem.values()}
        warm = refit_from.problem if dg.get("warm_start", True) else None
        budget = "augmented"
    jobs = [(name, run, {"c": config, "warm": warm, "seed": None if j == 0 else seed + j, "budget": budget})
            for j, (name, run) in enumerate(zip(twin_names(count, suffix), runs))]
    return [Fitted.of(p, fitted.model, points) for p in fit_beside(fits, jobs)], {**info, "noise": sigma}


def fit_bias_twin(fits: ChildFits, data: RunData, augmented: Fitted, sigma: dict, dg: dict, seed: int) -> dict:
    """The refit's own bias, by a parametric bootstrap: the augmented model's twin (its fitted
    values and state, observed like the data with noise ``sigma``) is fitted exactly as the refit
    was, warm-started from the refit's network and values (diagnosis.fit.bias_twin iterations; its
    values move in the first iterations, docs/diagnosis.md). Whatever the fit moves away from the
    values the twin was made with is the pipeline's bias b near those
    values (the network's smoothing of lap v, the observation operator, the PDE weight's pull), so
    value - b is the estimate with it removed (to first order: b is taken as constant between the
    truth and the fitted values). A correction that would leave a value not positive or outside its
    effect's plausible range says the bias is not that constant: it is then recorded, not applied.
    Returns {fitted_on_twin, bias, corrected, applied, why}."""
    (twin_data,), _ = twin_data_of(data, augmented, sigma, dg, [seed + 1], "bias twin")
    values = augmented.problem.values()
    cb = copy.deepcopy(fits.c)
    cb["identify"]["effects"] = list(augmented.model.effects)
    cb["identify"]["init"] = {**cb["identify"]["init"], **values}
    problem, _ = fits("bias_twin", twin_data, cb, warm=augmented.problem)
    on_twin = problem.values()
    bias = {k: on_twin[k] - values[k] for k in values}
    corrected = {k: values[k] - bias[k] for k in values}
    flaws = [f"{k} would be {v:.3g}" for k, v in corrected.items() if not v > 0]
    flaws += [f"{k} would be {v:.3g}, outside its plausible range [{lo:g}, {hi:g}]"
              for k, (v, lo, hi) in implausible(augmented.model.effects, corrected).items() if v > 0]
    why = "applied" if not flaws else "not applied: " + "; ".join(flaws)
    return {"fitted_on_twin": on_twin, "bias": bias, "corrected": corrected if not flaws else dict(values),
            "applied": not flaws, "why": why}


def refit(fits: ChildFits, c: dict, data: RunData, base: Fitted, selected: list, reg_params: dict, points,
          name: str = "augmented"):
    """The PINN again with the selected effects declared, their parameters starting from the
    regression's estimates (at least a tenth of the effect's default start)."""
    ca = copy.deepcopy(c)
    ca["identify"]["effects"] = list(base.model.effects) + selected
    model = declared_model(ca["identify"], data.dataset.scenario)
    init = {**ca["identify"]["init"], **base.problem.values()}
    for e in selected:
        for k in get_effect(e).parameters:
            if k in model.parameter_names:
                init[k] = max(float(reg_params.get(k, 0.0)), 0.1 * A.effect_init(e)[k])
    ca["identify"]["init"] = init
    warm = base.problem if c["diagnosis"].get("warm_start", True) else None
    problem, _ = fits(name, data, ca, warm=warm, budget="augmented")
    return Fitted.of(problem, model, points)


def detection_limits(fits: ChildFits, data: RunData, base: Fitted, ranking, floor: dict, dg: dict, selector,
                     noise: dict, seed: int, points) -> dict:
    """Each injectable candidate's detection limit (detection.py): the twin with the effect injected
    at diagnosis.detection.inject, fitted as the twins were (two at a time where the diagnosis has a
    second process), scored against the declared model and set against the candidate's null scores
    of the first round (``ranking``'s). Returns {note, limits: [records]}."""
    spec = check_detection(dg.get("detection"), dg["candidates"])
    critical_t = getattr(selector, "critical_t", None)
    if critical_t is None:
        return {"note": f"the {selector.rule['name']} selector states no false-alarm rate, so no detection limit",
                "limits": []}
    null_z = {r["effect"]: r["score"][0]["null_z"] for r in ranking if r.get("score")}
    tested = [k for k in dg["candidates"] if k in null_z]
    names = [k for k in tested if k in spec["inject"]]
    critical = critical_t(len(tested), len(next(iter(null_z.values()))))
    warm = base.problem if dg["twin"].get("warm_start") else None
    jobs = []
    for i, k in enumerate(names):
        (run,), _ = twin_data_of(data, base, noise, dg, [seed + 31 + i], f"twin with {k}", [k],
                                 injected_values(k, spec["inject"][k]))
        jobs.append((f"inject_{k}", run, {"warm": warm, "seed": seed + 50 + i, "budget": "twin"}))
    limits = []
    for k, problem in zip(names, fit_beside(fits, jobs)):
        z = A.score(base.model, A.evaluate_state(problem.net, points), problem.values(), k, floor)
        limits.append(limit_record(k, spec["inject"][k], z, null_z[k], critical, spec["power"]))
    skipped = [k for k in tested if k not in spec["inject"]]
    note = f"no injection magnitude in diagnosis.detection.inject for {', '.join(skipped)}" if skipped else ""
    return {"note": note, "limits": limits}


def check_candidates(candidates):
    unknown = [k for k in candidates if k not in EFFECTS.names()]
    if unknown:
        raise ConfigError(f"diagnosis.candidates: unknown effect '{unknown[0]}'; valid names: "
                          f"{', '.join(EFFECTS.names())}")
    refuse_simulation_only(candidates, "diagnosis.candidates")


@dataclass
class Prepared:
    """What a diagnosis checks and loads before any MLflow run opens (bad input then leaves no
    run behind): the config with the diagnosis's PDE weight, the data, the selector."""

    config: dict
    data: RunData
    selector: object
    started: float  # perf_counter at the start, for the report's wall time


def prepare(c: dict) -> Prepared:
    started = time.perf_counter()
    selector = check_diagnosis(c)
    c = copy.deepcopy(c)
    c["loss"]["weights"]["pde"] = float(c["loss"]["weights"].get("pde", 1.0)) * float(c["diagnosis"]["pde_weight"])
    data = load_data(c, c["trainer"]["seed"])
    data.log_notes(log)
    return Prepared(c, data, selector, started)


def check_command(c: dict) -> None:
    """crowd-pinn-diagnose's values that need no data: the trainer's and the diagnosis's."""
    check_trainer(c["trainer"])
    check_diagnosis(c)


def check_diagnosis(c: dict):
    """The diagnosis group's values, each checked (one sentence for the first bad one); returns the
    selector. Needs the config only, not the data: crowd-pinn-diagnose runs it on the composed
    command line before Hydra makes the run folder, so a refused command leaves nothing behind."""
    dg = c["diagnosis"]
    check_candidates(dg["candidates"])
    for name in ("base", "twin", "augmented", "bias_twin"):  # a bad iteration count is refused before any run opens
        fit_config(c, name)
    check_workers(dg.get("workers", 1))
    twin_count(dg)
    check_detection(dg.get("detection"), dg["candidates"])
    seeds = dg.get("refit_seeds", 0)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 0:
        raise ConfigError(f"diagnosis.refit_seeds must be a whole number of base fits from other seeds (0 or more), "
                          f"got {seeds!r}")
    limit = dg.get("refit_max_unexplained", 1.0)
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not 0 <= limit <= 1:
        raise ConfigError(f"diagnosis.refit_max_unexplained must be a share between 0 and 1 of the base residual's "
                          f"excess, got {limit!r}")
    if not isinstance(dg.get("bias_correction", False), bool):
        raise ConfigError(f"diagnosis.bias_correction must be true or false, got {dg['bias_correction']!r}")
    if dg["twin"].get("initial", "fitted") not in TWIN_STARTS:
        raise ConfigError(f"diagnosis.twin.initial must be one of {', '.join(TWIN_STARTS)} (the twins' state at t0), "
                          f"got {dg['twin']['initial']!r}")
    return SELECTORS.build(dg["selector"])


def diagnose(prepared: Prepared, composed, out_dir: Path, client, exp_id: str, parent_id: str,
             split: ThreadSplit | None = None):
    """The whole loop, its fits in ``split.processes`` processes sharing the diagnosis's torch
    threads (diagnosis.workers, fits.py; default: one process); returns (the report record, its
    figures)."""
    c, data, selector = prepared.config, prepared.data, prepared.selector
    dg, seed = c["diagnosis"], c["trainer"]["seed"]
    sc = data.dataset.scenario
    points = eval_points(sc, int(dg["n_eval"]), seed)
    with ChildFits(c, composed, out_dir, client, exp_id, parent_id, seed, split) as fits:
        # the refit test's seed fits need only the data: a second process runs them beside the base fit
        others = [fits.start(name, data, seed=seed + k, budget="base")
                  for k, name in enumerate(seed_fit_names(seed, int(dg.get("refit_seeds", 0))), start=1)]
        base_problem, _ = fits("base", data)
        base = Fitted.of(base_problem, declared_model(c["identify"], sc), points)
        base_summary = base.summary(data)
        sigma = twin_noise(data, base_summary["data_rmse"])
        twins, twin_info = fit_twins(fits, data, base, sigma, dg, seed, points)
        twin = twins[0]
        floor = noise_floor(twin.residual)
        _, _, null_rows = A.rank(base.model, twin.state, twin.problem.values(), dg["candidates"], floor)
        null = {r["effect"]: r["explained_fraction"] for r in null_rows}
        draws = [(t.state, t.problem.values()) for t in twins]
        ranking, selected, reg_params = selector.select(base.model, base.state, base.problem.values(),
                                                        dg["candidates"], floor, null, draws)
        limits = None
        if dg.get("detection"):
            limits = detection_limits(fits, data, base, ranking, floor, dg, selector, twin_info["noise"], seed, points)
        tried, test, bias, rounds, kept = None, None, None, [], []
        if selected:
            tried, test = try_refit(fits, data, base, selected, reg_params, points, floor, others, base)
        augmented = tried if test is not None and test.kept else None
        if augmented is not None:
            augmented, rounds, kept = further_rounds(fits, data, base, augmented, selected, selector, sigma, others,
                                                     points)
            if dg.get("bias_correction"):  # the final model's own bias, fitted as its refit was
                bias = fit_bias_twin(fits, data, augmented, sigma, dg, seed)
    report = report_record(data, dg, base, base_summary, augmented, twin, twin_info, floor,
                           ranking, selected, reg_params, selector.rule, points)
    report["twins"] = {"count": len(twins), "folders": twin_names(len(twins)),
                       "params": [t.problem.values() for t in twins]}
    if limits is not None:
        report["detection"] = limits
        if not selected and limits["limits"]:
            report["verdict"] += "; " + unseen(limits["limits"])
    if rounds:  # the rounds after the first kept refit
        report["rounds"] = rounds
        if len(kept) > len(selected):
            report["verdict"] = verdict(kept, report["unexplained_fraction"], False, float(dg["unexplained_warn"]),
                                        report["unexplained_region"])
    if test is not None:
        report["refit_test"] = test.record()
        report["kept"] = list(kept) if test.kept else []
        if not test.kept:  # what was tried stays on record: its values and held-out error
            report["tried"] = tried.summary(data)
            report["verdict"] = (f"{', '.join(selected)} explained part of the residual but the refit was "
                                 f"{test.why}; the model stays the base model, and what the residual shows "
                                 f"lies outside the library, half of its excess in {where(report['unexplained_region'])}")
    if bias is not None:
        report["bias_correction"] = bias
        if sc.truth:
            report["rel_error"]["corrected"] = relative_errors(bias["corrected"], sc.truth)
    unused = {p.name: "run beside the base fit (diagnosis.workers); no refit needed the seed spread"
              for p in others if p.started and not p.used}
    if unused:  # fits a second process ran ahead that the verdict did not need: on record, not in the result
        report["unused_fits"] = unused
    figs = report_figures(out_dir, dg, sc, base, augmented, floor, ranking, selector.rule)
    if limits is not None and limits["limits"]:
        figs.append(dplots.detection_curves(limits["limits"], out_dir / "detection.png"))
    report["wall_s"] = time.perf_counter() - prepared.started
    report["figures"] = [p.name for p in figs]
    return report, figs


def try_refit(fits: ChildFits, data: RunData, current: Fitted, selected, reg_params: dict, points, floor,
              others: list[Pending], base: Fitted, suffix: str = ""):
    """The refit of ``current`` + ``selected`` and its test (held_out_test) against ``current``
    trained on; the seed spread is the base model's (``others`` against ``base``). With a second
    process the control runs there beside the refit. Returns (the refit, the test)."""
    dg = fits.c["diagnosis"]
    control = start_control(fits, data, current, f"control{suffix}")
    tried = refit(fits, fits.c, data, current, selected, reg_params, points, f"augmented{suffix}")
    left = unexplained_share(dg, current, tried, floor)[1]
    test = held_out_test(dg, data, control.result(), tried, selected, left)
    if test.kept and others:  # the seed spread is needed only by a refit that wins
        test = held_out_test(dg, data, control.result(), tried, selected, left, [p.result() for p in others], base)
    return tried, test


def further_rounds(fits: ChildFits, data: RunData, base: Fitted, current: Fitted, kept: list, selector, sigma: dict,
                   others: list[Pending], points) -> tuple[Fitted, list, list]:
    """After a kept refit the loop goes on: the remaining candidates are tested again, by the same
    selector, on the refit's own residual against its own twins (the model with the effects kept so
    far, refitted on each), and a selected one is refitted and tested against that model trained
    on; until nothing passes or selector.max_effects are kept. Returns (the final fit, the rounds'
    records, every kept effect)."""
    dg, seed = fits.c["diagnosis"], fits.seed
    rounds, kept = [], list(kept)
    limit = int(selector.rule.get("max_effects", 2))
    while len(kept) < limit:
        remaining = [k for k in dg["candidates"] if k not in current.model.effects]
        if not remaining:
            break
        suffix = f"_r{len(rounds) + 2}"
        twins, _ = fit_twins(fits, data, current, sigma, dg, seed, points, suffix, refit_from=base)
        floor = noise_floor(twins[0].residual)
        _, _, null_rows = A.rank(current.model, twins[0].state, twins[0].problem.values(), remaining, floor)
        null = {r["effect"]: r["explained_fraction"] for r in null_rows}
        draws = [(t.state, t.problem.values()) for t in twins]
        ranking, selected, reg_params = selector.select(current.model, current.state, current.problem.values(),
                                                        remaining, floor, null, draws)
        selected = selected[: limit - len(kept)]
        record = {"round": len(rounds) + 2, "model": list(current.model.effects), "noise_floor": floor,
                  "candidates": [candidate_row(r) for r in ranking], "selected": selected, "kept": []}
        rounds.append(record)
        if not selected:
            break
        tried, test = try_refit(fits, data, current, selected, reg_params, points, floor, others, base, suffix)
        record.update(refit_test=test.record(), params=tried.problem.values(), heldout_rmse=tried.summary(data)["heldout_rmse"])
        if not test.kept:
            break
        record["kept"] = list(selected)
        kept += selected
        current = tried
    return current, rounds, kept


def candidate_row(r: dict) -> dict:
    """A ranking row as the report keeps it."""
    return {k: r[k] for k in ("effect", "explained_fraction", "null_explained_fraction", "removed_floor_units",
                              "params", "significant", "score") if k in r}


def start_control(fits: ChildFits, data: RunData, base: Fitted, name: str = "control") -> Pending:
    """The control of the refit test: the model ``base`` declares trained on from its fit for as
    many iterations as the refit (diagnosis.fit.augmented), no effect added; started (fits.start)."""
    c = copy.deepcopy(fits.c)
    c["identify"]["effects"] = list(base.model.effects)
    c["identify"]["init"] = {**c["identify"]["init"], **base.problem.values()}
    warm = base.problem if c["diagnosis"].get("warm_start", True) else None  # as the refit starts
    return fits.start(name, data, c, warm=warm, budget="augmented")


def held_out_test(dg, data: RunData, control, tried: Fitted, selected, unexplained: float, others=(),
                  base: Fitted | None = None) -> RefitVerdict:
    """The refit as a test (diagnosis/refit_verdict.py): the augmented fit against the control (the
    base model with the refit's budget, a problem) on the held-out observations, beyond the spread
    of base fits from other seeds (``others``, problems, against ``base``), its parameters against
    their plausible ranges, and the share of the base residual's excess it leaves (``unexplained``)
    against diagnosis.refit_max_unexplained."""
    rows = data.heldout
    limit = {"unexplained": unexplained, "max_unexplained": float(dg.get("refit_max_unexplained", 1.0))}
    if rows is None or not len(rows):
        return judge_refit(selected, tried.problem.values(), None, None, rows, float(dg.get("refit_z", 2.0)), **limit)
    control_pred, tried_pred = control.predict(rows[:, :3]), tried.problem.predict(rows[:, :3])
    seeds = [p.predict(rows[:, :3]) for p in others]
    reference = base.problem.predict(rows[:, :3]) if base is not None else None
    return judge_refit(selected, tried.problem.values(), control_pred, tried_pred, rows, float(dg.get("refit_z", 2.0)),
                      seeds, reference, **limit)


def unexplained_share(dg, base: Fitted, final: Fitted | None, floor: dict) -> tuple[float, float, bool]:
    """(the base residual's excess over the floor in chi2 units, the share of it the augmented
    model leaves, whether the base sits at the floor)."""
    excess_base = A.chi2(base.residual, floor) - len(A.COMPONENTS)
    at_floor = excess_base < float(dg["floor_excess"]) * len(A.COMPONENTS)  # within the twin's chance spread
    if excess_base <= 0 or (at_floor and final is None):
        return excess_base, 0.0, at_floor  # nothing above the noise floor to explain
    if final is None:
        return excess_base, 1.0, at_floor
    left = (A.chi2(final.residual, floor) - len(A.COMPONENTS)) / excess_base
    return excess_base, float(np.clip(left, 0.0, 1.0)), at_floor


def report_record(data, dg, base: Fitted, base_summary: dict, augmented: Fitted | None, twin: Fitted, twin_info,
                  floor, ranking, selected, reg_params, rule, points) -> dict:
    """diagnosis.json: the fits before and after, the floor, the candidates, the verdict."""
    final = augmented or base
    excess_base, unexplained, at_floor = unexplained_share(dg, base, augmented, floor)
    share = float(dg["region_share"])
    e_after = A.energy(final.residual, floor)
    base_summary["unexplained_fraction"] = 0.0 if (excess_base <= 0 or at_floor) else 1.0
    base_summary["residual_region"] = A.region(points, A.energy(base.residual, floor), share)
    region_after = A.region(points, e_after, share)  # of the final model: the augmented one, or the base
    after = None
    if augmented is not None:
        after = {**augmented.summary(data), "unexplained_fraction": unexplained, "residual_region": region_after}
    sigma = twin_info.pop("noise")
    report = {
        "dataset": data.source,
        "residual_state": "fitted PINN state (see crowd_pinn/diagnosis/pipeline.py for why)",
        "base": base_summary, "noise_floor": floor,
        "noise_floor_method": "residual RMS of the same fit on a null-effect twin (declared model at the "
                              "fitted parameters, same points, noise at the data's scatter)",
        "data_noise_estimate": sigma, "twin": {**twin_info, "params": twin.problem.values()},
        "chi2_base": A.chi2(base.residual, floor), "chi2_after": A.chi2(final.residual, floor),
        "candidates": [candidate_row(r) for r in ranking],
        "selected": selected,
        "regression_params": reg_params if selected else None,
        "augmented": after,
        "unexplained_fraction": unexplained,
        "unexplained_region": region_after,
        "base_excess_floor_units": excess_base / len(A.COMPONENTS),
        "verdict": verdict(selected, unexplained, at_floor, float(dg["unexplained_warn"]), region_after),
        "rule": rule, "wall_s": None,
    }
    truth = data.dataset.scenario.truth
    if truth:
        report["truth"] = truth
        report["rel_error"] = {"base": relative_errors(base_summary["params"], truth),
                               "augmented": relative_errors(after["params"], truth) if after else None,
                               "final": relative_errors((after or base_summary)["params"], truth)}
    return report


def report_figures(out_dir: Path, dg, sc, base: Fitted, augmented: Fitted | None, floor, ranking, rule):
    times = np.linspace(*sc.domain["t"], int(dg["map_times"]) + 2)[1:-1]
    histories = [out_dir / "base" / "history.csv"] + ([out_dir / "augmented" / "history.csv"] if augmented else [])
    figs = [dplots.residual_maps(base.problem.net, base.model, base.problem.values(), floor, sc, times,
                                 out_dir / "residual_base.png", "base model"),
            dplots.ranking(ranking, rule, out_dir / "candidates.png"),
            dplots.trajectories(histories, sc.truth, out_dir / "parameters.png")]
    if augmented is not None:
        added = [e for e in augmented.model.effects if e not in base.model.effects]
        figs.append(dplots.residual_maps(augmented.problem.net, augmented.model, augmented.problem.values(), floor,
                                         sc, times, out_dir / "residual_augmented.png",
                                         "augmented: + " + ", ".join(added)))
    return figs


def unseen(limits: list[dict]) -> str:
    """The detection limits in words: 'weaker than kappa ≈ 0.041, mu ≈ 0.12 would not be seen here
    (power 0.8 at a 5 % false-alarm rate)'."""
    parts = [f"{r['parameter']} ≈ {r['limit']:.2g}" if np.isfinite(r["limit"]) else f"any {r['parameter']}"
             for r in limits]
    return (f"an effect weaker than {', '.join(parts)} would not be seen here (detected with probability "
            f"{limits[0]['power_goal']:g}; {', '.join(r['effect'] for r in limits)})")


def where(region: dict) -> str:
    """The region box in words: 'x 6.7–17.1 m, y 3.4–6.6 m, t 0.0–2.7 s'."""
    units = {"x": "m", "y": "m", "t": "s"}
    return ", ".join(f"{q} {region[q][0]:.1f}–{region[q][1]:.1f} {units[q]}" for q in ("x", "y", "t") if q in region)


def verdict(selected, unexplained, at_floor, warn, region: dict) -> str:
    if at_floor and not selected:
        return ("the base residual is within diagnosis.floor_excess noise floors of the twin's: nothing to explain, "
                "nothing selected")
    if not selected:
        return ("the base residual exceeds the noise floor but no candidate explains it significantly: an effect "
                f"outside the library, where half of the excess lies in {where(region)}")
    verb = "explains" if len(selected) == 1 else "explain"
    if unexplained > warn:
        return (f"{', '.join(selected)} {verb} part of the residual, but {100 * unexplained:.0f} % of its excess over "
                f"the noise floor remains (above {100 * warn:.0f} %): the model still lacks an effect outside the "
                f"library, where half of what remains lies in {where(region)}")
    return f"{', '.join(selected)} {verb} the residual: {100 * unexplained:.0f} % of its excess over the noise floor remains"
