"""Helpers the test modules share (not tests): a manufactured field and a small built problem."""
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from conftest import SMALL_DATA
from crowd_pinn.cli.entry import config_dir
from crowd_pinn.training.build import build_problem, build_stages, load_data

__all__ = ["manufactured_field", "small_problem"]


def manufactured_field(X):
    """A smooth (rho, vx, vy)(x, y, t) with every derivative known: the residuals' independent check."""
    x, y, t = X[:, 0], X[:, 1], X[:, 2]
    rho = 0.4 + 0.2 * torch.sin(0.3 * x + 0.2 * y - 0.5 * t)
    vx = 1.0 + 0.3 * torch.cos(0.25 * x - 0.4 * t) * torch.sin(0.1 * y)
    vy = 0.2 * torch.sin(0.2 * x + 0.3 * y + 0.7 * t)
    return torch.stack([rho, vx, vy], 1)


def small_problem(device, optimizer="adam", iterations=6):
    """(problem, stages) of a small identification on the reference corridor, on ``device``."""
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        c = OmegaConf.to_container(compose("train", overrides=[
            *SMALL_DATA, f"trainer.device={device}", f"optimizer={optimizer}", "sampler.n_collocation=128",
            "model.width=16"]), resolve=True)
    problem = build_problem(c, load_data(c, 0), 0)
    return problem, build_stages(c, problem, iterations)
