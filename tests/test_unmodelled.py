"""Simulator-only effects outside the library (data/unmodelled.py): each against an independent
evaluation (an ODE solved by scipy, a mass count, the static slow zone's own code path)."""
import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.data.synthetic import slow_zones
from crowd_pinn.data.unmodelled import UNMODELLED, smooth_window, unmodelled_forcing
from crowd_pinn.model import CrowdModel, equilibrium_speed
from crowd_pinn.solver import FiniteVolumeSolver, Grid

OPEN = dict(x_min="open", x_max="open", y_min="open", y_max="open")
OPEN_X = dict(x_min="open", x_max="open", y_min="wall", y_max="wall")
EVERYWHERE = [[-50.0, 60.0], [-50.0, 60.0]]  # B = 1 on the grid to double precision
WINDOW, RAMP, ALPHA, C, VMAX, DIRECTION = [0.5, 1.5], 0.2, 2.0, 1.5, 1.4, (0.6, 0.8)
ENTRIES = {
    "timed_slow_zone": {"name": "timed_slow_zone", "box": EVERYWHERE, "factor": 0.4, "times": WINDOW, "ramp": RAMP},
    "source": {"name": "source", "box": EVERYWHERE, "rate": 0.15, "times": WINDOW, "ramp": RAMP},
    "sink": {"name": "sink", "box": EVERYWHERE, "rate": 0.8, "times": WINDOW, "ramp": RAMP},
}


def exact_uniform(entry: dict, times, rho0=0.3, u0=(0.2, -0.1)):
    """A uniform state stays uniform: rho' = m(t, rho), v' = alpha (s(t) v_e(rho) v0 - v), by scipy."""
    def rhs(t, z):
        rho, vx, vy = z
        T = smooth_window(t, WINDOW, RAMP)
        m = {"source": entry.get("rate", 0) * T, "sink": -entry.get("rate", 0) * rho * T}.get(entry["name"], 0.0)
        s = 1 - (1 - entry["factor"]) * T if entry["name"] == "timed_slow_zone" else 1.0
        ve = float(equilibrium_speed(torch.tensor(rho, dtype=torch.float64), C, VMAX))
        return [m, ALPHA * (s * ve * DIRECTION[0] - vx), ALPHA * (s * ve * DIRECTION[1] - vy)]

    return solve_ivp(rhs, (times[0], times[-1]), [rho0, *u0], t_eval=times, rtol=1e-12, atol=1e-13, method="DOP853").y.T


def uniform_run(entry: dict, cfl: float, times):
    g = Grid((0, 10), (0, 5), 20, 10)
    s = FiniteVolumeSolver(CrowdModel(VMAX, DIRECTION), g, {"alpha": ALPHA, "c": C}, OPEN, cfl=cfl,
                           forcing=unmodelled_forcing([entry]))
    rho = np.full((10, 20), 0.3)
    return s.run(rho, np.full_like(rho, 0.2), np.full_like(rho, -0.1), times)


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_a_uniform_state_follows_the_exact_ode_with_third_order_in_time(name):
    """The stage times enter the window T(t): a source evaluated at the wrong time would be first order."""
    times = np.linspace(0.0, 2.0, 9)
    exact = exact_uniform(ENTRIES[name], times)
    errors = []
    for cfl in (0.4, 0.2):
        sol = uniform_run(ENTRIES[name], cfl, times)
        spread = np.abs(sol.states - sol.states[:, :, :1, :1]).max()
        assert spread < 1e-12  # it stays uniform
        errors.append(np.abs(sol.states[:, :, 0, 0] - exact).max())
    change = np.abs(exact - exact[0]).max()
    assert change > 0.05  # the entry does act
    assert errors[0] < 2e-4 * change
    assert 2.6 < math.log2(errors[0] / errors[1]) < 3.4, errors


def test_a_source_adds_exactly_its_rate_times_its_area_to_the_mass_balance():
    g = Grid((0, 10), (0, 5), 40, 20)
    box = [[3.0, 5.0], [1.0, 2.5]]
    s = FiniteVolumeSolver(CrowdModel(VMAX, (1.0, 0.0)), g, {"alpha": ALPHA, "c": C}, OPEN_X,
                           forcing=unmodelled_forcing([{"name": "source", "box": box, "rate": 0.2}]))
    X, Y = g.centres()
    rho = 0.1 + 0.3 * np.exp(-((X - 5) ** 2 + (Y - 2.5) ** 2) / 2.0)
    times = np.linspace(0, 2, 5)
    sol = s.run(rho, 0.3 * np.ones_like(rho), 0.1 * np.ones_like(rho), times)
    inside = (0.25 * (1 + np.tanh((X - 3) / 0.5)) * (1 - np.tanh((X - 5) / 0.5))
              * 0.25 * (1 + np.tanh((Y - 1) / 0.5)) * (1 - np.tanh((Y - 2.5) / 0.5)))
    added = 0.2 * inside.sum() * g.dx * g.dy * times
    m = sol.mass()
    assert np.allclose(m + sol.outflow - m[0], added, rtol=0, atol=1e-12 * m[0])  # what left, what was added
    assert added[-1] > 0.1 * m[0]


def test_a_timed_zone_that_is_always_on_is_the_static_slow_zone():
    """Two code paths: the static zone scales the direction field, the timed one adds a momentum source."""
    g = Grid((0, 10), (0, 5), 40, 20)
    zone = {"box": [[4.0, 7.0], [1.0, 3.5]], "factor": 0.5, "edge": 0.5}
    X, Y = g.centres()
    rho = 0.1 + 0.3 * np.exp(-((X - 5) ** 2 + (Y - 2.5) ** 2) / 2.0)
    times = np.linspace(0, 2, 3)
    args = ({"alpha": ALPHA, "c": C}, OPEN_X)
    static = FiniteVolumeSolver(CrowdModel(VMAX, slow_zones((1.0, 0.0), [zone])), g, *args)
    timed = FiniteVolumeSolver(CrowdModel(VMAX, (1.0, 0.0)), g, *args,
                               forcing=unmodelled_forcing([{"name": "timed_slow_zone", "times": None, **zone}]))
    plain = FiniteVolumeSolver(CrowdModel(VMAX, (1.0, 0.0)), g, *args)
    v0 = 0.5 * np.ones_like(rho), np.zeros_like(rho)
    a, b, p = (s.run(rho, *v0, times).states for s in (static, timed, plain))
    assert np.abs(a - b).max() < 1e-12
    assert np.abs(a - p).max() > 0.05


def test_before_the_window_opens_the_flow_is_the_plain_model():
    g = Grid((0, 10), (0, 5), 40, 20)
    X, Y = g.centres()
    rho = 0.1 + 0.3 * np.exp(-((X - 5) ** 2 + (Y - 2.5) ** 2) / 2.0)
    times = np.array([0.0, 1.0, 2.5])
    entry = {"name": "sink", "box": [[4.0, 7.0], [1.0, 3.5]], "rate": 1.0, "times": [2.0, 3.0], "ramp": 0.05}
    runs = [FiniteVolumeSolver(CrowdModel(VMAX, (1.0, 0.0)), g, {"alpha": ALPHA, "c": C}, OPEN_X, forcing=f)
            .run(rho, 0.5 * np.ones_like(rho), np.zeros_like(rho), times).states
            for f in (unmodelled_forcing([entry]), None)]
    assert np.abs(runs[0][1] - runs[1][1]).max() < 1e-12  # T(1 s) ~ exp(-40)
    assert np.abs(runs[0][2] - runs[1][2]).max() > 0.01


@pytest.mark.parametrize("entries,needle", [
    ([{"name": "fog", "box": EVERYWHERE}], "valid names: sink, source, timed_slow_zone"),
    ([{"name": "timed_slow_zone", "box": EVERYWHERE, "factor": 1.5}], "data.unmodelled[0].factor must be in (0, 1]"),
    ([{"name": "source", "box": EVERYWHERE, "rate": 0.1, "times": [2, 1]}], "data.unmodelled[0].times must have t_on < t_off"),
    ([{"name": "sink", "box": [[1, 0], [0, 1]], "rate": 0.1}], "data.unmodelled[0].box must have xa < xb"),
    ([{"name": "sink", "box": EVERYWHERE, "rate": -1}], "data.unmodelled[0].rate must be a positive number"),
    ([{"name": "source", "box": EVERYWHERE}], "rate"),
    (["source"], "data.unmodelled[0] must be a mapping"),
])
def test_bad_entries_get_one_sentence(entries, needle):
    with pytest.raises(ConfigError) as e:
        unmodelled_forcing(entries)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_the_registry_names_the_three_kinds():
    assert UNMODELLED.names() == ["sink", "source", "timed_slow_zone"]
    assert unmodelled_forcing([]) is None
