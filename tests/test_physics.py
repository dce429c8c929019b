"""Physics module: v_e, the residuals against finite differences, the boundary operators."""
import math

import numpy as np
import pytest
import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.model import CrowdModel, boundary_residual, equilibrium_speed, get_effect
from crowd_pinn.pinn.problem import jet
from helpers import manufactured_field

torch.set_default_dtype(torch.float64)


def test_v_e_limits_and_formula():
    rho = torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64)
    expected = 1.4 * (1 - np.exp(-1.5 * (1 - rho.numpy()) / rho.numpy()))
    assert np.allclose(equilibrium_speed(rho, 1.5, 1.4).numpy(), expected, rtol=1e-14)
    assert float(equilibrium_speed(torch.tensor(1.0), 1.5, 1.4)) == 0.0
    assert abs(float(equilibrium_speed(torch.tensor(1e-3), 1.5, 1.4)) - 1.4) < 1e-12


def test_v_e_finite_with_finite_gradients_outside_range():
    rho = torch.linspace(-1.0, 2.0, 3001, dtype=torch.float64, requires_grad=True)
    c = torch.tensor(1.5, dtype=torch.float64, requires_grad=True)
    ve = equilibrium_speed(rho, c, 1.4)
    assert torch.isfinite(ve).all() and (ve >= 0).all() and (ve <= 1.4).all()
    g_rho, g_c = torch.autograd.grad(ve.sum(), (rho, c))
    assert torch.isfinite(g_rho).all() and torch.isfinite(g_c)


def test_residuals_match_finite_differences_of_a_manufactured_field():
    model = CrowdModel(1.4, (1.0, 0.0))
    p = {"alpha": torch.tensor(2.0), "c": torch.tensor(1.5)}
    rng = np.random.default_rng(0)
    X = torch.tensor(rng.uniform([0, 0, 0], [20, 10, 3], (50, 3)))
    u, du = jet(manufactured_field, X)
    f = model.residuals(u, du, X[:, 0], X[:, 1], p)
    # independent: central differences of the conservative form and of the velocity fields
    h = 1e-5

    def d(fun, k):
        e = torch.zeros(3)
        e[k] = h
        return (fun(X + e) - fun(X - e)) / (2 * h)

    flux_x = lambda Z: manufactured_field(Z)[:, 0] * manufactured_field(Z)[:, 1]
    flux_y = lambda Z: manufactured_field(Z)[:, 0] * manufactured_field(Z)[:, 2]
    f1 = d(lambda Z: manufactured_field(Z)[:, 0], 2) + d(flux_x, 0) + d(flux_y, 1)
    U = manufactured_field(X)
    rho, vx, vy = U[:, 0], U[:, 1], U[:, 2]
    ve = 1.4 * (1 - torch.exp(-1.5 * (1 - rho) / rho))
    f2x = d(lambda Z: manufactured_field(Z)[:, 1], 2) + vx * d(lambda Z: manufactured_field(Z)[:, 1], 0) + vy * d(lambda Z: manufactured_field(Z)[:, 1], 1) - 2.0 * (ve - vx)
    f2y = d(lambda Z: manufactured_field(Z)[:, 2], 2) + vx * d(lambda Z: manufactured_field(Z)[:, 2], 0) + vy * d(lambda Z: manufactured_field(Z)[:, 2], 1) - 2.0 * (0 - vy)
    assert torch.allclose(f["f1"], f1, atol=1e-8)
    assert torch.allclose(f["f2x"], f2x, atol=1e-8)
    assert torch.allclose(f["f2y"], f2y, atol=1e-8)
    assert f["f1"].abs().max() > 1e-2  # the manufactured field is not a solution: residuals are not trivially zero


def test_boundary_operators():
    X = torch.tensor([[0.0, 0.0, 1.0], [3.0, 10.0, 2.0]])
    u, du = jet(manufactured_field, X)
    wall_y = boundary_residual("wall", 1, u, du)  # zero normal flux: vy = 0
    assert wall_y.shape == (2, 1) and torch.allclose(wall_y[:, 0], u[:, 2])
    wall_x = boundary_residual("wall", 0, u, du)
    assert wall_x.shape == (2, 1) and torch.allclose(wall_x[:, 0], u[:, 1])
    assert torch.allclose(boundary_residual("open", 0, u, du), du[:, :, 0])
    given = torch.tensor([[0.3, 1.0, 0.0], [0.5, 0.8, 0.1]])
    assert torch.allclose(boundary_residual("inflow", 0, u, du, given), u - given)  # the measured state
    with pytest.raises(ConfigError, match="unknown boundary kind 'periodic'; valid names: inflow, open, wall"):
        boundary_residual("periodic", 0, u, du)


def test_effects_registry_lists_valid_names():
    with pytest.raises(ConfigError, match="unknown effect 'nope'; valid names: anticipation, density_relaxation, gradient_avoidance, "
                                       "linear_drag, pressure, speed_memory, viscosity"):
        get_effect("nope")
    model = CrowdModel(1.4, (1.0, 0.0), ["linear_drag"])
    assert model.parameter_names == ("alpha", "c", "drag")
    rho, vx, vy = torch.tensor([0.3]), torch.tensor([1.0]), torch.tensor([0.5])
    p = {"alpha": torch.tensor(2.0), "c": torch.tensor(1.5), "drag": torch.tensor(0.1)}
    sx, sy = model.source(model.fields(rho, vx, vy, rho, rho, p), p)
    ve = 1.4 * (1 - math.exp(-1.5 * 0.7 / 0.3))
    assert math.isclose(float(sx), 2 * (ve - 1.0) - 0.1, rel_tol=1e-12)
    assert math.isclose(float(sy), 2 * (0 - 0.5) - 0.05, rel_tol=1e-12)


@pytest.mark.parametrize("name,act", [("mlp", "tanh"), ("mlp", "sin"), ("mlp", "silu"), ("mlp", "softplus"),
                                      ("resmlp", "tanh"), ("fourier", "tanh")])
def test_forward_mode_jet_equals_nested_reverse_mode(name, act):
    from crowd_pinn.pinn.networks import NETWORKS, supports_jet
    from crowd_pinn.pinn.problem import reverse_jet

    torch.manual_seed(0)
    net = NETWORKS.build({"name": name, "depth": 3, "width": 16, "activation": act}, lo=[0, 0, 0], hi=[20, 10, 3]).double()
    assert supports_jet(net)
    X = torch.rand(64, 3, dtype=torch.float64) * torch.tensor([20.0, 10.0, 3.0])
    u1, d1 = net.forward_jet(X)
    u2, d2 = reverse_jet(net, X)
    assert torch.allclose(u1, u2, atol=1e-13) and torch.allclose(d1, d2, atol=1e-12)
    # and the parameter gradients of a loss on the derivatives agree
    ps = list(net.parameters())
    g1 = torch.autograd.grad(d1.pow(2).sum() + u1.sum(), ps)
    u2, d2 = reverse_jet(net, X)
    g2 = torch.autograd.grad(d2.pow(2).sum() + u2.sum(), ps)
    assert all(torch.allclose(a, b, atol=1e-10) for a, b in zip(g1, g2))


@pytest.mark.parametrize("name,act", [("mlp", "tanh"), ("mlp", "sin"), ("mlp", "silu"), ("mlp", "softplus"),
                                      ("resmlp", "tanh"), ("resmlp", "silu"), ("fourier", "tanh")])
def test_forward_laplacian_equals_nested_reverse_mode(name, act):
    """The Laplacian stream (Taylor mode) against second derivatives by reverse mode over the
    reverse-mode gradient, and the parameter gradients of a loss on it."""
    from crowd_pinn.pinn.networks import NETWORKS, supports_jet
    from crowd_pinn.pinn.problem import laplacian_v, reverse_jet

    torch.manual_seed(0)
    net = NETWORKS.build({"name": name, "depth": 3, "width": 16, "activation": act}, lo=[0, 0, 0], hi=[20, 10, 3]).double()
    assert supports_jet(net, laplacian=True)
    X = torch.rand(64, 3, dtype=torch.float64) * torch.tensor([20.0, 10.0, 3.0])
    u1, d1, lap1 = net.forward_jet(X, laplacian=True)
    Xr = X.clone().requires_grad_(True)
    u2, d2 = reverse_jet(net, Xr)
    lap2 = laplacian_v(Xr, d2)  # (lap vx, lap vy)
    rho_lap = sum(torch.autograd.grad(d2[:, 0, j].sum(), Xr, create_graph=True)[0][:, j] for j in (0, 1))
    assert torch.allclose(u1, u2, atol=1e-13) and torch.allclose(d1, d2, atol=1e-12)
    assert torch.allclose(lap1[:, 1:], lap2, atol=1e-11) and torch.allclose(lap1[:, 0], rho_lap, atol=1e-11)
    assert lap2.abs().max() > 1e-4  # not trivially zero
    ps = list(net.parameters())  # the output bias does not reach a second derivative: unused, zero

    def grads(loss):
        return [torch.zeros_like(p) if g is None else g for p, g in zip(ps, torch.autograd.grad(loss, ps, allow_unused=True))]

    g1, g2 = grads(lap1.pow(2).sum()), grads(lap2.pow(2).sum() + rho_lap.pow(2).sum())
    assert all(torch.allclose(a, b, atol=1e-9) for a, b in zip(g1, g2))


def test_networks_without_a_laplacian_stream_say_so():
    from crowd_pinn.pinn.networks import NETWORKS, supports_jet

    rbf = NETWORKS.build({"name": "rbf", "depth": 2, "width": 8, "n_centres": 8}, lo=[0, 0, 0], hi=[1, 1, 1])
    gelu = NETWORKS.build({"name": "mlp", "depth": 2, "width": 8, "activation": "gelu"}, lo=[0, 0, 0], hi=[1, 1, 1])
    assert supports_jet(rbf) and not supports_jet(rbf, laplacian=True) and not supports_jet(gelu, laplacian=True)


def test_gelu_falls_back_to_reverse_mode():
    from crowd_pinn.pinn.networks import NETWORKS, supports_jet

    net = NETWORKS.build({"name": "mlp", "depth": 2, "width": 8, "activation": "gelu"}, lo=[0, 0, 0], hi=[1, 1, 1])
    assert not supports_jet(net)
    u, du = jet(net, torch.rand(5, 3))
    assert du.shape == (5, 3, 3)
