"""Optimizers behind one interface: ``step(closure)`` where ``closure()`` returns the per-term
residual vectors {name: r_k}. First-order and quasi-Newton methods minimize
L = sum_k w_k mean(r_k^2); curvature methods (Gauss–Newton, natural gradient, K-FAC) can use the
vectors r_k themselves. Each step returns (L, {name: mean(r_k^2)}) as floats.

adam:  Adam with an exponential learning-rate decay from ``lr`` to ``lr_final`` over the run.
lbfgs: L-BFGS with a strong-Wolfe line search (torch.optim.LBFGS), one line-searched step per
       iteration, on a fixed set of collocation points (no resampling during the stage).
"""
from __future__ import annotations

import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.optim.base import OPTIMIZERS, BaseOptimizer, as_floats
from crowd_pinn.pinn.losses import weighted_loss

__all__ = ["LBFGS", "Adam"]


@OPTIMIZERS.register("adam")
class Adam(BaseOptimizer):
    resample_ok = True  # stochastic method: fresh collocation points are welcome
    def __init__(self, params, weights, iterations, lr=1e-3, lr_final=None, betas=(0.9, 0.999), eps=1e-8,
                 param_lr=None, physical_params=(), problem=None):
        if float(lr) <= 0:
            raise ConfigError(f"optimizer.lr must be positive, got {lr}")
        physical = [p for p in physical_params]
        ids = {id(p) for p in physical}
        groups = [{"params": [p for p in params if id(p) not in ids], "lr": float(lr)}]
        if physical:
            groups.append({"params": physical, "lr": float(param_lr if param_lr is not None else lr)})
        self.opt = torch.optim.Adam(groups, betas=tuple(betas), eps=float(eps))
        self.weights = weights
        gamma = 1.0
        if lr_final is not None and int(iterations) > 0:
            gamma = (float(lr_final) / float(lr)) ** (1.0 / int(iterations))
        self.sched = torch.optim.lr_scheduler.ExponentialLR(self.opt, gamma)

    def step(self, closure):
        self.opt.zero_grad(set_to_none=True)
        loss, terms = weighted_loss(closure(), self.weights)
        loss.backward()
        self.opt.step()
        self.sched.step()
        return float(loss.detach()), as_floats(terms)

    def state_dict(self):
        return {"opt": self.opt.state_dict(), "sched": self.sched.state_dict()}

    def load_state_dict(self, s):
        self.opt.load_state_dict(s["opt"])
        self.sched.load_state_dict(s["sched"])


@OPTIMIZERS.register("lbfgs")
class LBFGS(BaseOptimizer):
    resample_ok = False  # curvature pairs and the line search need one fixed loss
    def __init__(self, params, weights, iterations, lr=1.0, history_size=50, max_iter=1, max_eval=None,
                 tolerance_grad=1e-12, tolerance_change=1e-15, physical_params=(), problem=None):
        # torch's default max_eval = 5/4 max_iter leaves the line search no evaluation at
        # max_iter = 1 (max_ls = max_eval - 1 = 0): allow 25 evaluations per iteration instead.
        max_eval = int(max_eval) if max_eval is not None else 25 * int(max_iter)
        self.opt = torch.optim.LBFGS(list(params) + list(physical_params), lr=float(lr), max_iter=int(max_iter),
                                     max_eval=max_eval,
                                     history_size=int(history_size), line_search_fn="strong_wolfe",
                                     tolerance_grad=float(tolerance_grad), tolerance_change=float(tolerance_change))
        self.weights = weights
        self.last = None
        self.scale = None

    def step(self, closure):
        # torch's L-BFGS skips curvature pairs with y.s <= 1e-10, an absolute threshold: on a loss
        # of 1e-4 every pair is skipped and it stalls. The loss is divided by its value at the start
        # of the stage, which leaves the minimizer unchanged and makes the threshold relative.
        def f():
            self.opt.zero_grad(set_to_none=True)
            loss, terms = weighted_loss(closure(), self.weights)
            if self.scale is None:
                self.scale = 1.0 / max(float(loss.detach()), 1e-30)
            (loss * self.scale).backward()
            self.last = (float(loss.detach()), as_floats(terms))
            return loss * self.scale

        self.opt.step(f)
        return self.last

    def state_dict(self):
        return {"opt": self.opt.state_dict(), "scale": self.scale}

    def load_state_dict(self, s):
        self.opt.load_state_dict(s["opt"])
        self.scale = s["scale"]
