"""Forward solver: conservation, exact solutions, order of convergence, the refinement check."""
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from crowd_pinn.model import CrowdModel, equilibrium_speed
from crowd_pinn.data.synthetic import generate
from crowd_pinn.cli.entry import config_dir
CONF_DIR = config_dir()
from crowd_pinn.solver import FiniteVolumeSolver, Grid, direction_field, walking_distance

WALLS = dict(x_min="wall", x_max="wall", y_min="wall", y_max="wall")
OPEN_X = dict(x_min="open", x_max="open", y_min="wall", y_max="wall")


def _blob(grid, amp=0.4, bg=0.1):
    X, Y = grid.centres()
    return bg + amp * np.exp(-((X - 5) ** 2 + (Y - 2.5) ** 2) / 2.0)


@pytest.mark.parametrize("obstacles", [None, [((6.0, 7.0), (1.0, 3.0))]])
def test_mass_is_conserved_to_round_off_with_walls(obstacles):
    g = Grid((0, 10), (0, 5), 40, 20)
    s = FiniteVolumeSolver(CrowdModel(1.4, (1.0, 0.0)), g, {"alpha": 2.0, "c": 1.5}, WALLS, obstacles)
    rho = _blob(g)
    sol = s.run(rho, 0.8 * np.ones_like(rho), 0.3 * np.ones_like(rho), np.linspace(0, 4, 5))
    m = sol.mass()
    assert np.max(np.abs(m - m[0])) / m[0] < 1e-12
    assert sol.steps > 20


def _relaxation_error(cfl):
    g = Grid((0, 10), (0, 5), 20, 10)
    s = FiniteVolumeSolver(CrowdModel(1.4, (0.6, 0.8)), g, {"alpha": 2.0, "c": 1.5},
                           dict.fromkeys(OPEN_X, "open"), cfl=cfl)
    rho = np.full((10, 20), 0.4)
    times = np.linspace(0, 2, 5)
    sol = s.run(rho, np.full_like(rho, 0.2), np.full_like(rho, -0.1), times)
    ve = float(equilibrium_speed(torch.tensor(0.4, dtype=torch.float64), 1.5, 1.4))
    assert np.allclose(sol.states[:, 0], 0.4, atol=1e-13)
    ex = 0.6 * ve + (0.2 - 0.6 * ve) * np.exp(-2 * times)
    ey = 0.8 * ve + (-0.1 - 0.8 * ve) * np.exp(-2 * times)
    return max(np.abs(sol.states[:, 1] - ex[:, None, None]).max(), np.abs(sol.states[:, 2] - ey[:, None, None]).max())


def test_mass_balance_with_open_ends_is_exact_up_to_the_boundary_flux():
    g = Grid((0, 10), (0, 5), 40, 20)
    s = FiniteVolumeSolver(CrowdModel(1.4, (1.0, 0.0)), g, {"alpha": 2.0, "c": 1.5}, OPEN_X)
    X, Y = g.centres()
    rho = 0.1 + 0.3 / (1 + np.exp(X - 4))  # dense upstream: mass flows in at x = 0 and out at x = 10
    sol = s.run(rho, 0.5 * np.ones_like(rho), np.zeros_like(rho), np.linspace(0, 3, 4))
    m = sol.mass()
    assert abs(m[-1] - m[0]) > 0.1  # the open ends do exchange mass
    assert np.allclose(m + sol.outflow, m[0], rtol=0, atol=1e-12 * m[0])


def test_uniform_state_relaxes_as_the_exact_ode_with_third_order_in_time():
    """rho uniform, v(0) = u0: rho stays, v(t) = v_e v0 + (u0 - v_e v0) exp(-alpha t)."""
    e1, e2 = _relaxation_error(0.4), _relaxation_error(0.2)
    assert e1 < 5e-5
    assert 2.7 < np.log2(e1 / e2) < 3.3, (e1, e2)


def _advection_error(n, limiter):
    """alpha = 0, v = (u, 0) constant: rho is transported exactly, rho(x, t) = rho0(x - u t)."""
    g = Grid((0, 10), (0, 1), n, 2)
    s = FiniteVolumeSolver(CrowdModel(1.4, (1.0, 0.0)), g, {"alpha": 0.0, "c": 1.5}, OPEN_X, limiter=limiter)
    X, _ = g.centres()
    f = lambda x: 0.2 + 0.3 * np.exp(-((x - 3.0) ** 2) / 0.8)
    u = 1.0
    sol = s.run(f(X), np.full_like(X, u), np.zeros_like(X), np.array([0.0, 2.0]))
    return np.sqrt(np.mean((sol.states[-1, 0] - f(X - u * 2.0)) ** 2))


@pytest.mark.parametrize("limiter,order", [("none", 1.9), ("vanleer", 1.65), ("minmod", 1.5)])
def test_second_order_convergence_on_the_well_posed_transport_case(limiter, order):
    """Unlimited MUSCL is second order; limiters clip smooth extrema and lose a little in L2."""
    e = [_advection_error(n, limiter) for n in (50, 100, 200, 400)]
    orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
    assert e[-1] < 2e-3
    assert orders[-1] > order, (e, orders)


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_refinement_check_passes_on_the_reference_and_flags_the_compressive_case():
    base = dict(name="t", domain={"x": [0.0, 20.0], "y": [0.0, 10.0], "t": [0.0, 4.0]}, v_max=1.4, v0=[1.0, 0.0],
                boundaries=OPEN_X, truth={"alpha": 2.0, "c": 1.5}, grid=[100, 50], n_observations=10,
                n_heldout=10, n_initial=10, refinement_tol=2e-3)
    # compressive: a dense crowd (max 0.72) ahead of a sparse one
    bad = dict(base, initial={"background": 0.1, "blobs": [{"amplitude": 0.62, "x": 8.0, "y": 5.0, "sigma": 1.5}],
                              "velocity_fraction": 1.0})
    ds = generate(bad)
    ref = ds.scenario.extra["refinement"]
    assert not ref["passed"] and max(ref["rho"], ref["vx"]) > 2e-3
    assert any("refinement check" in n for n in ds.notes)
    # the shipped reference scenario, at its own resolution (200 x 100 against 400 x 200)
    good = OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR) / "data" / "synthetic.yaml"))
    good.update(n_observations=10, n_heldout=10, n_initial=10)
    ds = generate({k: v for k, v in good.items() if k not in ("kind", "cache_dir", "heldout_fraction")})
    ref = ds.scenario.extra["refinement"]
    assert ref["passed"] and ref["grids"] == [[200, 100], [400, 200]], ref
    lo, hi = ds.scenario.extra["provenance"]["rho_range"]
    assert 0 < lo and hi < 1


def test_solver_reports_density_leaving_the_unit_interval():
    g = Grid((0, 10), (0, 5), 40, 20)
    s = FiniteVolumeSolver(CrowdModel(1.4, (1.0, 0.0)), g, {"alpha": 2.0, "c": 1.5}, WALLS)
    rho = _blob(g, amp=0.8)
    with pytest.warns(UserWarning, match=r"density left \[0, 1\]"):
        sol = s.run(rho, np.ones_like(rho), np.zeros_like(rho), np.linspace(0, 8, 3))
    assert sol.rho_max > 1 and sol.warnings


def test_walking_distance_is_euclidean_in_free_space_and_goes_around_obstacles():
    g = Grid((0, 20), (0, 10), 80, 40)
    exit_ = [((19.7, 20.0), (4.5, 5.5))]
    d = walking_distance(g, exit_)
    X, Y = g.centres()
    row = np.abs(Y - 5) < 0.4  # rows facing the exit: the distance is the straight line
    assert np.allclose(d[row], 19.875 - X[row], rtol=1e-12)
    euclid = np.hypot(19.875 - X, Y - 5.0)  # elsewhere the 8-connected graph overestimates by < 8.3 %
    assert np.all(d >= euclid - 0.5) and np.all(d <= 1.083 * euclid + 0.5)
    obst = [((9.0, 11.0), (2.0, 8.0))]
    d2 = walking_distance(g, exit_, obst)
    j, i = 20, 20  # (5.1, 5.1): straight ahead is blocked
    assert d2[j, i] > d[j, i] + 1.0
    ux, uy = direction_field(g, exit_, obst)
    assert np.allclose(np.hypot(ux, uy)[~g.solid_mask(obst) & (X < 19)], 1.0, atol=1e-9)
    assert ux[20, 5] > 0.5  # far upstream, towards the exit
    assert abs(uy[20, 34]) > 0.3  # just in front of the obstacle: turns aside


def test_whole_lines_of_faces_are_found_and_a_partial_line_is_not():
    """full_lines: the lines a mask fills from end to end (a strip separator's faces), or None
    when some True entry lies outside such lines (then the solver takes the general path)."""
    import torch

    from crowd_pinn.solver.finite_volume import full_lines

    mask = torch.zeros(5, 4, dtype=torch.bool)
    mask[1], mask[3] = True, True
    assert full_lines(mask, 0).tolist() == [1, 3]
    assert full_lines(mask.T.contiguous(), 1).tolist() == [1, 3]
    assert full_lines(torch.zeros(5, 4, dtype=torch.bool), 0).tolist() == []
    mask[4, 2] = True
    assert full_lines(mask, 0) is None


@pytest.mark.parametrize("mode", ["no pressure", "pressure", "first order"])
@pytest.mark.parametrize("axis", [0, 1])
def test_the_wall_flux_is_the_rusanov_flux_of_the_mirror_pair_to_the_last_bit(mode, axis):
    """wall_flux (closed form) against _face_flux of a state and its mirror image (the normal
    velocity negated), the wall on either side: the same numbers, and the same tangents when
    the parameters carry derivatives."""
    from crowd_pinn.solver.tangents import seeded

    grid = Grid((0.0, 2.0), (0.0, 1.0), 5, 3)
    model = CrowdModel(1.34, (1.0, 0.0), ["pressure"] if mode == "pressure" else [])
    params = {"alpha": 1.3, "c": 0.7, **({"kappa": 0.2} if mode == "pressure" else {})}
    g = torch.Generator().manual_seed(axis)
    W = torch.stack([0.05 + 0.9 * torch.rand(3, 5, generator=g, dtype=torch.float64),
                     torch.randn(3, 5, generator=g, dtype=torch.float64), torch.randn(3, 5, generator=g, dtype=torch.float64)])
    flip = torch.ones(3, 1, 1, dtype=torch.float64)
    flip[1 + axis] = -1.0
    for p in (params, seeded(params, list(params))):
        solver = FiniteVolumeSolver(model, grid, p, OPEN_X, first_order=mode == "first order")
        for solid_left in (True, False):
            general = solver._face_flux(W * flip, W, axis) if solid_left else solver._face_flux(W, W * flip, axis)
            closed = solver.wall_flux(W, axis, solid_left=solid_left)
            if isinstance(general, torch.Tensor):
                assert torch.equal(closed, general)
            else:
                assert torch.equal(closed.primal, general.primal)
                assert torch.allclose(closed.tangent, general.tangent, rtol=1e-14, atol=1e-15)


def test_a_step_size_that_divides_the_snapshot_interval_gives_the_derivative_of_the_smooth_side():
    """At alpha = 10 the relaxation bound makes the step 0.01 s, which divides a 0.25 s snapshot
    interval: the last step of each interval is then a tie between the stable step and the time
    left. The derivative in alpha must be that of the side where the last step is the remainder
    (the snapshot's time fixed), against central differences taken just below the tie; taking the
    stable step there gave the snapshot time a derivative and the calibration gradient the wrong sign."""
    from crowd_pinn.solver.tangents import seeded

    grid = Grid((0.0, 8.0), (0.0, 1.8), 10, 3)
    X, Y = grid.centres()
    rho0 = 0.3 + 0.2 * np.exp(-(X - 3) ** 2)
    model = CrowdModel(1.34, (1.0, 0.0))
    times = [0.0, 0.25, 0.5]

    def run(alpha):
        p = alpha if isinstance(alpha, dict) else {"alpha": alpha, "c": 0.6}
        return FiniteVolumeSolver(model, grid, p, OPEN_X).run(rho0, 0.5 + 0 * X, 0 * X, times)

    tie = run(seeded({"alpha": 10.0, "c": 0.6}, ["alpha"]))
    assert tie.steps == 50  # 0.25 / (0.25 * 0.4 / 10) steps per interval: the bound binds and divides it
    h = 1e-6
    below = (run(10.0 * (1 - 2 * h)).states - run(10.0 * (1 - 4 * h)).states) / (2 * 10.0 * h)  # d/d alpha at 10 (1 - 3h)
    scale = np.abs(below).max()
    assert scale > 1e-3 and np.abs(tie.tangents[0] - below).max() <= 1e-5 * scale
