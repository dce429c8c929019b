"""The loss of the identification problem and its parts, shared by the problem and every optimizer.

    L = sum_k w_k mean(r_k^2),   k in TERMS = (data, pde, ic, bc)

:class:`Residuals` is what the closure returns: {term: residual vector} with the per-point blocks
it was stacked from. :class:`FixedWeights` is the weighting of the paper (w_k as configured); the
adaptive weightings (optim/weighting.py) extend it.
"""
from __future__ import annotations

import torch

__all__ = ["TERMS", "FixedWeights", "Residuals", "stack_blocks", "weighted_loss"]

TERMS = ("data", "pde", "ic", "bc")


class FixedWeights:
    """The configured weights, unchanged. A weighting is called as ``update(problem, iteration)``
    before each optimizer step and may change ``problem.weights`` in place (the optimizers hold that
    dict); this one never does."""

    def __init__(self, weights: dict):
        self.initial = dict(weights)

    def update(self, problem, iteration: int) -> bool:
        return False

    def state_dict(self) -> dict:
        """What a checkpoint needs to continue exactly (the weights themselves live in the problem)."""
        return {}

    def load_state_dict(self, state: dict):
        pass


class Residuals(dict):
    """{term: residual vector}; ``.blocks`` keeps the per-point blocks they were stacked from."""
    blocks: list


def stack_blocks(blocks) -> Residuals:
    """{term: all rows of its blocks as one vector}, in block order (row i*C + c of a block R is R[i, c])."""
    out: dict[str, list] = {}
    for term, R, _, _ in blocks:
        out.setdefault(term, []).append(R.reshape(-1))
    res = Residuals({k: torch.cat(v) for k, v in out.items()})
    res.blocks = blocks
    return res


def weighted_loss(res: dict[str, torch.Tensor], weights: dict[str, float]) -> tuple[torch.Tensor, dict]:
    """L = sum_k w_k mean(r_k^2); also returns the unweighted term means."""
    terms = {k: r.pow(2).mean() for k, r in res.items()}
    total = sum(weights[k] * v for k, v in terms.items())
    return total, terms
