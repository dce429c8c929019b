"""Boundary kinds: the registry, and the measured-state kind ``inflow`` in the solver, each
against something independent (an exact steady state, the solver's own mass balance, the solution
it must reproduce when fed its own boundary values)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.model import (BOUNDARY_KINDS, BoundaryKind, BoundarySeries, CrowdModel, equilibrium_speed,
                              get_boundary, register_boundary)
from crowd_pinn.solver import FiniteVolumeSolver, Grid

PARAMS = {"alpha": 2.0, "c": 1.5}
V_MAX = 1.4
SIDES = {"x_min": "inflow", "x_max": "open", "y_min": "wall", "y_max": "wall"}


def equilibrium(rho: float) -> float:
    return float(equilibrium_speed(torch.tensor(rho, dtype=torch.float64), PARAMS["c"], V_MAX))


def constant_series(rho: float, grid: Grid, t1: float) -> BoundarySeries:
    _, Y = grid.centres()
    values = np.zeros((2, 3, grid.ny))
    values[:, 0], values[:, 1] = rho, equilibrium(rho)
    return BoundarySeries(np.array([0.0, t1]), Y[:, 0], values)


def test_registry_lists_every_kind_and_refuses_an_unknown_one():
    assert BOUNDARY_KINDS.names() == ["inflow", "open", "wall"]
    assert get_boundary("inflow").needs_series and not get_boundary("open").needs_series
    with pytest.raises(ConfigError, match="unknown boundary kind 'periodic'; valid names: inflow, open, wall"):
        get_boundary("periodic")


def test_a_new_kind_is_one_registry_entry():
    """A kind registered from outside the package is taken by the solver as it stands."""
    def fixed_density_ghost(inward, normal, given=None):  # rho held at 0.5, velocity zero-gradient
        ghost = inward[:, :1].expand_as(inward).clone()
        ghost[0] = 0.5
        return ghost

    kind = BoundaryKind("test_fixed_density", lambda axis, u, du, given=None: u[:, :1] - 0.5, fixed_density_ghost,
                        False)
    register_boundary(kind)
    try:
        grid = Grid((0.0, 4.0), (0.0, 1.0), 16, 2)
        sides = {**SIDES, "x_min": "test_fixed_density"}
        rho0 = np.full((2, 16), 0.5)
        v0 = np.full((2, 16), equilibrium(0.5))
        sol = FiniteVolumeSolver(CrowdModel(V_MAX), grid, PARAMS, sides).run(rho0, v0, np.zeros_like(rho0), [0, 1.0])
        assert np.allclose(sol.states[-1, 0], 0.5, atol=1e-12)  # the equilibrium is kept exactly
    finally:
        BOUNDARY_KINDS.unregister("test_fixed_density")


def test_inflow_of_the_interior_state_keeps_a_uniform_equilibrium_exactly():
    grid = Grid((0.0, 6.0), (0.0, 2.0), 24, 4)
    rho = np.full((4, 24), 0.3)
    vx = np.full((4, 24), equilibrium(0.3))
    solver = FiniteVolumeSolver(CrowdModel(V_MAX), grid, PARAMS, SIDES, series={"x_min": constant_series(0.3, grid, 2)})
    sol = solver.run(rho, vx, np.zeros_like(rho), [0, 1.0, 2.0])
    assert np.abs(sol.states[-1] - sol.states[0]).max() < 1e-12


def test_inflow_feeds_mass_at_the_measured_flux():
    """A denser inflow enters; once it fills the first cells, mass grows at rho_in v_in (width)
    less what leaves downstream, and the solver's mass balance closes to round-off."""
    grid = Grid((0.0, 8.0), (0.0, 2.0), 40, 4)
    rho = np.full((4, 40), 0.2)
    vx = np.full((4, 40), equilibrium(0.2))
    solver = FiniteVolumeSolver(CrowdModel(V_MAX), grid, PARAMS, SIDES, series={"x_min": constant_series(0.45, grid, 4)})
    times = np.linspace(0, 3.0, 31)
    sol = solver.run(rho, vx, np.zeros_like(rho), times)
    mass = sol.mass()
    assert np.allclose(mass - mass[0], -sol.outflow, atol=1e-10)  # conservation, with the inflow counted
    inflow_rate = 0.45 * equilibrium(0.45) * 2.0
    outflow_rate = 0.2 * equilibrium(0.2) * 2.0  # the front has not reached the exit by t = 3 s
    late = (mass[-1] - mass[-11]) / (times[-1] - times[-11])
    assert late == pytest.approx(inflow_rate - outflow_rate, rel=0.02)
    assert sol.states[-1, 0, :, :3].mean() == pytest.approx(0.45, abs=0.01)


def test_solver_fed_its_own_boundary_values_reproduces_its_solution():
    """Simulate with an open entrance; then forecast the second half from the state at its start,
    with the entrance fed the first cell column of the first run (a sensor at the entrance): the
    forecast reproduces the first run to the series' time-interpolation error."""
    grid = Grid((0.0, 10.0), (0.0, 2.0), 40, 4)
    X, _ = grid.centres()
    rho = 0.25 + 0.2 * np.exp(-((X - 3.0) / 1.2) ** 2)
    vx = np.array([[equilibrium(r) for r in row] for row in rho]) * 0.7
    model = CrowdModel(V_MAX)
    open_sides = {**SIDES, "x_min": "open"}
    times = np.linspace(0, 4.0, 401)
    truth = FiniteVolumeSolver(model, grid, PARAMS, open_sides).run(rho, vx, np.zeros_like(rho), times)
    half = 200
    _, Y = grid.centres()
    series = BoundarySeries(times[half:], Y[:, 0], truth.states[half:, :, :, 0])
    start = truth.states[half]
    forecast = FiniteVolumeSolver(model, grid, PARAMS, SIDES, series={"x_min": series}).run(
        start[0], start[1], start[2], times[half:])
    err = np.abs(forecast.states - truth.states[half:]).max()
    assert err < 1e-4, err
    # and the forecast is not trivially the initial state: the flow moved
    assert np.abs(truth.states[-1] - truth.states[half]).max() > 1e-2


def test_a_side_without_its_series_is_refused():
    grid = Grid((0.0, 1.0), (0.0, 1.0), 4, 4)
    with pytest.raises(ConfigError, match="boundary 'x_min' is 'inflow', which needs a measured series"):
        FiniteVolumeSolver(CrowdModel(V_MAX), grid, PARAMS, SIDES)


@pytest.mark.parametrize("bad,message", [
    (dict(values=np.full((2, 3, 3), np.nan)), "NaN"),
    (dict(times=np.array([1.0, 0.0])), "strictly increasing"),
    (dict(values=np.zeros((2, 3, 5))), "shape"),
])
def test_bad_series_get_one_sentence(bad, message):
    args = dict(times=np.array([0.0, 1.0]), s=np.array([0.0, 0.5, 1.0]), values=np.zeros((2, 3, 3)))
    with pytest.raises(ConfigError, match=message):
        BoundarySeries(**{**args, **bad})


def test_series_interpolates_linearly_in_time_and_space():
    values = np.zeros((2, 3, 2))
    values[1, 0] = [1.0, 3.0]
    series = BoundarySeries(np.array([0.0, 2.0]), np.array([0.0, 1.0]), values)
    assert series.at(1.0, np.array([0.5]))[0, 0] == pytest.approx(1.0)  # (0 + 2) / 2 at t = 1
    assert series.at(5.0)[0].tolist() == [1.0, 3.0]  # held beyond the last sample
    assert series.at_points(np.array([2.0]), np.array([0.25]))[0, 0] == pytest.approx(1.5)


def test_pinn_inflow_residual_is_the_state_minus_the_measured_one():
    from crowd_pinn.pinn import PinnProblem
    from crowd_pinn.pinn.networks import NETWORKS
    from crowd_pinn.pinn.samplers import BoxSampler

    domain = {"x": (0.0, 4.0), "y": (0.0, 2.0), "t": (0.0, 1.0)}
    values = np.zeros((2, 3, 2))
    values[:, 0] = [[0.2, 0.4], [0.3, 0.5]]  # rho varies along y and over time
    series = BoundarySeries(np.array([0.0, 1.0]), np.array([0.0, 2.0]), values)
    torch.manual_seed(0)
    net = NETWORKS.build({"name": "mlp", "depth": 1, "width": 8}, lo=[0, 0, 0], hi=[4, 2, 1]).double()
    obs = np.column_stack([np.linspace(0, 1, 20), np.linspace(0, 4, 20), np.linspace(0, 2, 20), np.full((20, 3), 0.3)])
    prob = PinnProblem(net, CrowdModel(V_MAX), obs, obs[:5], BoxSampler("uniform", 16, n_boundary=8, seed=0), domain,
                       SIDES, {}, {"alpha": 1.0, "c": 1.0}, dtype=torch.float64, series={"x_min": series})
    X = prob.X_bc["x_min"]
    expected = net(X) - torch.as_tensor(series.at_points(X[:, 2].numpy(), X[:, 1].numpy()))
    blocks = [R for term, R, _, _ in prob.residual_blocks() if term == "bc"]
    assert torch.allclose(blocks[0], expected)  # x_min comes first
    given = prob.given_bc["x_min"][:, 0].numpy()
    assert np.allclose(given, 0.2 + 0.2 * X[:, 1].numpy() / 2 + 0.1 * X[:, 2].numpy())  # bilinear, by hand
    with pytest.raises(ConfigError, match="needs a measured series"):
        PinnProblem(net, CrowdModel(V_MAX), obs, obs[:5], BoxSampler("uniform", 16, n_boundary=8, seed=0), domain,
                    SIDES, {}, {"alpha": 1.0, "c": 1.0}, dtype=torch.float64)


def test_data_set_round_trip_with_a_series_and_its_bad_files(tmp_path):
    from crowd_pinn.core.errors import DataError
    from crowd_pinn.data.dataset import Dataset, Scenario, read_dataset, write_dataset

    sc = Scenario("inflow", {"x": (0.0, 4.0), "y": (0.0, 2.0), "t": (0.0, 1.0)}, V_MAX, (1.0, 0.0), dict(SIDES))
    obs = np.column_stack([np.repeat([0.0, 1.0], 5), np.tile(np.linspace(0, 4, 5), 2), np.full(10, 1.0),
                           np.full((10, 3), 0.3)])
    values = np.random.default_rng(0).uniform(0.1, 0.5, (3, 3, 4))
    series = BoundarySeries(np.array([0.0, 0.5, 1.0]), np.linspace(0.25, 1.75, 4), values)
    write_dataset(tmp_path / "d", Dataset(sc, obs, series={"x_min": series}))
    back = read_dataset(tmp_path / "d").series["x_min"]
    assert np.allclose(back.values, values) and np.allclose(back.times, series.times) and np.allclose(back.s, series.s)
    path = tmp_path / "d" / "boundary_x_min.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1]) + "\n")  # one sample missing: a gap
    with pytest.raises(DataError, match="boundary_x_min.csv: 11 rows for 3 times x 4 positions; the series has gaps"):
        read_dataset(tmp_path / "d")
    path.write_text("\n".join(lines[:-1] + [lines[-1].rsplit(",", 1)[0] + ",nan"]) + "\n")
    with pytest.raises(DataError, match="holds NaN"):
        read_dataset(tmp_path / "d")
    path.unlink()
    with pytest.raises(DataError, match="boundary_x_min.csv: file not found; a side of kind inflow needs"):
        read_dataset(tmp_path / "d")


def test_inside_boxes_is_closed_and_takes_several_boxes():
    from crowd_pinn.model import inside_boxes

    x = np.array([0.0, 1.0, 1.5, 2.0, 3.0, 5.0])
    y = np.array([0.0, 1.0, 1.5, 2.0, 0.5, 0.5])
    boxes = [[[1.0, 2.0], [1.0, 2.0]], [[2.5, 3.5], [0.0, 1.0]]]
    assert inside_boxes(x, y, boxes).tolist() == [False, True, True, True, True, False]
    assert not inside_boxes(x, y, []).any() and not inside_boxes(x, y, None).any()


def test_inflow_on_a_y_side_keeps_a_uniform_equilibrium_exactly():
    """The y sides' ghosts span the x-padded rows (corners included): a series there works too."""
    grid = Grid((0.0, 2.0), (0.0, 6.0), 4, 24)
    rho = np.full((24, 4), 0.3)
    vy = np.full((24, 4), equilibrium(0.3))
    X, _ = grid.centres()
    values = np.zeros((2, 3, 4))
    values[:, 0], values[:, 2] = 0.3, equilibrium(0.3)
    series = BoundarySeries(np.array([0.0, 2.0]), X[0], values)
    sides = {"x_min": "wall", "x_max": "wall", "y_min": "inflow", "y_max": "open"}
    solver = FiniteVolumeSolver(CrowdModel(V_MAX, (0.0, 1.0)), grid, PARAMS, sides, series={"y_min": series})
    sol = solver.run(rho, np.zeros_like(rho), vy, [0, 1.0])
    assert np.abs(sol.states[-1] - sol.states[0]).max() < 1e-12


def test_scattered_interpolation_matches_the_per_time_one():
    rng = np.random.default_rng(3)
    series = BoundarySeries(np.array([0.0, 0.4, 1.0]), np.array([0.0, 0.5, 1.5, 2.0]), rng.uniform(0, 1, (3, 3, 4)))
    t, s = rng.uniform(-0.2, 1.2, 50), rng.uniform(-0.3, 2.3, 50)  # outside the grid too: held at the edges
    expected = np.stack([series.at(ti, np.array([si]))[:, 0] for ti, si in zip(t, s)])
    assert np.allclose(series.at_points(t, s), expected, atol=1e-14)
