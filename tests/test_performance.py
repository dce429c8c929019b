"""The fast training path against independent evaluations, and the process settings."""
import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from crowd_pinn.pinn.networks import NETWORKS
from crowd_pinn.pinn.problem import reverse_jet

from conftest import SMALL_DATA


@pytest.mark.parametrize("depth,width", [(3, 64), (5, 32)])
def test_forward_mode_jet_equals_autograd_in_float32_with_random_weights(depth, width):
    """The tangent pass (values + three input tangents in one pass) against nested reverse mode,
    on random inputs and random weights well away from the initialization."""
    g = torch.Generator().manual_seed(depth)
    net = NETWORKS.build({"name": "mlp", "depth": depth, "width": width}, lo=[0, 0, 0], hi=[20, 10, 3])
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.4)
    X = torch.rand(500, 3, generator=g) * torch.tensor([20.0, 10.0, 3.0])
    u1, d1 = net.forward_jet(X)
    u2, d2 = reverse_jet(net, X)
    scale = d2.detach().abs().max()
    assert torch.allclose(u1, u2, atol=1e-6) and float((d1 - d2).detach().abs().max() / scale) < 1e-5
    w = torch.randn(d1.shape, generator=g)
    ps = list(net.parameters())
    g1 = torch.autograd.grad((w * d1).sum() + u1.pow(2).sum(), ps)
    g2 = torch.autograd.grad((w * d2).sum() + u2.pow(2).sum(), ps)
    for a, b in zip(g1, g2):
        assert float((a - b).abs().max()) <= 1e-4 * float(b.abs().max()) + 1e-6


def test_the_benchmark_baseline_computes_the_same_loss():
    """benchmarks/performance.py times a naive step; at equal weights its loss is ours."""
    spec = importlib.util.spec_from_file_location("perf", Path(__file__).parents[1] / "benchmarks" / "performance.py")
    perf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(perf)
    from crowd_pinn.training.build import build_problem, load_data
    c = perf.compose(SMALL_DATA)
    data = load_data(c, 0)
    prob = build_problem(c, data, 0)
    step, net, loss_fn = perf.naive_step_fn(prob)
    naive, mine = perf.same_weights_losses(prob, net, loss_fn)
    assert np.isclose(naive, mine, rtol=1e-6)
    step()  # and it trains
    assert float(loss_fn()) != mine


def test_an_accuracy_variant_overrides_the_optimizer_or_the_whole_config():
    spec = importlib.util.spec_from_file_location("perf", Path(__file__).parents[1] / "benchmarks" / "performance.py")
    perf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(perf)
    assert perf.variant_override("rows=512") == "optimizer.rows=512"
    assert perf.variant_override("optimizer.damping_decay=0.95") == "optimizer.damping_decay=0.95"
    assert perf.variant_override("loss.weights.bc=0") == "loss.weights.bc=0"
    assert perf.variant_override("damping=1.0e-3") == "optimizer.damping=1.0e-3"  # a dot in the value only


def test_allocator_setting_and_bad_value():
    from crowd_pinn.core.errors import ConfigError
    from crowd_pinn.core.runtime import configure, tune_allocator

    import platform

    glibc = platform.libc_ver()[0] == "glibc"  # mallopt exists there only; elsewhere nothing changes
    assert tune_allocator() is glibc and tune_allocator() is glibc  # idempotent
    tags = configure(1, "tuned")
    assert tags == {"torch.threads": "1", "allocator": "tuned" if glibc else "default"}
    with pytest.raises(ConfigError, match="trainer.allocator must be 'tuned' or 'default'"):
        configure(1, "jemalloc")


def test_max_wall_s_ends_the_fit_with_a_final_history_row():
    from crowd_pinn.training.loop import fit

    class Slow:
        resample_ok = False

        def step(self, closure):
            time.sleep(0.05)
            return 1.0, {"data": 1.0}

    class Problem:
        weights = {"data": 1.0}
        sampler = None

        class weighting:
            @staticmethod
            def update(p, it):
                pass

        def residuals(self):
            return {}

        def values(self):
            return {"alpha": 1.0, "c": 1.0}

    hist, _ = fit(Problem(), [(Slow(), 1000)], 1000, log_every=100, progress=False, max_wall_s=0.3)
    last = hist.rows[-1]
    assert 3 <= last["iteration"] < 50 and last["wall_s"] >= 0.3
    with pytest.raises(Exception, match="trainer.max_wall_s must be positive"):
        fit(Problem(), [(Slow(), 10)], 10, progress=False, max_wall_s=0)


@pytest.mark.parametrize("bounds", [dict(x_min="open", x_max="open", y_min="wall", y_max="wall"),
                                    dict(x_min="wall", x_max="open", y_min="open", y_max="wall")])
def test_fast_residual_path_equals_the_general_path(bounds):
    """The least-work path (values-only pass over observations, initial and wall points) gives the
    residual vectors of the general path (one pass per point set), in the same order."""
    from crowd_pinn.model import CrowdModel
    from crowd_pinn.pinn.problem import PinnProblem
    from crowd_pinn.optim.curvature import Tape
    from crowd_pinn.pinn.samplers import BoxSampler

    rng = np.random.default_rng(0)
    obs = np.column_stack([rng.uniform(0, 3, 300), rng.uniform(0, 20, 300), rng.uniform(0, 10, 300),
                           rng.uniform(0, 1, (300, 3))])
    torch.manual_seed(0)
    net = NETWORKS.build({"name": "mlp", "depth": 2, "width": 16}, lo=[0, 0, 0], hi=[20, 10, 3]).double()
    prob = PinnProblem(net, CrowdModel(1.4, (1.0, 0.0)), obs, obs[:40], BoxSampler("uniform", 64, n_boundary=32, seed=1),
                       {"x": (0, 20), "y": (0, 10), "t": (0, 3)}, bounds, {}, {"alpha": 0.5, "c": 0.5},
                       dtype=torch.float64)
    fast = prob.residuals()
    with Tape(net):  # a curvature tape records the layers: the general path runs
        general = prob.residuals()
    assert list(fast) == list(general)
    for k in fast:
        assert fast[k].shape == general[k].shape and torch.allclose(fast[k], general[k], atol=1e-12), k
    loss = sum(v.pow(2).mean() for v in fast.values())
    g1 = torch.autograd.grad(loss, list(net.parameters()))
    with Tape(net):
        g2 = torch.autograd.grad(sum(v.pow(2).mean() for v in prob.residuals().values()), list(net.parameters()))
    assert all(torch.allclose(a, b, atol=1e-12) for a, b in zip(g1, g2))
