"""How faithfully does a fitted network carry lap v? An independent check of the viscosity fits:
the data set's scenario is simulated again with the finite-volume solver, and at the interior
cells of its snapshots the network's Laplacian (automatic differentiation, the PDE residual's
own ``pde_jet``) is regressed on the solver's (central differences):

    slope_k = sum(lap_net v_k * lap_true v_k) / sum(lap_true v_k ^ 2),   k in {x, y}.

A slope below 1 means the network is smoother than the data. Where mu lap v is what the fit has to
reproduce, mu_fit * slope ~ mu_true, so a slope of 0.965 alone makes mu about 3.6 % too large.

    python benchmarks/lap_fidelity.py RUN_DIR [--fit augmented] [--every 0.5]

RUN_DIR is a diagnosis's run directory (or any folder whose FIT/ holds config.yaml and net.pt).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import yaml

from crowd_pinn.data.synthetic import simulate
from crowd_pinn.diagnosis.attribution import evaluate_state
from crowd_pinn.training.build import build_problem, load_data


def fitted_network(folder: Path):
    """(config, network) of the fit saved in ``folder`` (config.yaml and net.pt)."""
    config = yaml.safe_load((folder / "config.yaml").read_text())
    seed = config["trainer"]["seed"]
    problem = build_problem(config, load_data(config, seed), seed)
    problem.net.load_state_dict(torch.load(folder / "net.pt", weights_only=True)["net"])
    return config, problem.net


def central_laplacian(field: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """lap f at the interior cells of a (ny, nx) field, second-order central differences."""
    return ((field[1:-1, 2:] - 2 * field[1:-1, 1:-1] + field[1:-1, :-2]) / dx ** 2
            + (field[2:, 1:-1] - 2 * field[1:-1, 1:-1] + field[:-2, 1:-1]) / dy ** 2)


def laplacian_pairs(config: dict, net, every: float):
    """[(t, true (n, 2), network (n, 2))] of (lap vx, lap vy) at the interior cells of each inner snapshot."""
    nx, ny = config["data"]["grid"]
    _, sol = simulate({**config["data"], "snapshot_dt": every}, nx, ny)
    grid = sol.grid
    X, Y = np.meshgrid(grid.x[0] + grid.dx * (np.arange(nx) + 0.5), grid.y[0] + grid.dy * (np.arange(ny) + 0.5))
    inner = np.column_stack([X[1:-1, 1:-1].ravel(), Y[1:-1, 1:-1].ravel()])
    pairs = []
    for t, state in zip(sol.times[1:-1], sol.states[1:-1]):
        true = np.column_stack([central_laplacian(state[k], grid.dx, grid.dy).ravel() for k in (1, 2)])
        points = np.column_stack([inner, np.full(len(inner), t)])
        pairs.append((float(t), true, evaluate_state(net, points).lap.numpy()))
    return pairs


def slope(network: np.ndarray, true: np.ndarray) -> float:
    return float((network * true).sum() / (true ** 2).sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--fit", default="augmented", help="the fit's folder in RUN (augmented, base, control, ...)")
    ap.add_argument("--every", type=float, default=0.5, help="seconds between the snapshots compared")
    a = ap.parse_args()
    config, net = fitted_network(a.run / a.fit)
    pairs = laplacian_pairs(config, net, a.every)
    true = np.concatenate([p[1] for p in pairs])
    network = np.concatenate([p[2] for p in pairs])
    for k, name in enumerate(("lap vx", "lap vy")):
        print(f"{name}: slope network/true {slope(network[:, k], true[:, k]):.4f}, "
              f"correlation {np.corrcoef(network[:, k], true[:, k])[0, 1]:.4f}, "
              f"RMS true {np.sqrt((true[:, k] ** 2).mean()):.4g}, network {np.sqrt((network[:, k] ** 2).mean()):.4g}")
    for t, tr, nw in pairs:
        print(f"  t = {t:.2f} s: slope vx {slope(nw[:, 0], tr[:, 0]):.4f}, vy {slope(nw[:, 1], tr[:, 1]):.4f}")
    fitted = json.loads((a.run / a.fit / "result.json").read_text())["params"] if (a.run / a.fit / "result.json").exists() else {}
    truth = config["data"].get("truth", {})
    for name in sorted(set(fitted) & set(truth)):
        print(f"{name}: fitted {fitted[name]:.6g}, truth {truth[name]:.6g} ({100 * (fitted[name] / truth[name] - 1):+.2f} %)")


if __name__ == "__main__":
    main()
