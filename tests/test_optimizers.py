"""Optimizers behind the residual-closure interface."""
import numpy as np
import torch

from crowd_pinn.optim import LBFGS, Adam


def _least_squares(scale):
    torch.manual_seed(0)
    A = torch.randn(40, 10, dtype=torch.float64)
    x_true = torch.randn(10, dtype=torch.float64)
    b = A @ x_true
    x = torch.nn.Parameter(torch.zeros(10, dtype=torch.float64))
    closure = lambda: {"data": scale * (A @ x - b)}
    return x, x_true, closure


def test_lbfgs_solves_a_least_squares_problem_even_when_the_loss_is_tiny():
    """torch's absolute y.s > 1e-10 test would skip every curvature pair at this scale."""
    for scale in (1.0, 1e-4):
        x, x_true, closure = _least_squares(scale)
        opt = LBFGS([x], {"data": 1.0}, 100)
        for _ in range(30):
            loss, terms = opt.step(closure)
        assert torch.allclose(x, x_true, atol=1e-6), (scale, loss)
        assert loss < 1e-12 * scale ** 2


def test_adam_decreases_the_weighted_loss_and_decays_its_learning_rate():
    x, x_true, closure = _least_squares(1.0)
    opt = Adam([x], {"data": 1.0}, 1000, lr=5e-2, lr_final=1e-3)
    first, _ = opt.step(closure)
    for _ in range(999):
        last, terms = opt.step(closure)
    assert last < 1e-3 * first and set(terms) == {"data"}
    assert np.isclose(opt.opt.param_groups[0]["lr"], 1e-3, rtol=1e-6)


def test_the_optimizer_registry_takes_only_whole_implementations_of_the_base():
    import pytest

    from crowd_pinn.optim import OPTIMIZERS, BaseOptimizer

    class StepOnly(BaseOptimizer):
        def step(self, closure):
            return 0.0, {}
    with pytest.raises(TypeError, match="'step_only' does not implement load_state_dict, state_dict"):
        OPTIMIZERS.register("step_only")(StepOnly)
    with pytest.raises(TypeError, match="must be a subclass of BaseOptimizer"):
        OPTIMIZERS.register("a_function")(lambda **settings: None)
    assert "step_only" not in OPTIMIZERS and "a_function" not in OPTIMIZERS
    assert all(issubclass(OPTIMIZERS[name], BaseOptimizer) for name in OPTIMIZERS)
