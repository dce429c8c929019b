"""The loop with the simulation fitter (diagnosis/loop.py, forecast/loop_fitter.py, loop_run.py):
on simulated corridors whose truth is known it adds the effect the truth has and nothing else, and
its refit test's block bootstrap measures the spread of dependent errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli, seed_store
from crowd_pinn.data.dataset import Scenario
from crowd_pinn.diagnosis.loop import Candidate, Fit, Fitter, Validation, close_loop
from crowd_pinn.diagnosis.refit_verdict import block_bootstrap_se, heldout_gain
from crowd_pinn.forecast import GridFields, ModelSpec
from crowd_pinn.forecast.loop_fitter import EXIT_CAPACITY, SimulationFitter, validation_split
from crowd_pinn.model import BoundarySeries, CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid

WIDTH, LENGTH = 1.8, 8.0
CORRIDOR = {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}
FAST = {"horizon": 8, "every": 4, "max_evaluations": 40}
BASE = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34, "kappa": 0.05,
                                                              "exit_capacity": 1.5})


def corridor(model, params, capacity=None, rho_in=0.3, amplitude=0.15, queue=0.0, nx=20, ny=3, duration=8.0,
             slices=33):
    """A simulated measurement: an oscillating inflow at x_min, a free (or ``capacity``-limited)
    exit; ``queue`` adds density in the downstream half of the start state, at equilibrium speed."""
    grid = Grid((0.0, LENGTH), (0.0, WIDTH), nx, ny)
    times = np.linspace(0.0, duration, slices)
    s = (np.arange(ny) + 0.5) * (WIDTH / ny)
    values = np.stack([np.stack([np.full(ny, rho_in + amplitude * np.sin(0.8 * t)), np.full(ny, 0.9), np.zeros(ny)])
                       for t in times])
    series = {"x_min": BoundarySeries(times, s, values)}
    X, _ = grid.centres()
    solver = FiniteVolumeSolver(model, grid, params, {**CORRIDOR, "x_min": "inflow"}, series=series,
                                capacity=None if capacity is None else {"x_max": capacity})
    if queue:
        rho0 = 0.25 + queue / (1 + np.exp(-(X - LENGTH / 2) / 0.5))
        v_start = model.v_max * (1 - np.exp(-params["c"] * (1 - rho0) / rho0))
    else:
        rho0, v_start = 0.2 + 0.1 * np.exp(-(X - 3.0) ** 2), np.full_like(X, 0.8)
    sol = solver.run(rho0, v_start, 0 * X, times)
    sc = Scenario("truth", {"x": [0.0, LENGTH], "y": [0.0, WIDTH], "t": [0.0, duration]}, model.v_max, (1.0, 0.0),
                  dict(CORRIDOR), 1.0)
    return GridFields(times, X[0], grid.centres()[1][:, 0], sol.states, sc, series, "truth")


def loop_on(fields, candidates, block_s=1.0, **kw):
    split = fields.split_index(0.25)
    fitter = SimulationFitter([fields], [split], BASE, FAST, "free", block_s=block_s)
    return close_loop(fitter, candidates, progress=lambda msg: None, **kw)


# ---------------------------------------------------------------- the refit test's spread
def test_the_block_bootstrap_measures_the_spread_of_dependent_errors():
    """Independent points: the ordinary standard error. An AR(1) series (phi = 0.9) in blocks:
    the spread of its mean over 400 independent series, which the naive se underrates ~4x."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=2000)
    naive = d.std(ddof=1) / np.sqrt(len(d))
    assert block_bootstrap_se(d, np.arange(len(d))) == pytest.approx(naive, rel=0.1)
    phi, n = 0.9, 2000

    def ar_series():
        e, x = rng.normal(size=n), np.zeros(n)
        for k in range(1, n):
            x[k] = phi * x[k - 1] + e[k]
        return x

    true_se = np.std([ar_series().mean() for _ in range(400)])
    blocks = np.arange(n) // 40
    estimates = [block_bootstrap_se(ar_series(), blocks, replicates=500) for _ in range(20)]
    naive = np.mean([np.std(x, ddof=1) / np.sqrt(n) for x in (ar_series() for _ in range(20))])
    assert np.mean(estimates) == pytest.approx(true_se, rel=0.3)
    assert naive < 0.4 * true_se  # what the paired-points se would have claimed
    gain, se, _, _ = heldout_gain(np.zeros((n, 3)), np.zeros((n, 3)) + 1e-3, rng.normal(size=(n, 3)), blocks)
    assert np.isfinite(se) and se > 0
    assert block_bootstrap_se(np.ones(5), np.zeros(5)) == np.inf  # one block: no spread can be measured


def test_the_validation_split_leaves_slices_on_both_sides():
    assert validation_split(40, 0.25) == 30
    from crowd_pinn.core.errors import DataError
    with pytest.raises(DataError, match="validation_share"):
        validation_split(6, 0.1)


class ToyFitter(Fitter):
    """A fitter whose fits are given: each effect moves the validation forecast ``pull[effect]`` of
    the way to the observation and lowers the cost by ``fall[effect]``; nothing is simulated."""

    name = "toy"

    def __init__(self, pull: dict, fall: dict, n=400, seed=0):
        rng = np.random.default_rng(seed)
        self.observed = rng.normal(size=(n, 3))
        self.offset = 1.0 + 0.1 * rng.normal(size=(n, 3))  # the base forecast's error
        self.pull, self.fall = pull, fall

    def fit(self, effects, warm=None):
        cost = 1.0 - sum(self.fall[e] for e in effects)
        return Fit(tuple(effects), {f"s_{e}": 0.5 for e in effects}, cost)

    def rank(self, fit, candidates):
        return sorted([Candidate(c, self.fall[c], f"s_{c}") for c in candidates], key=lambda c: -c.share)

    def validate(self, fit):
        left = np.prod([1.0 - self.pull[e] for e in fit.effects]) if fit.effects else 1.0
        blocks = np.arange(len(self.observed)) // 20
        return Validation(self.observed + left * self.offset, self.observed, blocks)

    def residual(self, fit):
        return {"fields": {"rho": 1.0, "vx": 0.0, "vy": 0.0}, "x": [0.0], "along_x": [1.0]}

    def ranges(self, effect):
        return {f"s_{effect}": (0.0, 1.0)}


def test_the_loop_keeps_what_helps_and_nothing_that_changes_nothing():
    """A toy fitter: 'strong' halves the validation error, 'tiny' removes 0.1 % of it, with
    errors that change deterministically (the paired test alone would pass it by many standard
    errors); the loop keeps strong, rejects tiny by min_gain, and stops."""
    fitter = ToyFitter({"strong": 0.3, "tiny": 0.0005}, {"strong": 0.2, "tiny": 0.01})
    result = close_loop(fitter, ["strong", "tiny"], refits=2, max_effects=2, progress=lambda m: None, min_gain=0.02)
    assert result.record()["kept"] == ["strong"]
    tiny = [s for s in result.steps if s.effect == "tiny"]
    assert tiny and all(not s.kept and "min_gain" in s.verdict.why for s in tiny)
    assert tiny[0].verdict.gain > 2 * tiny[0].verdict.gain_se  # the paired test alone would have kept it
    lenient = close_loop(fitter, ["strong", "tiny"], refits=2, max_effects=2, progress=lambda m: None)
    assert lenient.record()["kept"] == ["strong", "tiny"]


def test_of_two_trials_that_pass_the_round_keeps_the_one_that_forecasts_the_validation_data_better():
    """'fits' lowers the calibration cost most (0.3) but moves the validation forecast only 20 %
    of the way; 'forecasts' lowers the cost less (0.1) and moves it 40 %: both pass, and the loop
    keeps 'forecasts', saying why the other was not taken."""
    fitter = ToyFitter({"fits": 0.2, "forecasts": 0.4}, {"fits": 0.3, "forecasts": 0.1})
    result = close_loop(fitter, ["fits", "forecasts"], refits=2, max_effects=1, progress=lambda m: None)
    assert result.record()["kept"] == ["forecasts"]
    fits = next(s for s in result.steps if s.effect == "fits")
    assert not fits.kept and "forecast the validation data better" in fits.verdict.why
    assert fits.verdict.gain < next(s for s in result.steps if s.effect == "forecasts").verdict.gain


# ---------------------------------------------------------------- the loop on known truth
def test_the_loop_adds_a_missing_pressure_law_and_nothing_after_it():
    """Truth with a pressure law (kappa 0.8), the base model without it: round 1 keeps the pressure
    law at the true kappa, beyond the block-bootstrap spread of its validation gain; round 2 keeps
    nothing more."""
    fields = corridor(CrowdModel(1.34, effects=["pressure"]), {"alpha": 1.5, "c": 0.8, "kappa": 0.8})
    result = loop_on(fields, ["pressure", "viscosity", "linear_drag"])
    record = result.record()
    assert record["kept"] == ["pressure"]
    assert result.final.parameters["kappa"] == pytest.approx(0.8, rel=0.01)
    first = next(s for s in result.steps if s.effect == "pressure")
    assert first.round == 1 and first.kept and first.verdict.gain > 2 * first.verdict.gain_se
    assert all(not s.kept for s in result.steps if s.round > 1)
    assert record["unexplained_share"] < 1e-3 and json.dumps(record)


def test_the_loop_finds_a_density_dependent_relaxation():
    """Truth whose relaxation rate grows with density, alpha (1 + eta rho) with eta 1.5: the score
    test puts density_relaxation first and the loop adds it at the true eta (validated on 1.5 s:
    blocks of one slice, noise-free truth)."""
    fields = corridor(CrowdModel(1.34, effects=["density_relaxation"]), {"alpha": 1.0, "c": 0.8, "eta": 1.5},
                      amplitude=0.2)
    result = loop_on(fields, ["density_relaxation", "pressure", "linear_drag"], block_s=0.25, max_effects=1)
    assert result.record()["kept"] == ["density_relaxation"]
    assert result.final.parameters["eta"] == pytest.approx(1.5, rel=0.05)
    assert result.final.parameters["alpha"] == pytest.approx(1.0, rel=0.05)


def test_the_loop_adds_nothing_to_a_complete_model():
    fields = corridor(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    result = loop_on(fields, ["pressure", "viscosity", EXIT_CAPACITY])
    assert result.record()["kept"] == [] and result.final is result.base
    assert result.base.parameters["alpha"] == pytest.approx(1.5, rel=1e-3)
    assert all(not s.kept for s in result.steps)


def test_the_loop_finds_a_capacity_limited_exit():
    """Truth whose exit passes at most 0.33 per metre and second, a queue in front of it: the
    capacity has no score where it does not bind, so the loop refits it (from the measured outflow)
    and keeps it within 10 %; the pressure law it also tries is rejected."""
    fields = corridor(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8}, capacity=0.33, rho_in=0.35, amplitude=0.1,
                      queue=0.2, duration=12.0, slices=49)
    result = loop_on(fields, ["pressure", EXIT_CAPACITY], block_s=0.5, max_effects=1)
    assert result.record()["kept"] == [EXIT_CAPACITY]
    assert result.final.parameters[EXIT_CAPACITY] == pytest.approx(0.33, rel=0.1)
    step = next(s for s in result.steps if s.effect == EXIT_CAPACITY)
    assert step.share is None and step.kept
    assert all(not s.kept for s in result.steps if s.effect == "pressure")


def test_the_capacity_starts_at_the_exit_flow_and_empty_slices_do_not_count():
    """The capacity's start: the 90th percentile over the fitting slices of the width-averaged
    specific flow rho v rho_max in the exit column, counted by hand; slices where nobody was at
    the exit (an empty box, all NaN) are left out without a warning."""
    import warnings
    fields = corridor(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    fields.values[:4, :, :, -1] = np.nan  # nobody at the exit in the first four slices
    fields.scenario.rho_max = 3.0  # persons/m^2 at rho = 1: flows inside the capacity's plausible range
    split = fields.split_index(0.25)
    fitter = SimulationFitter([fields], [split], BASE, FAST, "free")
    end = fitter.fit_ends[0]
    by_hand = [3.0 * np.mean(fields.values[k, 0, :, -1] * fields.values[k, 1, :, -1]) for k in range(4, end)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        start = fitter.exit_flow()
    assert 0.3 < np.percentile(by_hand, 90) < 3.0  # not clipped into the range
    assert start == pytest.approx(np.percentile(by_hand, 90), rel=1e-12)


# ---------------------------------------------------------------- the command on measured fields
SMALL = ["data=hermes_corridor", "data.run=uo-180-180-070-frames-800-831.txt", "data.frames=[800,831]",
         "data.frame_step=2", "forecast.calibration.horizon=2", "forecast.calibration.every=2",
         "forecast.calibration.max_evaluations=2", "diagnosis.simulation.candidates=[pressure,exit_capacity]",
         "diagnosis.simulation.refits=1", "diagnosis.selector.max_effects=1"]


def test_diagnose_on_measured_fields_runs_the_simulation_loop(tmp_path, store_template):
    from pathlib import Path
    root = f"data.root={Path(__file__).parent / 'data' / 'hermes'}"
    out = tmp_path / "run"
    seed_store(store_template, tmp_path)
    r = run_cli(["crowd-pinn-diagnose", root, *SMALL, f"hydra.run.dir={out}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-2000:]
    record = json.loads((out / "diagnosis.json").read_text())
    assert record["fitter"] == "simulation" and record["loop"]["base"]["effects"] == []
    assert {s["effect"] for s in record["loop"]["steps"]} <= {"pressure", "exit_capacity"}
    assert record["before_after"]["before"]["model"] == "fundamental_diagram"
    names = [row["name"] for row in record["forecast"]["rows"]]
    assert names[:3] == ["per_cell_mean", "persistence", "weidmann_lwr"] and "fundamental_diagram" in names
    text = (out / "diagnosis.md").read_text()
    assert "| round | effect |" in text and "| before | fundamental_diagram |" in text
    assert (out / "loop_residual.png").stat().st_size > 0
    from mlflow.tracking import MlflowClient
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    runs = [x for e in client.search_experiments() for x in client.search_runs([e.experiment_id])]
    assert [x.info.status for x in runs] == ["FINISHED"] and runs[0].data.tags["diagnosis.fitter"] == "simulation"
    bad = run_cli(["crowd-pinn-diagnose", root, *SMALL, "diagnosis.simulation.base=nope",
                   f"hydra.run.dir={tmp_path / 'bad'}"], tmp_path, tmp_path / "cache")
    assert bad.returncode == 2 and "diagnosis.simulation.base = 'nope'" in bad.stderr
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
