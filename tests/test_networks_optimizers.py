"""Every network with every optimizer for a few steps: the pair trains (finite, decreasing loss,
every trainable parameter moves), or it is refused in one sentence before the first step."""
import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import crowd_pinn.tracking.store  # noqa: F401  (registers the ${cwd:} resolver)
from conftest import SMALL_DATA
from crowd_pinn.training.build import build_problem, build_stages, load_data
from crowd_pinn.cli.entry import config_dir
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.training.loop import fit

NETWORKS = ["mlp", "fourier", "resmlp", "rbf"]
OPTIMIZERS = {"adam": [], "lbfgs": [], "adam_lbfgs": ["optimizer.stages.0.iterations=2"],
              "natgrad": ["optimizer.rows=64"], "lm": ["optimizer.rows=64"], "kfac": ["optimizer.update_every=2"],
              "ekfac": ["optimizer.update_every=2", "optimizer.rows=256"]}
CURVATURE = {"natgrad", "lm", "kfac", "ekfac"}
SMALL_NET = {"mlp": ["model.width=16"], "fourier": ["model.width=16", "model.n_features=8"],
             "resmlp": ["model.width=16"], "rbf": ["model.width=16", "model.n_centres=16"]}


def _build(net, opt, iterations=4):
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        c = OmegaConf.to_container(compose("train", overrides=[
            *SMALL_DATA, f"model={net}", f"optimizer={opt}", "sampler.n_collocation=128", "sampler.n_boundary=64",
            *SMALL_NET[net], *OPTIMIZERS[opt]]), resolve=True)
    data = load_data(c, 0)
    problem = build_problem(c, data, 0)
    return problem, build_stages(c, problem, iterations)


@pytest.mark.parametrize("opt", sorted(OPTIMIZERS))
@pytest.mark.parametrize("net", NETWORKS)
def test_network_with_optimizer(net, opt):
    if net == "rbf" and opt in CURVATURE:
        with pytest.raises(ConfigError, match="build their curvature from linear layers only.*centres, log_width"):
            _build(net, opt)
        return
    problem, stages = _build(net, opt)
    before = {n: p.detach().clone() for n, p in problem.net.named_parameters()}
    hist, terms = fit(problem, stages, 4, log_every=1, progress=False)
    losses = [r["loss"] for r in hist.rows]
    assert all(math.isfinite(v) for v in losses) and losses[-1] < losses[0], (net, opt, losses)
    moved = [n for n, p in problem.net.named_parameters() if not torch.equal(p.detach(), before[n])]
    assert set(moved) == set(before), f"{net}/{opt}: parameters that never moved: {set(before) - set(moved)}"


def test_ntk_weighting_refuses_the_rbf_network():
    problem, _ = _build("rbf", "adam")
    from crowd_pinn.optim.weighting import NTK

    with pytest.raises(ConfigError, match="loss=ntk's kernel traces build their curvature from linear layers only"):
        NTK(dict(problem.weights), every=1).update(problem, 0)
