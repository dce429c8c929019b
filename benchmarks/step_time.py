"""Seconds per training iteration: the naive PyTorch baseline against crowd_pinn's step, same
process, same data, same thread count. Prints ratios (absolute seconds on shared machines are noise).

    python benchmarks/step_time.py [--threads 1] [--iters 200]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from crowd_pinn.pinn.networks import MLP
from crowd_pinn.model import CrowdModel
from crowd_pinn.pinn.problem import PinnProblem
from crowd_pinn.pinn.samplers import BoxSampler
from crowd_pinn.optim import Adam

DOMAIN = {"x": (0.0, 20.0), "y": (0.0, 10.0), "t": (0.0, 3.0)}
BOUNDS = dict(x_min="open", x_max="open", y_min="wall", y_max="wall")


def _data(n, rng):
    t = rng.uniform(0, 3, n); x = rng.uniform(0, 20, n); y = rng.uniform(0, 10, n)
    return np.stack([t, x, y, 0.3 + 0.1 * np.sin(x), np.ones(n), 0.1 * np.cos(y)], 1)


def naive_step_fn(obs, n_col, rng):
    """The common style: nn.Sequential on normalized inputs, autograd.grad(create_graph=True)."""
    lo, hi = torch.tensor([0.0, 0.0, 0.0]), torch.tensor([20.0, 10.0, 3.0])
    net = nn.Sequential(nn.Linear(3, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(),
                        nn.Linear(64, 3))
    la, lc = nn.Parameter(torch.tensor(np.log(0.5), dtype=torch.float32)), nn.Parameter(torch.tensor(np.log(0.5), dtype=torch.float32))
    opt = torch.optim.Adam(list(net.parameters()) + [la, lc], lr=1e-3)
    Xo = torch.tensor(obs[:, [1, 2, 0]], dtype=torch.float32); Uo = torch.tensor(obs[:, 3:], dtype=torch.float32)
    Xc = torch.tensor(rng.uniform([0, 0, 0], [20, 10, 3], (n_col, 3)), dtype=torch.float32)
    f = lambda X: net(2 * (X - lo) / (hi - lo) - 1)

    def step():
        opt.zero_grad()
        X = Xc.clone().requires_grad_(True)
        u = f(X)
        g = [torch.autograd.grad(u[:, i].sum(), X, create_graph=True)[0] for i in range(3)]
        rho, vx, vy = u[:, 0], u[:, 1], u[:, 2]
        a, c = la.exp(), lc.exp()
        ve = 1.4 * (1 - torch.exp(-c * (1 - rho.clamp(1e-3, 1)) / rho.clamp(1e-3, 1)))
        f1 = g[0][:, 2] + g[0][:, 0] * vx + rho * g[1][:, 0] + g[0][:, 1] * vy + rho * g[2][:, 1]
        f2 = g[1][:, 2] + vx * g[1][:, 0] + vy * g[1][:, 1] - a * (ve - vx)
        f3 = g[2][:, 2] + vx * g[2][:, 0] + vy * g[2][:, 1] + a * vy
        loss = (f(Xo) - Uo).pow(2).mean() + f1.pow(2).mean() + f2.pow(2).mean() + f3.pow(2).mean()
        loss.backward()
        opt.step()
    return step


def ours_step_fn(obs, n_col, seed):
    init = obs[obs[:, 0] < 0.05]
    net = MLP([0, 0, 0], [20, 10, 3])
    prob = PinnProblem(net, CrowdModel(1.4, (1.0, 0.0)), obs, init, BoxSampler("uniform", n_col, seed=seed),
                       DOMAIN, BOUNDS, {}, {"alpha": 0.5, "c": 0.5})
    opt = Adam(list(net.parameters()), prob.weights, 1000, physical_params=list(prob.raw.values()))

    def step():
        opt.step(prob.residuals)
    return step


def timeit(step, iters):
    for _ in range(10):
        step()
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(iters):
        step()
    return (time.perf_counter() - t0) / iters, (time.process_time() - c0) / iters


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=200)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(0)
    obs = _data(10_000, rng)
    base, base_cpu = timeit(naive_step_fn(obs, 1024, rng), a.iters)
    ours, ours_cpu = timeit(ours_step_fn(obs, 1024, 0), a.iters)
    print(f"threads={a.threads}  naive: {base * 1e3:.2f} ms/it (cpu/wall {base_cpu / base:.2f})")
    print(f"crowd_pinn (forward-mode jet, + IC and BC terms): {ours * 1e3:.2f} ms/it (cpu/wall {ours_cpu / ours:.2f})"
          f"  speed-up x{base / ours:.2f}")


if __name__ == "__main__":
    main()
