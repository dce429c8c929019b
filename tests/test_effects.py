"""The effect library: each term against an independent evaluation of its equation (the issue's
formulas, with finite-difference derivatives), the same term from the solver's grid and from the
PINN's jet, and exact linear solutions for the two effects that change the wave structure."""
import math

import numpy as np
import pytest

from crowd_pinn.core.errors import ConfigError
import torch

from crowd_pinn.model import EFFECTS, CrowdModel
from crowd_pinn.pinn.problem import pde_jet
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid
from helpers import manufactured_field  # the manufactured field (rho, vx, vy)(x, y, t)

torch.set_default_dtype(torch.float64)
V_MAX, ALPHA, C = 1.4, 2.0, 1.5
V0 = (0.8, 0.6)
PARAMS = {"kappa": 0.3, "gamma": 2.0, "beta": 0.7, "mu": 0.2, "eta": 0.8, "ell": 0.9, "drag": 0.4,
          "wall_drop": 0.3, "wall_width": 2.0, "memory": 0.6}
T_START = 0.0  # the state an effect of the start state (speed_memory) reads its departure from
Y_WALLS = 10.0  # the geometry effects see walls at y = 0 and y = 10 (the tests' domain is 20 x 10)


def _walls(x, y):
    """The distance to the walls y = 0 and y = 10, by hand."""
    return torch.minimum(torch.as_tensor(y), Y_WALLS - torch.as_tensor(y))


def _model(names):
    return CrowdModel(V_MAX, V0, list(names), wall_distance=_walls)


def _sides(name):
    """All open, except the y sides of an effect of the geometry (it needs walls to see)."""
    walls = "wall_distance" in EFFECTS[name].needs
    return dict(x_min="open", x_max="open", y_min="wall" if walls else "open", y_max="wall" if walls else "open")


def _ve(r):
    return V_MAX * (1 - np.exp(-C * (1 - r) / r))


def _expected_source(name, x, y, t, h=1e-4):
    """The issue's equation of each effect, with central-difference derivatives (numpy)."""
    def u(xx, yy):
        X = torch.tensor(np.stack([xx, yy, t], 1))
        return manufactured_field(X).numpy()
    U = u(x, y)
    rho, vx, vy = U[:, 0], U[:, 1], U[:, 2]
    gx = (u(x + h, y) - u(x - h, y)) / (2 * h)
    gy = (u(x, y + h) - u(x, y - h)) / (2 * h)
    lap = (u(x + h, y) + u(x - h, y) + u(x, y + h) + u(x, y - h) - 4 * U) / h ** 2
    P = PARAMS
    ve = _ve(rho)
    d0 = np.array(V0)[:, None]
    if name == "pressure":  # -(1/rho) grad(kappa rho^gamma)
        px = (P["kappa"] * u(x + h, y)[:, 0] ** 2 - P["kappa"] * u(x - h, y)[:, 0] ** 2) / (2 * h)
        py = (P["kappa"] * u(x, y + h)[:, 0] ** 2 - P["kappa"] * u(x, y - h)[:, 0] ** 2) / (2 * h)
        return -px / rho, -py / rho
    if name == "gradient_avoidance":
        g = np.stack([gx[:, 0], gy[:, 0]])
        w = d0 - P["beta"] * g / np.sqrt(1 + (g ** 2).sum(0))
        d = w / np.linalg.norm(w, axis=0)
        s = ALPHA * ve * (d - d0)
        return s[0], s[1]
    if name == "viscosity":
        return P["mu"] * lap[:, 1], P["mu"] * lap[:, 2]
    if name == "density_relaxation":
        k = ALPHA * P["eta"] * rho
        return k * (ve * V0[0] - vx), k * (ve * V0[1] - vy)
    if name == "anticipation":
        ahead = rho + P["ell"] * (V0[0] * gx[:, 0] + V0[1] * gy[:, 0])
        k = ALPHA * (_ve(ahead) - ve)
        return k * V0[0], k * V0[1]
    if name == "linear_drag":
        return -P["drag"] * vx, -P["drag"] * vy
    if name == "wall_slowdown":  # target v_e (1 - drop exp(-d / width)) v0, d = min(y, 10 - y)
        k = -ALPHA * P["wall_drop"] * np.exp(-np.minimum(y, Y_WALLS - y) / P["wall_width"]) * ve
        return k * V0[0], k * V0[1]
    if name == "speed_memory":  # alpha memory (v(t0).v0 - v_e(rho(t0))) v0, the start state at T_START
        U0 = manufactured_field(torch.tensor(np.stack([x, y, np.full_like(x, T_START)], 1))).numpy()
        k = ALPHA * P["memory"] * (U0[:, 1] * V0[0] + U0[:, 2] * V0[1] - _ve(U0[:, 0]))
        return k * V0[0], k * V0[1]
    raise AssertionError(f"no independent formula for effect {name}: add one here")


def _params(model):
    p = {"alpha": torch.tensor(ALPHA), "c": torch.tensor(C)}
    for k in model.parameter_names[2:]:
        p[k] = torch.tensor(PARAMS[k])
    return p


def _simulation_only(name):
    return "start_anomaly" in EFFECTS[name].needs


@pytest.mark.parametrize("name", sorted(EFFECTS))
def test_pinn_residual_of_each_effect_matches_its_equation(name):
    model = _model([name])
    if _simulation_only(name):  # the PINN has no start state: refused in one sentence
        X = torch.tensor(np.random.default_rng(1).uniform([1, 1, 0], [19, 9, 3], (5, 3)))
        u, du, lap = pde_jet(manufactured_field, X, model.needs("lap_v"))
        with pytest.raises(ConfigError, match=f"{name} reads the start state.*the PINN cannot fit it"):
            model.residuals(u, du, X[:, 0], X[:, 1], _params(model), lap)
        return
    base = CrowdModel(V_MAX, V0)
    rng = np.random.default_rng(1)
    P = rng.uniform([1, 1, 0], [19, 9, 3], (40, 3))
    X = torch.tensor(P)
    u, du, lap = pde_jet(manufactured_field, X, model.needs("lap_v"))
    f = model.residuals(u, du, X[:, 0], X[:, 1], _params(model), lap)
    f0 = base.residuals(u, du, X[:, 0], X[:, 1], _params(base))
    sx, sy = _expected_source(name, P[:, 0], P[:, 1], P[:, 2])
    # f2 = f2_base - S_k
    assert np.allclose((f0["f2x"] - f["f2x"]).detach().numpy(), sx, atol=2e-6)
    assert np.allclose((f0["f2y"] - f["f2y"]).detach().numpy(), sy, atol=2e-6)
    assert np.abs(sx).max() + np.abs(sy).max() > 1e-3  # the term is not trivially zero here
    assert torch.equal(f["f1"], f0["f1"])  # velocity-equation effects leave the mass equation alone


@pytest.mark.parametrize("name", sorted(EFFECTS))
def test_solver_sees_the_same_term_on_its_grid_second_order(name):
    model = _model([name])
    params = {"alpha": ALPHA, "c": C, **{k: PARAMS[k] for k in model.parameter_names[2:]}}
    errs = []
    for n in (40, 80):
        g = Grid((0, 20), (0, 10), 2 * n, n)
        s = FiniteVolumeSolver(model, g, params, _sides(name))
        X, Y = g.centres()
        start = manufactured_field(torch.tensor(np.stack([X.ravel(), Y.ravel(), np.full(X.size, T_START)], 1)))
        s.remember_start(start.T.reshape(3, *X.shape))
        W = manufactured_field(torch.tensor(np.stack([X.ravel(), Y.ravel(), np.full(X.size, 1.0)], 1))).T.reshape(3, *X.shape)
        sx, sy = model.source(s.fields(W, s.pad(W)), s.params)
        base = CrowdModel(V_MAX, V0).source(CrowdModel(V_MAX, V0).fields(W[0], W[1], W[2], s.X, s.Y, s.params), s.params)
        if EFFECTS[name].pressure is not None:  # in the flux, not a source: compare the law's source
            sx, sy = model.effect_source(name, s.fields(W, s.pad(W)), s.params)
            base = (0 * sx, 0 * sy)
        ex, ey = _expected_source(name, X.ravel(), Y.ravel(), np.full(X.size, 1.0))
        inner = (slice(2, -2), slice(2, -2))
        e = max(np.abs((sx - base[0]).numpy()[inner] - ex.reshape(X.shape)[inner]).max(),
                np.abs((sy - base[1]).numpy()[inner] - ey.reshape(X.shape)[inner]).max())
        errs.append(e)
    assert errs[1] < 1e-3
    if errs[0] > 1e-9:  # terms without derivatives are exact on any grid
        assert errs[0] / errs[1] > 3.5  # second order: halving h divides the error by ~4


def test_pressure_makes_sound_waves_at_the_law_speed():
    """Linear acoustics about rho0 at rest (alpha = 0): a density pulse splits into two pulses
    travelling at a = sqrt(p'(rho0)) = sqrt(kappa gamma rho0)."""
    kappa, rho0 = 0.5, 0.3
    model = CrowdModel(V_MAX, (1.0, 0.0), ["pressure"])
    g = Grid((0, 40), (0, 1), 800, 2)
    s = FiniteVolumeSolver(model, g, {"alpha": 1e-9, "c": C, "kappa": kappa}, dict.fromkeys(
        ("x_min", "x_max", "y_min", "y_max"), "wall"))
    X, _ = g.centres()
    rho = rho0 + 1e-3 * np.exp(-((X - 20) ** 2) / 0.5)
    sol = s.run(rho, np.zeros_like(rho), np.zeros_like(rho), [0.0, 8.0])
    a = math.sqrt(kappa * 2 * rho0)
    prof = sol.states[-1, 0, 0] - rho0
    right = g.x[0] + (np.argmax(np.where(X[0] > 20, prof, -1)) + 0.5) * g.dx
    assert abs((right - 20) / 8.0 - a) / a < 0.02
    assert abs(prof.max() - 0.5e-3) < 0.1e-3  # each half carries half the amplitude


def test_viscosity_decays_a_shear_mode_at_the_exact_rate():
    """vx = A cos(pi y / Ly), vy = 0, alpha = 0: (v . grad) v = 0, so vx_t = mu vx_yy and the mode
    decays as exp(-mu (pi/Ly)^2 t) (walls: zero normal gradient of the tangential velocity)."""
    mu, Ly, A, T = 0.2, 2.0, 0.1, 1.0
    model = CrowdModel(V_MAX, (1.0, 0.0), ["viscosity"])
    errs = []
    for ny in (16, 32):
        g = Grid((0, 1), (0, Ly), 2, ny)
        s = FiniteVolumeSolver(model, g, {"alpha": 1e-9, "c": C, "mu": mu},
                               dict(x_min="open", x_max="open", y_min="wall", y_max="wall"))
        _, Y = g.centres()
        sol = s.run(np.full_like(Y, 0.3), A * np.cos(np.pi * Y / Ly), np.zeros_like(Y), [0.0, T])
        exact = A * np.cos(np.pi * Y / Ly) * math.exp(-mu * (math.pi / Ly) ** 2 * T)
        errs.append(np.abs(sol.states[-1, 1] - exact).max() / A)
    assert errs[1] < 2e-3 and errs[0] / errs[1] > 3.0


@pytest.mark.parametrize("memory", [1.0, 0.4])
def test_speed_memory_relaxes_to_the_diagram_plus_the_kept_share_of_the_start_departure(memory):
    """A uniform crowd walking along v0 = (1, 0) (no gradients: the ODE v_t = alpha (v_e + m A - v),
    A = v(0) - v_e): v(t) = v_e + m A + (1 - m) A exp(-alpha t) exactly. With m = 1 the start speed
    stays put, the diagram notwithstanding; a start speed across v0 is not kept (it relaxes to 0
    as exp(-alpha t)); the density stays uniform."""
    rho0, v_start, v_across, alpha, T = 0.3, 0.5, 0.2, 2.0, 1.5
    model = CrowdModel(V_MAX, (1.0, 0.0), ["speed_memory"])
    g = Grid((0, 4), (0, 1), 8, 2)
    s = FiniteVolumeSolver(model, g, {"alpha": alpha, "c": C, "memory": memory},
                           dict.fromkeys(("x_min", "x_max", "y_min", "y_max"), "open"), cfl=0.1)
    shape = (g.ny, g.nx)  # cfl 0.1: steps of 0.0125 s, RK3's error (alpha dt)^4 / 24 per step is below 1e-7
    times = [0.0, 0.5, 1.0, T]
    sol = s.run(np.full(shape, rho0), np.full(shape, v_start), np.full(shape, v_across), times)
    ve = _ve(rho0)
    A = v_start - ve
    exact = ve + memory * A + (1 - memory) * A * np.exp(-alpha * np.array(times))
    np.testing.assert_allclose(sol.states[:, 1].reshape(len(times), -1), np.repeat(exact[:, None], g.nx * g.ny, 1),
                               rtol=0, atol=2e-6)
    across = v_across * np.exp(-alpha * np.array(times))
    np.testing.assert_allclose(sol.states[:, 2].reshape(len(times), -1), np.repeat(across[:, None], g.nx * g.ny, 1),
                               rtol=0, atol=2e-6)
    np.testing.assert_allclose(sol.states[:, 0], rho0, rtol=0, atol=1e-12)


def test_a_pinn_fit_refuses_an_effect_of_the_start_state_before_it_builds_anything():
    from types import SimpleNamespace

    from crowd_pinn.training import declared_model
    scenario = SimpleNamespace(v_max=V_MAX, v0=V0, domain=None, boundaries={}, obstacles=[])
    with pytest.raises(ConfigError, match="identify.effects: speed_memory reads the start state of a simulation, "
                                          "which a PINN fit has not; use it in crowd-pinn-forecast's models"):
        declared_model({"effects": ["pressure", "speed_memory"]}, scenario)


def test_pressure_conserves_mass_with_walls():
    model = CrowdModel(V_MAX, (1.0, 0.0), ["pressure", "gradient_avoidance"])
    g = Grid((0, 10), (0, 5), 40, 20)
    s = FiniteVolumeSolver(model, g, {"alpha": 2.0, "c": 1.5, "kappa": 0.2, "beta": 0.5},
                           dict.fromkeys(("x_min", "x_max", "y_min", "y_max"), "wall"), [((6.0, 7.0), (1.0, 3.0))])
    X, Y = g.centres()
    rho = 0.1 + 0.4 * np.exp(-((X - 5) ** 2 + (Y - 2.5) ** 2) / 2.0)
    sol = s.run(rho, np.full_like(rho, 0.5), np.full_like(rho, 0.1), np.linspace(0, 2, 3))
    m = sol.mass()
    assert np.max(np.abs(m - m[0])) / m[0] < 1e-12


def test_constants_and_unknown_names():
    m = CrowdModel(V_MAX, V0, ["pressure"])
    assert m.parameter_names == ("alpha", "c", "kappa") and m.fixed() == {"gamma": 2.0}
    m = CrowdModel(V_MAX, V0, ["pressure"], {"gamma": 3.0}, ("gamma",))
    assert m.parameter_names == ("alpha", "c", "kappa", "gamma") and m.fixed() == {}
    with pytest.raises(KeyError, match="not a constant of the declared effects"):
        CrowdModel(V_MAX, V0, ["viscosity"], {"gamma": 3.0})


def test_wall_slowdown_profile_is_the_exact_steady_state():
    """Uniform density in a corridor with walls at y = 0, 2 and open ends: rho stays uniform,
    vy = 0, and each row relaxes at rate alpha to its own target v_e(rho) (1 - drop exp(-d/w)),
    d the distance of the row's centre to the nearer wall (by hand: min(y, 2 - y))."""
    drop, width, rho0, alpha = 0.4, 0.3, 0.3, 3.0
    model = CrowdModel(V_MAX, (1.0, 0.0), ["wall_slowdown"])
    g = Grid((0, 4), (0, 2), 8, 20)
    s = FiniteVolumeSolver(model, g, {"alpha": alpha, "c": C, "wall_drop": drop, "wall_width": width},
                           dict(x_min="open", x_max="open", y_min="wall", y_max="wall"))
    _, Y = g.centres()
    assert np.allclose(s.wall_distance.numpy(), np.minimum(Y, 2 - Y), atol=1e-12)
    sol = s.run(np.full_like(Y, rho0), np.full_like(Y, _ve(rho0)), np.zeros_like(Y), [0.0, 6.0])
    target = _ve(rho0) * (1 - drop * np.exp(-np.minimum(Y, 2 - Y) / width))
    assert np.abs(sol.states[-1, 1] - target).max() < 1e-6 * _ve(rho0)  # exp(-18) of the start gap left
    assert np.abs(sol.states[-1, 0] - rho0).max() < 1e-12 and np.abs(sol.states[-1, 2]).max() < 1e-12
    assert target[0, 0] < 0.7 * _ve(rho0)  # the walls' rows really are slower


def test_wall_distance_on_the_grid_and_from_the_scenario_agree_with_hand_geometry():
    from crowd_pinn.model import wall_distance_function

    box = ((4.0, 5.0), (1.0, 2.0))  # on cell faces of the 0.25 m grid
    sides = dict(x_min="wall", x_max="open", y_min="wall", y_max="open")
    g = Grid((0, 8), (0, 4), 32, 16)
    grid_d = g.wall_distance(sides, g.solid_mask([box]))
    X, Y = g.centres()
    gap_x = np.maximum(np.maximum(4.0 - X, X - 5.0), 0)
    gap_y = np.maximum(np.maximum(1.0 - Y, Y - 2.0), 0)
    by_hand = np.minimum(np.minimum(X, Y), np.hypot(gap_x, gap_y))
    fluid = ~g.solid_mask([box])
    assert np.allclose(grid_d[fluid], by_hand[fluid], atol=1e-12)
    pinn_d = wall_distance_function({"x": (0, 8), "y": (0, 4)}, sides, [box])(torch.tensor(X), torch.tensor(Y))
    assert np.allclose(pinn_d[fluid], by_hand[fluid], atol=1e-12)
    assert np.isinf(g.wall_distance(dict.fromkeys(sides, "open"), np.zeros_like(fluid))).all()


def test_an_effect_of_the_geometry_without_walls_given_is_one_sentence():
    model = CrowdModel(V_MAX, V0, ["wall_slowdown"])
    x = torch.zeros(3)
    with pytest.raises(ConfigError, match="needs the model's wall_distance"):
        model.fields(x + 0.3, x, x, x, x, {"alpha": 1.0, "c": 1.0})
