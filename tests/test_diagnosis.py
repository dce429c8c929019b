"""The diagnosis: attribution on exact (solver) states of scenarios unlike the study's, the
noise estimate, the twins, the region, the refit as a test and the checks of its inputs. The
command end to end is test_diagnose_command.py; how its fits run (processes, threads, stops)
test_diagnosis_fits.py."""
import copy
import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.diagnosis import attribution as A
from crowd_pinn.data.dataset import Scenario
from crowd_pinn.model import CrowdModel
from crowd_pinn.data.synthetic import simulate
from crowd_pinn.diagnosis import SELECTORS
from crowd_pinn.diagnosis.twin import observed_state, scatter_noise, smoothing_spline, twin_dataset, twin_datasets

from conftest import DIAGNOSIS_CANDIDATES as CANDIDATES, SMALL_DATA, run_cli, seed_store

RULE = dict(significance=1.0, min_explained=0.25, null_factor=2.0, max_effects=2)
# a scenario unlike the study's corridor: 12 m x 6 m, other density profile, speeds, parameters
# and a 2 s horizon (expansive along x, so the solution stays resolved)
SCENE = {
    "name": "hall", "domain": {"x": [0.0, 12.0], "y": [0.0, 6.0], "t": [0.0, 2.0]}, "v_max": 1.3,
    "v0": [1.0, 0.0], "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"},
    "truth": {"alpha": 1.6, "c": 1.2},
    "initial": {"background": 0.12, "ridges": [{"amplitude": 0.5, "y": 2.0, "sigma_y": 1.2, "x_front": 4.0, "width": 1.5},
                                               {"amplitude": 0.3, "y": 4.5, "sigma_y": 1.0, "x_front": 6.5, "width": 1.8}],
                "velocity_fraction": 0.6, "vy_amplitude": 0.2},
    "grid": [96, 48], "snapshot_dt": 0.02,
}


def _solve(effects=(), extra=None, zones=None):
    cfg = copy.deepcopy(SCENE)
    cfg["effects"] = list(effects)
    cfg["truth"].update(extra or {})
    if zones:
        cfg["slow_zones"] = zones
    sc, sol = simulate(cfg, *cfg["grid"])
    return sc, sol


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(3)
    return np.stack([rng.uniform(0.3, 11.7, 6000), rng.uniform(0.3, 5.7, 6000), rng.uniform(0.1, 1.9, 6000)], 1)


@pytest.fixture(scope="module")
def null_reference(points):
    """The twin: the base model re-simulated from the state at t0 (what the diagnosis does)."""
    sc, sol = _solve()
    base = CrowdModel(sc.v_max, sc.v0)
    s = A.state_from_solution(sol, points)
    floor = A.rms(A.residual(base, s, sc.truth))
    p0, _ = A.fit_parameters(base, s, {"alpha": 1.0, "c": 1.0}, floor)
    _, _, rows = A.rank(base, s, p0, CANDIDATES, floor)
    return floor, {r["effect"]: r["explained_fraction"] for r in rows}


def _diagnose(points, null_reference, **kw):
    floor, null = null_reference
    sc, sol = _solve(**kw)
    base = CrowdModel(sc.v_max, sc.v0)
    s = A.state_from_solution(sol, points)
    p0, c0 = A.fit_parameters(base, s, {"alpha": 1.0, "c": 1.0}, floor)
    first, selected, params = SELECTORS.build({"name": "stepwise", **RULE}).select(base, s, p0, CANDIDATES, floor, null)
    return sc, first, selected, params, c0


@pytest.mark.parametrize("effect,value", [("pressure", {"kappa": 0.15}), ("gradient_avoidance", {"beta": 0.6}),
                                          ("viscosity", {"mu": 0.4}), ("density_relaxation", {"eta": 1.5}),
                                          ("anticipation", {"ell": 0.7})])
def test_each_library_effect_is_selected_and_recovered(points, null_reference, effect, value):
    sc, first, selected, params, _ = _diagnose(points, null_reference, effects=[effect], extra=value)
    assert selected[:1] == [effect], [(r["effect"], r["explained_fraction"]) for r in first]
    (name, true), = value.items()
    assert abs(params[name] - true) / true < 0.2
    assert abs(params["alpha"] - 1.6) / 1.6 < 0.03 and abs(params["c"] - 1.2) / 1.2 < 0.03
    assert first[0]["effect"] == effect and first[0]["explained_fraction"] > 0.5


def test_nothing_is_selected_without_an_effect(points, null_reference):
    # the same scenario at another resolution: its own discretization error, not the twin's
    cfg_grid = SCENE["grid"]
    SCENE["grid"] = [120, 60]
    try:
        sc, first, selected, params, c0 = _diagnose(points, null_reference)
    finally:
        SCENE["grid"] = cfg_grid
    assert selected == [], [(r["effect"], r["explained_fraction"], r["removed_floor_units"]) for r in first]
    assert abs(params["alpha"] - 1.6) / 1.6 < 0.03 and abs(params["c"] - 1.2) / 1.2 < 0.03


def test_an_effect_outside_the_library_is_not_explained_and_is_located(points, null_reference):
    zone = [{"box": [[6.0, 9.0], [1.0, 3.5]], "factor": 0.5, "edge": 0.4}]
    sc, first, selected, params, c0 = _diagnose(points, null_reference, zones=zone)
    floor, _ = null_reference
    model = CrowdModel(sc.v_max, sc.v0, selected)
    sc_, sol = _solve(zones=zone)
    s = A.state_from_solution(sol, points)
    e = A.energy(A.residual(model, s, params), floor)
    left = (e.mean() - 3) / (c0 - 3)
    assert left > 0.3  # most of the excess stays unexplained
    box = A.region(points, e)
    assert box["x"][0] < 9.0 and box["x"][1] > 6.0 and box["y"][0] < 3.5 and box["y"][1] > 1.0
    assert (box["x"][1] - box["x"][0]) * (box["y"][1] - box["y"][0]) < 0.5 * 12 * 6


def test_scatter_noise_estimates_the_noise_of_a_smooth_field():
    rng = np.random.default_rng(0)
    n = 8000
    t, x, y = rng.uniform(0, 3, n), rng.uniform(0, 20, n), rng.uniform(0, 10, n)
    clean = np.stack([0.3 + 0.1 * np.sin(0.3 * x - t), 1.0 + 0.2 * np.cos(0.2 * y + 0.5 * t), 0.1 * np.sin(0.4 * x)], 1)
    sig = np.array([0.02, 0.05, 0.01])
    obs = np.c_[t, x, y, clean + rng.normal(0, 1, (n, 3)) * sig]
    est = scatter_noise(obs, {"x": (0, 20), "y": (0, 10), "t": (0, 3)})
    for k, s in zip(("rho", "vx", "vy"), sig):
        assert abs(est[k] - s) / s < 0.2, est


def test_twin_reproduces_the_declared_model_from_the_fitted_state():
    """Started from the solver's own state at t0 with the true parameters, the twin is the data."""
    sc, sol = _solve()
    scn = Scenario(sc.name, sc.domain, sc.v_max, sc.v0, sc.boundaries, truth=sc.truth)
    init = lambda x, y: tuple(sol.sample(np.zeros_like(x), x, y).T)
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(0, 2, 500), rng.uniform(0.5, 11.5, 500), rng.uniform(0.5, 5.5, 500)]
    ds, info = twin_dataset(scn, init, sc.truth, [], pts, pts[:0], {"rho": 0.0, "vx": 0.0, "vy": 0.0},
                            cell=12 / 96, snapshot_dt=0.02)
    ref = sol.sample(pts[:, 0], pts[:, 1], pts[:, 2])
    assert np.sqrt(np.mean((ds.observations[:, 3:] - ref) ** 2)) < 5e-3


def test_the_smoothing_spline_follows_noisy_rows_no_closer_than_their_noise():
    """Morozov's rule: the misfit at the rows is the noise; the spline is nearer the clean field than
    the rows are; without noise it interpolates."""
    rng = np.random.default_rng(3)
    xy = rng.uniform([0.0, 0.0], [12.0, 6.0], (800, 2))
    clean = lambda p: 0.1 + 0.4 * np.exp(-((p[:, 1] - 2.0) / 1.2) ** 2 / 2) / (1 + np.exp((p[:, 0] - 4.0) / 0.8))
    grid = rng.uniform([0.5, 0.5], [11.5, 5.5], (2000, 2))
    for sigma in (0.0, 0.004):
        rows = clean(xy) + rng.normal(0.0, sigma, len(xy))
        spline = smoothing_spline(xy, rows, sigma, np.array([12.0, 6.0]))
        misfit = np.sqrt(np.mean((spline(xy[:, 0], xy[:, 1]) - rows) ** 2))
        error = np.sqrt(np.mean((spline(grid[:, 0], grid[:, 1]) - clean(grid)) ** 2))
        if sigma == 0.0:
            assert misfit < 1e-9 and error < 2e-3
        else:
            assert abs(misfit - sigma) < 1e-3 * sigma and error < sigma


def test_a_twin_started_from_the_observed_initial_rows_is_the_data():
    """The observed start (diagnosis.twin.initial = observed): the solver's state at t0 sampled at
    scattered rows, smoothed back onto the twin's grid, gives the solver's solution again; too few
    rows give None (the fitted state is used)."""
    sc, sol = _solve()
    scn = Scenario(sc.name, sc.domain, sc.v_max, sc.v0, sc.boundaries, truth=sc.truth)
    rng = np.random.default_rng(2)
    xy = np.c_[rng.uniform(0, 12, 1500), rng.uniform(0, 6, 1500)]
    initial = np.c_[np.zeros(len(xy)), xy, sol.sample(np.zeros(len(xy)), xy[:, 0], xy[:, 1])]
    quiet = {"rho": 0.0, "vx": 0.0, "vy": 0.0}
    start, rows, row_noise = observed_state(initial, sc.domain)
    assert observed_state(initial[:20], sc.domain) is None
    assert len(rows) == 1500 and max(row_noise.values()) < 2e-3  # exact rows: what a quadratic cannot follow
    pts = np.c_[rng.uniform(0, 2, 500), rng.uniform(0.5, 11.5, 500), rng.uniform(0.5, 5.5, 500)]
    ds, _ = twin_dataset(scn, start, sc.truth, [], pts, pts[:0], quiet, cell=12 / 96, snapshot_dt=0.02)
    ref = sol.sample(pts[:, 0], pts[:, 1], pts[:, 2])
    assert np.sqrt(np.mean((ds.observations[:, 3:] - ref) ** 2)) < 5e-3


def test_the_twin_is_observed_at_t0_where_the_data_were_with_their_noise():
    """With the observed start the twin's initial rows are the data's positions (not its own cells),
    noisy as the data's initial rows are (their scatter, measured by a 2-D local quadratic)."""
    sc, sol = _solve()
    scn = Scenario(sc.name, sc.domain, sc.v_max, sc.v0, sc.boundaries, truth=sc.truth)
    rng = np.random.default_rng(4)
    xy = np.c_[rng.uniform(0, 12, 1200), rng.uniform(0, 6, 1200)]
    clean = sol.sample(np.zeros(len(xy)), xy[:, 0], xy[:, 1])
    sig = np.array([0.01, 0.03, 0.02])
    initial = np.c_[np.zeros(len(xy)), xy, clean + rng.normal(0.0, 1.0, clean.shape) * sig]
    start, rows, row_noise = observed_state(initial, sc.domain)
    for k, s in zip(("rho", "vx", "vy"), sig):
        assert abs(row_noise[k] - s) / s < 0.2, row_noise
    pts = np.c_[rng.uniform(0, 2, 300), rng.uniform(0.5, 11.5, 300), rng.uniform(0.5, 5.5, 300)]
    quiet = {"rho": 0.0, "vx": 0.0, "vy": 0.0}
    (ds,), _ = twin_datasets(scn, start, sc.truth, [], pts, pts[:0], quiet, 12 / 96, 0.02, [0], None, rows, row_noise)
    assert ds.initial.shape == (1200, 6) and np.array_equal(ds.initial[:, 1:3], xy) and (ds.initial[:, 0] == 0).all()
    spread = (ds.initial[:, 3:] - clean).std(axis=0)
    assert np.all(np.abs(spread - sig) < 0.25 * sig), spread  # noise as the rows', about the smoothed state
    (exact,), _ = twin_datasets(scn, start, sc.truth, [], pts, pts[:0], quiet, 12 / 96, 0.02, [0])
    assert len(exact.initial) == 96 * 48  # without rows: the twin's own cells, noise-free
    smoothed = np.stack(start(exact.initial[:, 1], exact.initial[:, 2]), 1)
    smoothed[:, 0] = np.clip(smoothed[:, 0], 1e-3, 0.99)  # the twin's own clip of rho at t0
    assert np.abs(exact.initial[:, 3:] - smoothed).max() < 1e-12


def test_the_bias_twin_is_the_augmented_model_fitted_as_the_refit_was():
    """The bias correction's twin is simulated with the augmented model (its effect included) at
    the refit's values from the refit's state at t0, fitted with the refit's config, warm start and
    budget; what that fit moves the values by is subtracted from them."""
    from types import SimpleNamespace

    from crowd_pinn.diagnosis.pipeline import Fitted, fit_bias_twin
    from crowd_pinn.training.build import RunData

    values = {"alpha": 1.6, "c": 1.2, "mu": 0.4}
    sc, viscous = _solve(["viscosity"], {"mu": values["mu"]})
    _, inviscid = _solve()
    state_t0 = lambda rows: viscous.sample(rows[:, 0], rows[:, 1], rows[:, 2])
    refit = SimpleNamespace(predict=state_t0, values=lambda: dict(values))
    augmented = Fitted(refit, CrowdModel(sc.v_max, sc.v0, ["viscosity"]), None, {})
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(0, 2, 800), rng.uniform(0.5, 11.5, 800), rng.uniform(0.5, 5.5, 800)]
    data = RunData(SimpleNamespace(scenario=sc), pts, pts[:0], None, "hall", [])
    moved = {"alpha": 1.61, "c": 1.19, "mu": 0.43}  # what the fit of the twin ends at
    calls = []
    config = {"identify": {"effects": [], "init": {"alpha": 1.0, "c": 1.0}}}

    class Fits:  # the diagnosis's ChildFits, recording what it is asked to fit
        c = config

        def __call__(self, name, twin_data, config, warm=None, budget=None):
            calls.append((name, twin_data, config, warm, budget))
            return SimpleNamespace(values=lambda: dict(moved)), None

    dg = {"twin": {"cell": 12 / 96, "snapshot_dt": 0.02}}
    out = fit_bias_twin(Fits(), data, augmented, {"rho": 0.0, "vx": 0.0, "vy": 0.0}, dg, 0)
    (name, twin_data, cb, warm, budget), = calls
    assert (name, warm, budget) == ("bias_twin", refit, None)
    assert cb["identify"]["effects"] == ["viscosity"] and cb["identify"]["init"] == values
    assert config["identify"]["effects"] == []  # the diagnosis's own config is left as it was
    obs = twin_data.train[:, 3:]
    miss = lambda sol: np.sqrt(np.mean((obs - sol.sample(pts[:, 0], pts[:, 1], pts[:, 2])) ** 2))
    assert miss(viscous) < 5e-3 < miss(inviscid), (miss(viscous), miss(inviscid))
    assert twin_data.dataset.scenario.truth == values
    for k in values:
        assert out["bias"][k] == pytest.approx(moved[k] - values[k])
        assert out["corrected"][k] == pytest.approx(2 * values[k] - moved[k])
    assert out["applied"] and out["why"] == "applied"
    moved["mu"] = 0.9  # the twin's fit moves mu by more than its value: the bias is not constant there
    wild = fit_bias_twin(Fits(), data, augmented, {"rho": 0.0, "vx": 0.0, "vy": 0.0}, dg, 0)
    assert not wild["applied"] and wild["corrected"] == values and "mu would be -0.1" in wild["why"]
    assert wild["bias"]["mu"] == pytest.approx(0.5)


def test_region_finds_a_box():
    rng = np.random.default_rng(0)
    X = rng.uniform([0, 0, 0], [10, 5, 2], (5000, 3))
    e = 3 + 50 * ((X[:, 0] > 6) & (X[:, 0] < 8) & (X[:, 1] > 1) & (X[:, 1] < 2)).astype(float)
    r = A.region(X, e)
    assert 6 <= r["x"][0] < r["x"][1] <= 8 and 1 <= r["y"][0] < r["y"][1] <= 2


def test_a_residual_no_candidate_explains_is_called_outside_the_library_with_its_region():
    from crowd_pinn.diagnosis.pipeline import verdict

    region = {"x": [6.71, 17.12], "y": [3.4, 6.6], "t": [0.0, 2.7], "share": 0.5}
    nothing = verdict([], 1.0, False, 0.3, region)
    assert "outside the library" in nothing and "x 6.7–17.1 m, y 3.4–6.6 m, t 0.0–2.7 s" in nothing
    partly = verdict(["pressure"], 0.6, False, 0.3, region)
    assert "outside the library" in partly and "x 6.7–17.1 m" in partly
    assert "outside" not in verdict(["pressure"], 0.05, False, 0.3, region)
    assert "nothing to explain" in verdict([], 0.0, True, 0.3, region)


def test_the_diagnosis_fit_settings_apply_to_the_optimizer_they_name_only():
    from crowd_pinn.diagnosis.fits import fit_config

    fit = {"optimizer": "natgrad", "settings": {"rows": 512}, "base": 200, "twin": 100, "augmented": None}
    c = {"trainer": {"iterations": 15000, "log_every": 100},
         "optimizer": {"name": "natgrad", "iterations": 1000, "log_every": 10, "rows": 1024},
         "diagnosis": {"fit": fit}}
    cb, n, every = fit_config(c, "base")
    assert (n, every) == (200, 10) and cb["optimizer"]["rows"] == 512 and c["optimizer"]["rows"] == 1024
    assert fit_config(c, "twin")[1] == 100
    assert fit_config(c, "augmented")[1:] == (1000, 10)  # no count for this fit: the optimizer's own
    adam = {**c, "optimizer": {"name": "adam"}}  # 200 natgrad steps are not 200 Adam steps
    ca, n, every = fit_config(adam, "base")
    assert (n, every) == (15000, 100) and ca["optimizer"] == {"name": "adam"}
    assert fit_config({**c, "diagnosis": {"fit": None}}, "base")[1:] == (1000, 10)
    with pytest.raises(ConfigError, match="diagnosis.fit.base"):
        fit_config({**c, "diagnosis": {"fit": {**fit, "base": 0}}}, "base")


BAD_INPUTS = [
    ("diagnosis.candidates=[pressure,telepathy]", "diagnosis.candidates: unknown effect 'telepathy'; valid names:"),
    ("diagnosis.candidates=[pressure,speed_memory]",
     "diagnosis.candidates: speed_memory reads the start state of a simulation, which a PINN fit has not"),
    ("diagnosis.selector.name=lasso", "unknown diagnosis.selector 'lasso'; valid names: score, stepwise"),
    ("data=dataset", "data=dataset needs data.path"),
    ("diagnosis.fit.augmented=0", "diagnosis.fit.augmented must be a positive integer, got 0"),
    ("diagnosis.refit_seeds=-1", "diagnosis.refit_seeds must be a whole number of base fits from other seeds"),
    ("diagnosis.refit_max_unexplained=1.5", "diagnosis.refit_max_unexplained must be a share between 0 and 1"),
    ("diagnosis.fit.bias_twin=0", "diagnosis.fit.bias_twin must be a positive integer, got 0"),
    ("diagnosis.bias_correction=maybe", "diagnosis.bias_correction must be true or false, got 'maybe'"),
    ("diagnosis.workers=0", "diagnosis.workers must be a whole number of processes running fits at once"),
    ("diagnosis.selector.false_alarm=1.5", "diagnosis.selector.false_alarm must be a probability between 0 and 1"),
    ("diagnosis.twins=0", "diagnosis.twins must be a whole number of null twins (1 or more"),
    ("diagnosis.twins=1", "diagnosis.twins = 1: the score selector needs at least 2 null twins"),
    ("+diagnosis.detection.inject.telepathy=1", "diagnosis.detection.inject.telepathy: 'telepathy' is not one of "
                                               "diagnosis.candidates"),
    ("diagnosis.detection.inject.viscosity=-0.1", "diagnosis.detection.inject.viscosity must be a positive magnitude "
                                                 "of mu"),
    ("diagnosis.selector.per_round=0", "diagnosis.selector.per_round must be a whole number of effects (1 or more)"),
    ("diagnosis.detection.power=2", "diagnosis.detection.power must be a probability between 0 and 1"),
    ("diagnosis.twin.initial=measured", "diagnosis.twin.initial must be one of observed, fitted (the twins' state at t0)"),
]


@pytest.mark.parametrize("override,message", BAD_INPUTS)
def test_the_diagnosis_checks_its_inputs_before_it_fits(override, message):
    """prepare() checks the candidates, the selector, each fit's budget, the refit's rules and the
    data source, and raises one of crowd_pinn's errors with the sentence the command prints."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from crowd_pinn.core.errors import CrowdPinnError
    from crowd_pinn.diagnosis.pipeline import prepare

    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        small = [] if override.startswith("data=") else SMALL_DATA  # data=dataset has no grid to shrink
        composed = compose("diagnose", overrides=[override, *small])
    with pytest.raises(CrowdPinnError) as caught:
        prepare(OmegaConf.to_container(composed, resolve=True))
    assert message in str(caught.value)


@pytest.mark.parametrize("override,message", [BAD_INPUTS[2], BAD_INPUTS[5]])
def test_diagnose_rejects_bad_input_before_any_run_opens(tmp_path, override, message):
    """One sentence, exit code 2, and no MLflow run at all (not even a FAILED one): the inputs are
    checked and the data loaded before the parent run is created. (Every bad input of BAD_INPUTS
    goes through prepare(), the test above; these two reach the command through the data source
    and through the diagnosis's own checks.)"""
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    r = run_cli(["crowd-pinn-diagnose", override, f"hydra.run.dir={tmp_path}/o", f"tracking.uri={uri}"], tmp_path,
                tmp_path / "cache")
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "o").exists()  # refused before Hydra made the run folder (commands.config_problem)
    if (tmp_path / "mlflow.db").exists():
        db = sqlite3.connect(f"{tmp_path}/mlflow.db")
        tables = {row[0] for row in db.execute("select name from sqlite_master where type='table'")}
        assert "runs" not in tables or db.execute("select count(*) from runs").fetchone()[0] == 0


# ------------------------------------------------------------------ the refit as a test
def held_out_rows(seed: int, n: int = 400):
    """(rng, true (rho, vx, vy), held-out rows (t, x, y, rho, vx, vy), per-field spread, predictor):
    predictor(sigma) is the truth plus noise of sigma spreads, a fit of that quality."""
    rng = np.random.default_rng(seed)
    truth = np.column_stack([rng.uniform(0.1, 0.8, n), rng.normal(1.0, 0.2, n), rng.normal(0.0, 0.1, n)])
    heldout = np.column_stack([rng.uniform(size=(n, 3)), truth])
    scale = truth.std(axis=0)
    return rng, truth, heldout, scale, lambda sigma: truth + rng.normal(0, sigma, (n, 3)) * scale


def test_the_refit_is_kept_only_when_it_predicts_the_held_out_better_with_plausible_values():
    from crowd_pinn.diagnosis.refit_verdict import heldout_gain, judge_refit

    rng, truth, heldout, scale, fit = held_out_rows(3)
    n = len(truth)
    close, far = fit(0.05), fit(0.3)
    # the paired gain, by hand
    e_far, e_close = (((far - truth) / scale) ** 2).sum(1), (((close - truth) / scale) ** 2).sum(1)
    gain, se, mse_base, mse_after = heldout_gain(far, close, truth)
    assert gain == pytest.approx((e_far - e_close).mean()) and mse_after == pytest.approx(e_close.mean())
    assert se == pytest.approx((e_far - e_close).std(ddof=1) / np.sqrt(n))
    assert judge_refit(["pressure"], {"kappa": 0.3}, far, close, heldout).kept  # better, plausible
    worse = judge_refit(["pressure"], {"kappa": 0.3}, close, far, heldout)
    assert not worse.kept and "does not predict the held-out observations better" in worse.why
    twin = close + rng.normal(0, 1e-3, (n, 3)) * scale  # as good as the base: inside the noise band
    assert not judge_refit(["pressure"], {"kappa": 0.3}, close, twin, heldout).kept
    wild = judge_refit(["density_relaxation"], {"eta": 13.7}, far, close, heldout)  # better but implausible
    assert not wild.kept and "eta = 13.7 lies outside its plausible range [0.01, 3]" in wild.why


def test_the_refit_must_also_win_beyond_the_seed_spread_of_the_base_fit():
    from crowd_pinn.diagnosis.refit_verdict import heldout_gain, judge_refit, seed_spread

    _, truth, heldout, scale, fit = held_out_rows(4)
    base = fit(0.3)      # the base fit, at the seed fits' budget
    control = fit(0.2)   # the base model trained on: the error the gain is measured at
    after = fit(0.15)    # better than the control, well beyond its SE
    steady = fit(0.3)    # another seed that lands where the base did
    off = fit(0.25)      # another seed that lands better than the base, by more than the gain
    wild = fit(0.5)      # another seed that lands far worse
    gain, se, mse_control, _ = heldout_gain(control, after, truth)
    assert gain > 2 * se
    # the spread, by hand: the mean move of the scaled held-out MSE between seeds, as a share of the
    # base fit's MSE, applied at the control's
    mse = lambda p: (((p - truth) / scale) ** 2).sum(1).mean()
    moves = [abs(mse(p) - mse(base)) for p in (steady, off)]
    spread, mses, mse_reference = seed_spread(base, [steady, off], truth, mse_control)
    assert spread == pytest.approx(np.mean(moves) * mse_control / mse(base))
    assert mses == pytest.approx([mse(steady), mse(off)]) and mse_reference == pytest.approx(mse(base))
    assert seed_spread(base, [steady, off], truth)[0] == pytest.approx(np.mean(moves))  # no level: unscaled
    assert seed_spread(base, [], truth) == (None, [], None)
    # one seed whose move exceeds the gain at the base fit's budget, but not at the control's
    assert abs(mse(off) - mse(base)) > gain > abs(mse(off) - mse(base)) * mse_control / mse(base)
    kept = judge_refit(["pressure"], {"kappa": 0.3}, control, after, heldout, pred_seeds=[off], pred_reference=base)
    assert kept.kept and kept.seed_spread < gain and "seed spread" in kept.why
    assert kept.record()["heldout_mse_reference"] == pytest.approx(mse(base))
    rejected = judge_refit(["pressure"], {"kappa": 0.3}, control, after, heldout, pred_seeds=[steady, wild],
                          pred_reference=base)
    assert not rejected.kept and rejected.seed_spread > gain and "within the seed spread" in rejected.why
    assert rejected.record()["heldout_mse_seeds"] == pytest.approx([mse(steady), mse(wild)])


def test_a_refit_that_predicts_better_but_leaves_the_residual_is_rejected():
    """Better held-out predictions do not suffice: a refit whose own residual keeps more of the
    base residual's excess than diagnosis.refit_max_unexplained absorbed something, it did not
    describe it; at the limit or without a share the test is the held-out one alone."""
    from crowd_pinn.diagnosis.refit_verdict import judge_refit

    _, truth, heldout, scale, fit = held_out_rows(5)
    base, after = fit(0.3), fit(0.05)
    absorbed = judge_refit(["density_relaxation"], {"eta": 1.04}, base, after, heldout, unexplained=1.0,
                          max_unexplained=0.9)
    assert not absorbed.kept and absorbed.gain > 2 * absorbed.gain_se
    assert "leaves 100 % of the base residual's excess over the noise floor (above 90 %" in absorbed.why
    assert absorbed.record()["unexplained"] == 1.0
    assert judge_refit(["density_relaxation"], {"eta": 1.04}, base, after, heldout, unexplained=0.9,
                      max_unexplained=0.9).kept
    assert judge_refit(["density_relaxation"], {"eta": 1.04}, base, after, heldout, unexplained=0.02).kept
    untested = judge_refit(["density_relaxation"], {"eta": 1.04}, None, None, None, unexplained=0.95, max_unexplained=0.9)
    assert not untested.kept and "no held-out observations" in untested.why and "leaves 95 %" in untested.why
