"""Loss weights w_k of L = sum_k w_k mean(r_k^2): fixed, or adapted during training.

fixed:     the configured weights (the paper).
annealing: learning-rate annealing (Wang, Teng and Perdikaris 2021, "Understanding and mitigating
           gradient flow pathologies in physics-informed neural networks", Algorithm 1): every
           ``every`` iterations, for each term k other than the PDE residual,
               w^_k = max_theta |grad_theta (w_pde L_pde)| / mean_theta |grad_theta L_k|,
               w_k <- (1 - alpha) w_k + alpha w^_k,
           so that no term's gradient is swamped by the residual's (theta: the network weights).
ntk:       neural-tangent-kernel weights (Wang, Yu and Perdikaris 2022, "When and why PINNs fail to
           train: a neural tangent kernel perspective"): w_k = sum_j T_j / T_k with T_k the trace of
           the term's NTK block per row, mean_i |d r_ki / d theta|^2, estimated every ``every``
           iterations on ``rows`` random points per block from the exact per-row Jacobians
           (optim/curvature.py). Terms that converge slowly (small kernel trace) get larger weights.

Each object is called as ``update(problem, iteration)`` before the optimizer step and changes
``problem.weights`` in place (the optimizers hold that dict); the weights are logged per term.
"""
from __future__ import annotations

import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry
from crowd_pinn.optim.curvature import check_network, evaluate, jacobian_rows
from crowd_pinn.pinn.losses import FixedWeights

__all__ = ["WEIGHTINGS", "Annealing", "Fixed", "NTK"]

WEIGHTINGS = Registry("loss")


Fixed = FixedWeights  # the paper's weighting, defined beside the loss (pinn/losses.py)


class Annealing(Fixed):
    def __init__(self, weights: dict, every: int = 10, alpha: float = 0.1, reference: str = "pde"):
        super().__init__(weights)
        if int(every) < 1 or not 0 < float(alpha) <= 1:
            raise ConfigError(f"loss=annealing needs every >= 1 and 0 < alpha <= 1, got {every} and {alpha}")
        self.every, self.alpha, self.reference = int(every), float(alpha), reference

    def targets(self, problem) -> dict[str, float]:
        """w^_k for every term but the reference, from the current gradients."""
        params = [p for p in problem.net.parameters() if p.requires_grad]
        res = problem.residuals()
        grads = {}
        for k, r in res.items():
            g = torch.autograd.grad(r.pow(2).mean(), params, retain_graph=True, allow_unused=True)
            grads[k] = torch.cat([(x if x is not None else torch.zeros_like(p)).reshape(-1).abs()
                                  for x, p in zip(g, params)])
        top = float(problem.weights[self.reference] * grads[self.reference].max())
        return {k: top / max(float(g.mean()), 1e-30) for k, g in grads.items() if k != self.reference}

    def update(self, problem, iteration: int) -> bool:
        if iteration % self.every:
            return False
        for k, w_hat in self.targets(problem).items():
            problem.weights[k] = (1 - self.alpha) * problem.weights[k] + self.alpha * w_hat
        return True


class NTK(Fixed):
    def __init__(self, weights: dict, every: int = 100, rows: int = 64, seed: int = 0):
        super().__init__(weights)
        if int(every) < 1 or int(rows) < 1:
            raise ConfigError(f"loss=ntk needs every >= 1 and rows >= 1, got {every} and {rows}")
        self.every, self.rows = int(every), int(rows)
        self.gen = torch.Generator().manual_seed(int(seed))

    def traces(self, problem) -> dict[str, float]:
        check_network(problem.net, "loss=ntk's kernel traces")
        ev = evaluate(problem.net, problem.residuals, problem.weights)
        select = {}
        for bi, (term, R, _, _) in enumerate(ev.blocks):
            n = len(R)
            idx = torch.randperm(n, generator=self.gen)[: min(self.rows, n)]
            for c in range(R.shape[1]):
                select[(bi, c)] = idx
        J, index = jacobian_rows(ev, problem.net, ev.linears, select)
        sq = J.pow(2).sum(1)
        out = {}
        for bi, (term, R, _, _) in enumerate(ev.blocks):
            m = (index >= ev.starts[bi]) & (index < ev.starts[bi] + R.numel())
            if m.any():
                out.setdefault(term, []).append(sq[m])
        return {k: float(torch.cat(v).mean()) for k, v in out.items()}

    def state_dict(self) -> dict:
        return {"gen": self.gen.get_state()}  # the rows drawn at the next update

    def load_state_dict(self, state: dict):
        if "gen" in state:
            self.gen.set_state(state["gen"])

    def update(self, problem, iteration: int) -> bool:
        if iteration % self.every:
            return False
        T = self.traces(problem)
        total = sum(T.values())
        for k, t in T.items():
            if t > 0:
                problem.weights[k] = total / t
        return True


WEIGHTINGS.register("fixed")(Fixed)
WEIGHTINGS.register("annealing")(Annealing)
WEIGHTINGS.register("ntk")(NTK)
