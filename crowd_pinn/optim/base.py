"""The optimizer interface and its registry.

Every optimizer is built as ``OPTIMIZERS.build(cfg, params=, weights=, iterations=,
physical_params=, problem=)`` and stepped as ``step(closure)``, where ``closure()`` returns the
per-term residual vectors {name: r_k} (pinn/losses.py). First-order and quasi-Newton methods
(first_order.py) minimize L = sum_k w_k mean(r_k^2); curvature methods (optim/second_order.py) use the
vectors r_k themselves. Each step returns (L, {name: mean(r_k^2)}) as floats.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

from crowd_pinn.core.registry import Registry

__all__ = ["BaseOptimizer", "OPTIMIZERS", "as_floats", "build_optimizer"]


class BaseOptimizer(ABC):
    """What the training loop and the checkpoints need of an optimizer, and all they use.

    The constructor takes ``params`` (the network's weights), ``weights`` (the loss weights w_k),
    ``iterations`` (the stage's budget), ``physical_params`` (the unknown parameters' raw tensors)
    and ``problem`` (the PINN problem), plus the optimizer's own settings from its config.
    ``resample_ok`` says whether fresh collocation points may be drawn between steps (a line search
    or a curvature estimate needs one fixed loss)."""

    resample_ok: bool = False

    @abstractmethod
    def step(self, closure) -> tuple[float, dict[str, float]]:
        """One step on ``closure()`` -> {term: residual vector r_k}; returns (L, {term: mean(r_k^2)})."""

    @abstractmethod
    def state_dict(self) -> dict:
        """Everything a resumed run needs to take the same next step (tensors and plain containers)."""

    @abstractmethod
    def load_state_dict(self, state: dict) -> None:
        """Put back what :meth:`state_dict` gave."""


OPTIMIZERS = Registry("optimizer", base=BaseOptimizer)


def as_floats(terms) -> dict[str, float]:
    """{term: tensor} -> {term: float}, detached (what ``step`` returns)."""
    return {k: float(v.detach()) for k, v in terms.items()}


def build_optimizer(cfg: dict, problem, iterations: int):
    """Build from {name, **kwargs}: network weights and the unknown parameters as separate groups."""
    net_params = list(problem.net.parameters())
    cfg = {k: v for k, v in cfg.items() if k not in ("dtype", "iterations", "log_every")}
    return OPTIMIZERS.build(cfg, params=net_params, weights=problem.weights, iterations=iterations,
                            physical_params=list(problem.raw.values()), problem=problem)

