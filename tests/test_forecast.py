"""Forecasts by simulation (crowd_pinn/forecast), the kernel-flux converter (data/kernel.py) and the
solver's first-order and capacity modes, each against an independent evaluation."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import run_cli, seed_store
from crowd_pinn.core.errors import DataError
from crowd_pinn.data.dataset import Dataset, Scenario
from crowd_pinn.data.kernel import fwhm_to_sigma, kernel_fields
from crowd_pinn.forecast import GridFields, ModelSpec, Window, forecast_boundaries, rmse, simulate_windows
from crowd_pinn.forecast.calibrate import calibrate
from crowd_pinn.forecast.study import run_table
from crowd_pinn.model import BoundarySeries, CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid

WIDTH, LENGTH = 1.8, 8.0
CORRIDOR = {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}


# ---------------------------------------------------------------- kernel fields
def walkers(n=40, fps=16.0, frames=400, seed=0):
    """Pedestrians entering at x = -6 at random times, walking +x at their own speed with a lateral
    sway, staying inside the corridor 0 < y < WIDTH: per frame (frame, px, py, vx, vy) with the
    exact derivative of the position."""
    rng = np.random.default_rng(seed)
    t_in = rng.uniform(0, frames / fps * 0.6, n)
    speed = rng.uniform(0.6, 1.4, n)
    lane = rng.uniform(0.3, WIDTH - 0.3, n)
    amp, omega = rng.uniform(0.0, 0.15, n), rng.uniform(2.0, 5.0, n)
    out = []
    for f in range(frames):
        t = f / fps
        on = t >= t_in
        px = -6.0 + speed[on] * (t - t_in[on])
        py = lane[on] + amp[on] * np.sin(omega[on] * (t - t_in[on]))
        vx, vy = speed[on], amp[on] * omega[on] * np.cos(omega[on] * (t - t_in[on]))
        keep = px < 6.0  # tracked from x = -6 to x = 6 (the box is [-4, 4])
        out.append((f, px[keep], py[keep], vx[keep], vy[keep]))
    return out, t_in, speed


def corridor_fields(frames, slice_frames=2):
    x = -4 + (np.arange(40) + 0.5) * 0.2
    y = (np.arange(9) + 0.5) * 0.2
    walls = [(1, 0.0), (1, WIDTH)]
    return kernel_fields(frames, 16.0, slice_frames, x, y, ((-4.0, 4.0), (0.0, WIDTH)), fwhm_to_sigma(1.0), walls,
                         ("x_min", "x_max"), min_density=0.0)


def test_kernel_fields_satisfy_the_continuity_equation():
    """rho_t + div q = 0 of the trajectories, by central differences on the converted grid: the
    residual is small against each of its terms (a product of separately smoothed fields is not)."""
    frames, _, _ = walkers()
    kf = corridor_fields(frames)
    rho, qx, qy = kf.density, np.nan_to_num(kf.density * kf.vx), np.nan_to_num(kf.density * kf.vy)
    dt, h = kf.times[1] - kf.times[0], 0.2
    rho_t = (rho[2:, 1:-1, 1:-1] - rho[:-2, 1:-1, 1:-1]) / (2 * dt)
    div = (qx[1:-1, 1:-1, 2:] - qx[1:-1, 1:-1, :-2]) / (2 * h) + (qy[1:-1, 2:, 1:-1] - qy[1:-1, :-2, 1:-1]) / (2 * h)
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))
    assert rms(rho_t + div) < 0.08 * rms(rho_t) and rms(rho_t) > 0.05
    # the same density with a velocity smoothed without the density weighting breaks it
    smooth_vx = np.nan_to_num(np.nanmean(kf.vx, axis=(1, 2), keepdims=True)) * np.ones_like(kf.vx)
    div_bad = (rho * smooth_vx)[1:-1, 1:-1, 2:] - (rho * smooth_vx)[1:-1, 1:-1, :-2]
    assert rms(rho_t + div_bad / (2 * h) + div - (qx[1:-1, 1:-1, 2:] - qx[1:-1, 1:-1, :-2]) / (2 * h)) > 3 * rms(rho_t + div)


def test_kernel_flux_counts_the_pedestrians_crossing_a_line():
    """The flux through x = 0 (kernel q_x integrated over the width and over time, walls mirrored)
    equals the number of pedestrians who crossed it, counted from the trajectories."""
    frames, t_in, speed = walkers(frames=480)
    kf = corridor_fields(frames, slice_frames=1)
    col = np.argmin(np.abs(kf.x - 0.1))  # the cells either side of x = 0 are at -0.1 and 0.1
    flux = np.nan_to_num(kf.density * kf.vx)  # no one near: no flux
    q = 0.5 * flux[:, :, col] + 0.5 * flux[:, :, col - 1]
    through = float(np.sum(q) * 0.2 * (kf.times[1] - kf.times[0]))
    t_end = 479 / 16.0
    crossed = int(np.sum(-6.0 + speed * (t_end - t_in) > 0.0))
    assert crossed > 10 and abs(through - crossed) < 0.05 * crossed + 0.5


def test_mirrored_walls_carry_no_flux_and_keep_the_head_count():
    frames, _, _ = walkers()
    x = np.linspace(-3, 3, 61)
    y = np.linspace(0, WIDTH, 37)
    kf = kernel_fields(frames[100:102], 16.0, 1, x, y, ((-3, 3), (0, WIDTH)), fwhm_to_sigma(1.0), [(1, 0.0), (1, WIDTH)])
    qy = np.nan_to_num(kf.density * kf.vy)[0]
    assert np.abs(qy[[0, -1]]).max() < 1e-3 * np.abs(qy).max()  # on the wall lines (images of images: e^-9)
    _, px, py, _, _ = frames[100]
    inside = np.sum((px > -2) & (px < 2))
    mass = kf.density[0][:, (x > -2) & (x < 2)].sum() * (x[1] - x[0]) * (y[1] - y[0])
    assert abs(mass - inside) < 0.15 * inside + 1.0


# ---------------------------------------------------------------- solver modes
def pulse_solver(first_order=True, capacity=None, nx=200):
    grid = Grid((0.0, 20.0), (0.0, 1.0), nx, 2)
    solver = FiniteVolumeSolver(CrowdModel(1.34), grid, {"alpha": 1.0, "c": 0.354},
                                {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"},
                                first_order=first_order, capacity=capacity)
    return solver, grid


def test_first_order_pulse_travels_at_the_lwr_characteristic_speed():
    """A small bump on rho0 = 0.3 moves at q'(rho0) = v_e + rho v_e' (evaluated independently
    by autograd), and mass is conserved to round-off with the outflow."""
    solver, grid = pulse_solver()
    X, _ = grid.centres()
    rho0 = 0.3 + 0.01 * np.exp(-((X - 5.0) / 0.8) ** 2)
    sol = solver.run(rho0, 0 * X, 0 * X, [0.0, 6.0])
    r = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)
    q = r * 1.34 * (1 - torch.exp(-0.354 * (1 - r) / r))
    (speed,) = torch.autograd.grad(q, r)
    bump = sol.states[-1, 0, 0] - 0.3  # (uniform across the width)
    centre = float(np.sum(X[0] * bump) / np.sum(bump))
    assert centre == pytest.approx(5.0 + 6.0 * float(speed), abs=0.1)
    assert np.allclose(sol.states[-1, 1, 0], 1.34 * (1 - np.exp(-0.354 * (1 - sol.states[-1, 0, 0]) / sol.states[-1, 0, 0])))
    assert sol.mass()[0] - sol.mass()[-1] == pytest.approx(sol.outflow[-1], abs=1e-10)


def test_exit_capacity_caps_the_outflow():
    """A dense block draining through x_max passes at most the capacity per unit width; without
    the cap it passes more."""
    rates = {}
    for cap in (None, 0.05):
        solver, grid = pulse_solver(capacity=None if cap is None else {"x_max": cap}, nx=100)
        X, _ = grid.centres()
        sol = solver.run(np.where(X > 12, 0.4, 0.0), 0 * X, 0 * X, np.linspace(0.0, 4.0, 9))
        rates[cap] = np.diff(sol.outflow) / np.diff(sol.times)  # per metre of width (width 1 m)
        assert sol.mass()[0] - sol.mass()[-1] == pytest.approx(sol.outflow[-1], abs=1e-10)
    assert rates[0.05].max() <= 0.05 + 1e-9 and rates[0.05][-1] == pytest.approx(0.05, rel=1e-6)
    assert rates[None].max() > 0.1


def test_only_a_model_that_frees_the_exit_capacity_caps_the_exit():
    """forecast.start holds an exit_capacity value for every model: it caps the exit only where
    the model calibrates it (a start value alone once capped every model of the ladder)."""
    start = {"alpha": 2.0, "c": 0.354, "v_max": 1.34, "exit_capacity": 1.5}
    free = ModelSpec("fd", False, (), ("alpha", "c", "v_max"), start).build({}, (1.0, 0.0), 7.0)
    capped = ModelSpec("cap", False, (), ("alpha", "c", "exit_capacity"), start).build({"exit_capacity": 1.4}, (1.0, 0.0), 7.0)
    assert free[2] is None
    assert capped[2] == {"x_max": pytest.approx(1.4 / 7.0)}


# ---------------------------------------------------------------- forecasts on known truth
def inflow(times, ny, rho_of_t):
    s = (np.arange(ny) + 0.5) * (WIDTH / ny)
    values = np.stack([np.stack([np.full(ny, rho_of_t(t)), np.full(ny, 0.9), np.zeros(ny)]) for t in times])
    return BoundarySeries(times, s, values)


def truth_fields(model, params, nx=20, ny=3, duration=8.0, slices=33, amplitude=0.15, bump_at=3.0, lateral=0.0):
    """A simulated 'measurement' on a grid: inflow series at x_min (on the slice times), free
    outflow, and the fields the forecast reads (``amplitude`` of the inflow's oscillation and
    the start bump's place make other runs of the same corridor; ``lateral`` tilts the bump
    across the corridor)."""
    grid = Grid((0.0, LENGTH), (0.0, WIDTH), nx, ny)
    times = np.linspace(0.0, duration, slices)
    series = {"x_min": inflow(times, ny, lambda t: 0.3 + amplitude * np.sin(0.8 * t))}
    kinds = {**CORRIDOR, "x_min": "inflow"}
    X, Y = grid.centres()
    solver = FiniteVolumeSolver(model, grid, params, kinds, series=series)
    bump = 0.1 * np.exp(-(X - bump_at) ** 2) * (1.0 + lateral * np.cos(np.pi * Y / WIDTH))
    sol = solver.run(0.2 + bump, np.full_like(X, 0.8), 0 * X, times)
    xc, yc = X[0], grid.centres()[1][:, 0]
    sc = Scenario("truth", {"x": [0.0, LENGTH], "y": [0.0, WIDTH], "t": [0.0, duration]}, model.v_max, (1.0, 0.0),
                  dict(CORRIDOR), 1.0)
    return GridFields(times, xc, yc, sol.states, sc, series, "truth"), sol


def test_forecast_from_the_true_model_reproduces_the_heldout_truth():
    model, params = CrowdModel(1.34), {"alpha": 1.5, "c": 0.8}
    fields, _ = truth_fields(model, params)
    split = fields.split_index(0.25)
    assert forecast_boundaries(fields, "free") == {**CORRIDOR, "x_min": "inflow"}
    window = Window(0, split - 1, len(fields.times) - split)
    forecast = simulate_windows([fields], [window], model, params, exit="free")[0]
    assert np.max(np.abs(forecast - fields.values[split - 1:])) < 1e-9
    scores = rmse(forecast[1:], fields.values[split:], fields.interior())
    assert max(scores.values()) < 1e-9


def test_stacked_windows_reproduce_separate_runs():
    """Windows stacked along y (one wall row between strips, a shared time step that lands on the
    same snapshot times) give each window's separate forecast to round-off, with a pressure law
    (gradients near the separators) too."""
    for effects, params in (((), {"alpha": 1.5, "c": 0.8}), (("pressure",), {"alpha": 1.5, "c": 0.8, "kappa": 0.8})):
        model = CrowdModel(1.34, effects=list(effects))
        fields, _ = truth_fields(model, params)
        windows = [Window(0, s, 8) for s in (0, 4, 8, 16)]
        stacked = simulate_windows([fields], windows, model, params, exit="free")
        for w, forecast in zip(windows, stacked):
            assert np.abs(forecast - fields.values[w.start:w.start + 9]).max() < 1e-9


def test_a_model_missing_an_effect_loses_to_the_right_one():
    """Truth with a pressure law; calibrated on the first three quarters, the model without it
    forecasts the held-out quarter worse than the model with it, in the same table."""
    truth_model = CrowdModel(1.34, effects=["pressure"])
    fields, _ = truth_fields(truth_model, {"alpha": 1.5, "c": 0.8, "kappa": 0.8})
    split = fields.split_index(0.25)
    start = {"alpha": 1.0, "c": 0.5, "v_max": 1.34, "kappa": 0.05}
    specs = [ModelSpec("without_pressure", False, (), ("alpha", "c"), start),
             ModelSpec("with_pressure", False, ("pressure",), ("alpha", "c", "kappa"), start)]
    rows, chosen = run_table(fields, split, specs, "free", {"horizon": 8, "every": 4, "max_evaluations": 10}, 0.05,
                             progress=lambda msg: None)
    by = {r.name: r for r in rows}
    assert set(by) >= {"persistence", "per_cell_mean", "weidmann_lwr", "without_pressure", "with_pressure"}
    assert by["with_pressure"].scores["rho"] < 0.5 * by["without_pressure"].scores["rho"]
    assert chosen == "with_pressure"
    assert by["with_pressure"].calibration.theta["kappa"] == pytest.approx(0.8, rel=0.1)


def test_parameters_calibrated_on_other_runs_transfer_to_a_run_never_seen():
    """Leave-one-run-out on known truth: calibrated jointly on two runs of the corridor (shared
    parameters, their windows stacked in one simulation), the model forecasts a third run from its
    own start and boundary data as well as its own truth allows, and recovers the parameters."""
    truth_model, truth = CrowdModel(1.34, effects=["pressure"]), {"alpha": 1.5, "c": 0.8, "kappa": 0.8}
    runs = [truth_fields(truth_model, truth, amplitude=a, bump_at=b)[0] for a, b in ((0.1, 2.0), (0.2, 5.0))]
    target, _ = truth_fields(truth_model, truth, amplitude=0.15, bump_at=3.5)
    ends = [r.split_index(0.25) for r in runs]
    split = target.split_index(0.25)
    spec = ModelSpec("with_pressure", False, ("pressure",), ("alpha", "c", "kappa"),
                     {"alpha": 1.0, "c": 0.5, "v_max": 1.34, "kappa": 0.3})
    rows, _ = run_table(target, split, [spec], "free", {"horizon": 8, "every": 8, "max_evaluations": 8}, 0.0,
                        progress=lambda msg: None, runs=runs, ends=ends)
    by = {r.name: r for r in rows}
    theta = by["with_pressure"].calibration.theta
    assert theta["alpha"] == pytest.approx(1.5, rel=0.05) and theta["kappa"] == pytest.approx(0.8, rel=0.05)
    assert by["with_pressure"].scores["rho"] < 0.1 * min(by[n].scores["rho"] for n in ("persistence", "per_cell_mean"))


# ---------------------------------------------------------------- exact parameter derivatives
def derivative_cases():
    """(name, first_order, effects, free): every model of the forecast ladder (conf/forecast_settings/default.yaml),
    Weidmann's LWR with its diagram free, and every library effect with its own parameters."""
    from omegaconf import OmegaConf

    from crowd_pinn.cli.entry import config_dir
    from crowd_pinn.model import EFFECTS, get_effect

    ladder = OmegaConf.to_container(OmegaConf.load(Path(config_dir()) / "forecast_settings" / "default.yaml").models)
    cases = [(name, bool(m.get("first_order")), tuple(m.get("effects") or ()), tuple(m["free"])) for name, m in ladder.items()]
    cases.append(("lwr", True, (), ("c", "v_max", "rho_jam")))
    for name in EFFECTS.names():
        effect = get_effect(name)
        cases.append((f"effect:{name}", False, (name,), ("alpha", "c", *[k for k in effect.parameters if k not in effect.constants])))
    return cases


# parameter values away from the truth (a nonzero residual) and from round numbers: at alpha = 1.2
# the relaxation bound 0.1/alpha puts exactly three steps in a 0.25 s slice, and a central
# difference there straddles the change from three steps to four (a kink of the step count)
AWAY = {"alpha": 1.37, "c": 0.63, "v_max": 1.31, "rho_jam": 0.93, "kappa": 0.21, "exit_capacity": 0.25,
        "wall_drop": 0.22, "wall_width": 0.41, "beta": 0.37, "mu": 0.012, "eta": 0.31, "ell": 0.23, "drag": 0.3,
        "memory": 0.43}


@pytest.mark.parametrize("case", derivative_cases(), ids=lambda c: c[0])
def test_the_exact_jacobian_of_the_calibration_residual_matches_central_differences(case):
    """dr/d log(theta) from the forward-mode pass through the solver, against central differences
    of the residual itself (adaptive steps, boundary series, capacity, start state), column by
    column to 1e-6 of the column's largest entry. The scheme is piecewise smooth (limiter, Rusanov
    speed, the step count): a difference straddling a kink is off by O(1) there, and a kink lies
    within a step h with probability O(h), so the column passes at the better of h = 1e-5 and 1e-6
    (round-off stays near 1e-16 / h). The exit capacity binds (outflow 0.27 > 0.25), and the start
    bump varies across the corridor, so every parameter moves the residual."""
    from crowd_pinn.forecast.calibrate import field_scales, residual_jacobian, residuals, shooting_windows

    name, first_order, effects, free = case
    fields, _ = truth_fields(CrowdModel(1.34, effects=["pressure"]), {"alpha": 1.5, "c": 0.8, "kappa": 0.3},
                             nx=16, duration=6.0, slices=25, lateral=0.8)
    fields.values[:, :, 1, 3:5] = np.nan  # unobserved cells: a window starts them at v_max v0
    split = fields.split_index(0.25)
    windows = shooting_windows([fields], [split], 6, 9)
    scales = field_scales([fields], [split])
    spec = ModelSpec(name, first_order, effects, free, dict(AWAY))
    theta = {k: AWAY[k] for k in free}
    r, J = residual_jacobian([fields], windows, spec, theta, scales, "free")
    assert np.array_equal(r, residuals([fields], windows, spec, theta, scales, "free"))
    for j, k in enumerate(free):
        errors = []
        for h in (1e-5, 1e-6):
            up = residuals([fields], windows, spec, {**theta, k: theta[k] * np.exp(h)}, scales, "free")
            down = residuals([fields], windows, spec, {**theta, k: theta[k] * np.exp(-h)}, scales, "free")
            central = (up - down) / (2 * h)
            assert np.abs(central).max() > 1e-3, f"{k} does not move the residual of {name}"
            errors.append(np.abs(J[:, j] - central).max() / np.abs(central).max())
            if errors[-1] < 1e-6:
                break
        assert min(errors) < 1e-6, f"{name}: d r / d log {k} differs from central differences by {errors}"


# ---------------------------------------------------------------- bad input
def test_scattered_observations_are_refused_in_one_sentence():
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(0, 5, 200), rng.uniform(0, 8, 200), rng.uniform(0, 1.8, 200),
                             rng.uniform(0, 1, (200, 3))])
    sc = Scenario("s", {"x": [0, 8], "y": [0, 1.8], "t": [0, 5]}, 1.34, (1.0, 0.0), dict(CORRIDOR), 1.0)
    with pytest.raises(DataError, match="not evenly spaced; a forecast needs fields on a grid"):
        GridFields.of(Dataset(sc, table), "obs.csv")


def test_an_open_side_without_a_series_is_refused():
    fields, _ = truth_fields(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    with pytest.raises(DataError, match="side x_max is open but has no measured series"):
        forecast_boundaries(fields, "measured")


# ---------------------------------------------------------------- the command
SLICE_DIR = Path(__file__).parent / "data" / "hermes"
SMALL = ["data=hermes_corridor", f"data.root={SLICE_DIR}", "data.run=uo-180-180-070-frames-800-831.txt",
         "data.frames=[800,831]", "data.frame_step=2", "forecast.calibration.horizon=2", "forecast.calibration.every=2",
         "forecast.calibration.max_evaluations=1", "forecast.bootstrap=2"]


def run_states(tmp_path):
    from mlflow.tracking import MlflowClient
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    return [r.info.status for e in client.search_experiments() for r in client.search_runs([e.experiment_id])]


def test_forecast_command_writes_the_table_figures_and_one_run(tmp_path, store_template):
    out = tmp_path / "run"
    seed_store(store_template, tmp_path)
    r = run_cli(["crowd-pinn-forecast", *SMALL, f"hydra.run.dir={out}", "forecast.trace.enabled=true",
                 "forecast.trace.candidates=[pressure,linear_drag]", "forecast.trace.refits=1"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-2000:]
    record = json.loads((out / "forecast.json").read_text())
    trace = record["trace"]  # the chosen model's residual traced to the two candidates, the best one refitted
    assert trace["model"] == record["chosen"] and 1 <= len(trace["candidates"]) <= 2
    assert {c["effect"] for c in trace["candidates"]} <= {"pressure", "linear_drag"}
    assert sum(trace["residual"]["fields"].values()) == pytest.approx(1.0) and "Trace of" in (out / "forecast.md").read_text()
    names = [row["name"] for row in record["rows"]]
    assert names[:3] == ["per_cell_mean", "persistence", "weidmann_lwr"] and "pressure" in names
    assert all(np.isfinite(row["rmse_rho"]) for row in record["rows"]) and record["chosen"] in names
    assert set(record["intervals"]) == set(next(r for r in record["rows"] if r["name"] == record["chosen"])["parameters"])
    assert (out / "forecast_maps.png").stat().st_size > 0 and (out / "forecast_error.png").stat().st_size > 0
    assert "| weidmann_lwr | published |" in (out / "forecast.md").read_text()
    assert run_states(tmp_path) == ["FINISHED"]


def test_forecast_command_refuses_a_data_set_without_its_boundary_series(tmp_path):
    ds_dir = tmp_path / "ds"
    r = run_cli(["crowd-pinn-convert", *SMALL[:5], f"+out={ds_dir}", f"hydra.run.dir={tmp_path / 'c'}"], tmp_path,
                tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-2000:]
    (ds_dir / "boundary_x_max.csv").unlink()
    r = run_cli(["crowd-pinn-forecast", "data=dataset", f"data.path={ds_dir}", f"hydra.run.dir={tmp_path / 'f'}"],
                tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "side x_max is open but has no measured series" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "RUNNING" not in run_states(tmp_path)


def test_an_unknown_jacobian_is_refused_in_one_sentence():
    from crowd_pinn.core.errors import ConfigError
    from crowd_pinn.forecast.calibrate import check_jacobian

    check_jacobian("exact"), check_jacobian("2-point")
    with pytest.raises(ConfigError, match=r"^forecast.calibration.jacobian = 'exactt' is not one of exact, 2-point$"):
        check_jacobian("exactt")


def test_the_held_out_part_of_a_run_never_moves_its_calibration():
    """The calibration reads the slices before the split only: the held-out fields replaced by
    noise, and the boundary series after the split changed, leave the calibrated values and the
    cost the same to the last bit."""
    import copy

    fields, _ = truth_fields(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    split = fields.split_index(0.25)
    spec = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34})
    changed = copy.deepcopy(fields)
    rng = np.random.default_rng(0)
    changed.values[split:] = rng.uniform(0.0, 1.0, changed.values[split:].shape)
    series = changed.series["x_min"]
    later = series.times > fields.times[split - 1]
    assert later.any() and split < len(fields.times)
    series.values[later] = rng.uniform(0.1, 0.9, series.values[later].shape)
    settings = {"horizon": 8, "every": 4, "max_evaluations": 6, "exit": "free"}
    a, b = calibrate([fields], [split], spec, **settings), calibrate([changed], [split], spec, **settings)
    assert a.theta == b.theta and a.cost == b.cost and a.theta != {"alpha": 1.0, "c": 0.5}


def test_a_fit_says_whether_it_converged_and_the_table_shows_it():
    """On exact data the fit with room to finish stops on a tolerance, recovers the truth and has
    a small projected gradient; the same fit cut at 3 evaluations is reported NOT converged, by the
    evaluation budget, in the calibration, its record and the command's table."""
    from crowd_pinn.forecast.report import fit_phrase, markdown_table

    fields, _ = truth_fields(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    split = fields.split_index(0.25)
    spec = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34})
    settings = {"horizon": 8, "every": 4, "exit": "free"}
    done = calibrate([fields], [split], spec, max_evaluations=60, **settings)
    cut = calibrate([fields], [split], spec, max_evaluations=3, **settings)
    assert done.converged and done.stop != "the evaluation budget ran out" and done.evaluations < 60
    assert done.theta["alpha"] == pytest.approx(1.5, rel=1e-3) and done.theta["c"] == pytest.approx(0.8, rel=1e-3)
    assert not cut.converged and cut.stop == "the evaluation budget ran out" and cut.optimality > done.optimality
    assert done.convergence().startswith("converged: ") and cut.convergence().startswith("NOT converged: ")
    rows, chosen = run_table(fields, split, [spec], "free", {**{k: settings[k] for k in ("horizon", "every")},
                             "max_evaluations": 3}, 0.05, progress=lambda msg: None)
    from crowd_pinn.forecast.report import forecast_record
    record = forecast_record(fields, split, rows, chosen, {"exit": "free"})
    row = next(r for r in record["rows"] if r["name"] == "bellomo_dogbe")
    assert row["converged"] is False and fit_phrase(row).startswith("NOT converged: the evaluation budget ran out")
    assert "| NOT converged: the evaluation budget ran out" in markdown_table(record)
    old = {k: v for k, v in row.items() if k not in ("converged", "stop", "optimality")}
    assert fit_phrase(old).endswith("convergence not recorded")


def test_a_window_drawn_three_times_counts_three_times_for_one_simulation():
    """The bootstrap's weights: a draw's windows simulated once each, weighted by how often they
    were drawn, give the cost, gradient and J^T J of the draw's windows repeated, and the same
    fit to round-off, in the same number of passes."""
    from crowd_pinn.forecast.calibrate import field_scales, residual_jacobian, shooting_windows

    fields, _ = truth_fields(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    split = fields.split_index(0.25)
    spec = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34})
    windows = shooting_windows([fields], [split], 8, 4)
    assert len(windows) >= 3
    repeated = [windows[0], windows[2], windows[2], windows[1], windows[2]]
    once, counts = windows[:3], [1, 1, 3]
    scales = field_scales([fields], [split])
    r1, J1 = residual_jacobian([fields], repeated, spec, {"alpha": 1.2, "c": 0.6}, scales, "free")
    r3, J3 = residual_jacobian([fields], once, spec, {"alpha": 1.2, "c": 0.6}, scales, "free", counts)
    assert len(r3) == len(r1) * 3 // 5
    assert r3 @ r3 == pytest.approx(r1 @ r1, rel=1e-12)
    np.testing.assert_allclose(J3.T @ r3, J1.T @ r1, rtol=1e-10)
    np.testing.assert_allclose(J3.T @ J3, J1.T @ J1, rtol=1e-10)
    settings = {"horizon": 8, "every": 4, "max_evaluations": 30, "exit": "free"}
    a = calibrate([fields], [split], spec, windows=repeated, **settings)
    b = calibrate([fields], [split], spec, windows=once, weights=counts, **settings)
    assert a.converged and b.evaluations == a.evaluations and b.cost == pytest.approx(a.cost, rel=1e-10)
    for k in ("alpha", "c"):
        assert b.theta[k] == pytest.approx(a.theta[k], rel=1e-8)


@pytest.mark.slow
def test_two_worker_processes_give_the_serial_table():
    """The ladder step's two starts and the bootstrap replicates on two spawned worker processes
    (forecast.workers = 2) end where the serial run ends, value for value."""
    from crowd_pinn.forecast.study import calibrate_twice, chosen_intervals
    from crowd_pinn.forecast.workers import SERIAL, Workers

    fields, _ = truth_fields(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    split = fields.split_index(0.25)
    spec = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34})
    settings = {"horizon": 8, "every": 4, "max_evaluations": 12}
    warm = {"alpha": 2.0, "c": 1.0}
    serial = calibrate_twice([fields], [split], spec, warm, "free", settings, SERIAL)
    with Workers(2) as workers:
        parallel = calibrate_twice([fields], [split], spec, warm, "free", settings, workers)
        rows, chosen = run_table(fields, split, [spec], "free", settings, 0.05, progress=lambda msg: None)
        spans = chosen_intervals(rows, chosen, [fields], [split], 3, settings, "free", workers)
        assert workers.pool is not None  # the fits did run in worker processes
    assert parallel.theta == serial.theta and parallel.cost == serial.cost
    assert spans == chosen_intervals(rows, chosen, [fields], [split], 3, settings, "free", SERIAL)


# ---------------------------------------------------------------- tracing the residual
def test_the_score_test_traces_a_missing_pressure_law_and_finds_nothing_on_a_complete_model():
    """Truth with a pressure law, the base model calibrated without it: of the library's effects
    the pressure law's term is among the two that explain a clear share of the calibration cost
    (anticipation, a similar term, is the other), and refitting those two puts the pressure law
    first, with the true kappa and none of the cost left."""
    from crowd_pinn.forecast.trace import refit_top, residual_split, trace_candidates

    base = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34})
    settings = {"horizon": 8, "every": 4, "exit": "free"}
    fields, _ = truth_fields(CrowdModel(1.34, effects=["pressure"]), {"alpha": 1.5, "c": 0.8, "kappa": 0.8})
    split = fields.split_index(0.25)
    cal = calibrate([fields], [split], base, max_evaluations=40, **settings)
    traces = trace_candidates([fields], [split], cal, None, **settings)
    scored = {t.effect: t.share for t in traces}
    top = [t.effect for t in traces[:2]]
    assert "pressure" in top and scored["pressure"] > 0.3  # among the two best-scored, with a clear share
    assert all(share < 0.15 for name, share in scored.items() if name not in top)
    ranked = refit_top([fields], [split], cal, traces, 2, {"horizon": 8, "every": 4, "max_evaluations": 40}, "free")
    assert ranked[0].effect == "pressure" and ranked[0].refit_share > 0.999  # the refit removes all of it
    assert ranked[0].refit.theta["kappa"] == pytest.approx(0.8, rel=1e-3)
    assert ranked[0].refit_share >= scored["pressure"]  # the score test promised less than the refit gives
    split_of = residual_split([fields], [split], cal, **settings)
    assert sum(split_of["fields"].values()) == pytest.approx(1.0) and sum(split_of["along_x"]) == pytest.approx(1.0)


def test_a_complete_model_leaves_nothing_to_trace():
    from crowd_pinn.forecast.trace import trace_candidates

    base = ModelSpec("bellomo_dogbe", False, (), ("alpha", "c"), {"alpha": 1.0, "c": 0.5, "v_max": 1.34})
    settings = {"horizon": 8, "every": 4, "exit": "free"}
    fields, _ = truth_fields(CrowdModel(1.34), {"alpha": 1.5, "c": 0.8})
    split = fields.split_index(0.25)
    cal = calibrate([fields], [split], base, max_evaluations=40, **settings)
    assert cal.cost < 1e-10
    traces = trace_candidates([fields], [split], cal, ["pressure", "viscosity", "linear_drag"], **settings)
    assert {t.effect for t in traces} == {"pressure", "viscosity", "linear_drag"}
    assert max(t.share for t in traces) < 0.05


# ---------------------------------------------------------------- the device
@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_a_missing_gpu_is_refused_in_one_sentence_before_any_run(tmp_path):
    r = run_cli(["crowd-pinn-forecast", *SMALL, f"hydra.run.dir={tmp_path / 'f'}", "forecast.device=cuda"], tmp_path,
                tmp_path / "cache")
    assert r.returncode == 2 and "forecast.device=cuda: torch sees no CUDA GPU here" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "mlflow.db").exists()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU")
def test_the_calibration_residual_and_its_jacobian_on_the_gpu_are_the_cpus():
    """The residual and its exact Jacobian computed with the solver on the GPU (torch's
    default-device context, as crowd-pinn-forecast runs it) equal the CPU's to round-off, float64 on both."""
    from crowd_pinn.core.runtime import on_device
    from crowd_pinn.forecast.calibrate import field_scales, residual_jacobian, shooting_windows

    fields, _ = truth_fields(CrowdModel(1.34, (1.0, 0.0), ["pressure"]), {"alpha": 1.5, "c": 0.8, "kappa": 0.1})
    split = fields.split_index(0.25)
    spec = ModelSpec("pressure", False, ("pressure",), ("alpha", "c", "v_max", "kappa"),
                     {"alpha": 1.2, "c": 0.6, "v_max": 1.3, "kappa": 0.08})
    windows = shooting_windows([fields], [split], 8, 4)
    scales = field_scales([fields], [split])
    theta = {k: spec.values[k] for k in spec.free}
    r_cpu, J_cpu = residual_jacobian([fields], windows, spec, theta, scales, "measured")
    with on_device("cuda"):
        r_gpu, J_gpu = residual_jacobian([fields], windows, spec, theta, scales, "measured")
    assert np.allclose(r_gpu, r_cpu, rtol=1e-10, atol=1e-12) and np.allclose(J_gpu, J_cpu, rtol=1e-9, atol=1e-10)
