"""The optimizer interface and its registry.

Every optimizer is built as ``OPTIMIZERS.build(cfg, params=, weights=, iterations=,
physical_params=, problem=)`` and stepped as ``step(closure)``, where ``closure()`` returns the
per-term residual vectors {name: r_k} (pinn/losses.py). First-order and quasi-Newton methods
(first_order.py) minimize L = sum_k w_k mean(r_k^2); curvature methods (optim/second_order.py) use the
vectors r_k themselves. Each step returns (L, {name: mean(r_k^2)}) as floats.
"""
from __future__ import annotations

from crowd_pinn.core.registry import Registry

__all__ = ["OPTIMIZERS", "as_floats", "build_optimizer"]

OPTIMIZERS = Registry("optimizer")


def as_floats(terms) -> dict[str, float]:
    """{term: tensor} -> {term: float}, detached (what ``step`` returns)."""
    return {k: float(v.detach()) for k, v in terms.items()}


def build_optimizer(cfg: dict, problem, iterations: int):
    """Build from {name, **kwargs}: network weights and the unknown parameters as separate groups."""
    net_params = list(problem.net.parameters())
    cfg = {k: v for k, v in cfg.items() if k not in ("dtype", "iterations", "log_every")}
    return OPTIMIZERS.build(cfg, params=net_params, weights=problem.weights, iterations=iterations,
                            physical_params=list(problem.raw.values()), problem=problem)

