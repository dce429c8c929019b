"""The data floor (an oracle): is the reference data set consistent with the model it claims, and
how well could any optimizer identify (alpha, c) from it? A check independent of the PINN: central finite differences of the solver's snapshots give
v_t + (v . grad) v and f1 = rho_t + div(rho v); a nonlinear least-squares fit of
v_t + (v . grad) v = alpha (v_e(rho; c) v0 - v) over all interior cells then recovers (alpha, c).
A fit far from the truth would mean the data (not the PINN) carry a bias; its error is the floor
below which no optimizer of the PINN can be trusted to go. The source term is the one of
crowd_pinn.model.physics.CrowdModel (physics written once).

    python benchmarks/data_consistency.py [--grid 200 100] [--snapshot-dt 0.05]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from scipy.optimize import least_squares

from crowd_pinn.model import CrowdModel
from crowd_pinn.data.synthetic import simulate

CONF = Path(__file__).resolve().parents[1] / "conf" / "data" / "synthetic.yaml"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, nargs=2, default=None)
    ap.add_argument("--snapshot-dt", type=float, default=None, help="snapshot spacing (default: the scenario's)")
    a = ap.parse_args()
    cfg = OmegaConf.to_container(OmegaConf.load(CONF))
    if a.snapshot_dt:
        cfg["snapshot_dt"] = a.snapshot_dt
    nx, ny = a.grid or cfg["grid"]
    sc, sol = simulate(cfg, nx, ny)
    S, dt, dx, dy = sol.states, sol.times[1] - sol.times[0], sol.grid.dx, sol.grid.dy
    rho, vx, vy = S[:, 0], S[:, 1], S[:, 2]
    d_t = lambda f: (f[2:] - f[:-2]) / (2 * dt)
    d_x = lambda f: (f[:, :, 2:] - f[:, :, :-2]) / (2 * dx)
    d_y = lambda f: (f[:, 2:, :] - f[:, :-2, :]) / (2 * dy)
    inner = (slice(1, -1), slice(1, -1), slice(1, -1))
    adv = lambda f: d_t(f)[:, 1:-1, 1:-1] + vx[inner] * d_x(f)[1:-1, 1:-1, :] + vy[inner] * d_y(f)[1:-1, :, 1:-1]
    ax, ay = adv(vx).ravel(), adv(vy).ravel()
    f1 = d_t(rho)[:, 1:-1, 1:-1] + d_x(rho * vx)[1:-1, 1:-1, :] + d_y(rho * vy)[1:-1, :, 1:-1]
    r, u, w = (torch.from_numpy(f[inner].ravel()) for f in (rho, vx, vy))
    X, Y = (torch.from_numpy(np.broadcast_to(g[1:-1, 1:-1], rho[inner].shape).ravel().copy()) for g in sol.grid.centres())
    model = CrowdModel(sc.v_max, tuple(sc.v0))

    def residual(p):
        with torch.no_grad():
            pp = {"alpha": torch.tensor(p[0]), "c": torch.tensor(p[1])}
            sx, sy = model.source(model.fields(r, u, w, X, Y, pp), pp)
        return np.concatenate([ax - sx.numpy(), ay - sy.numpy()])

    fit = least_squares(residual, [1.0, 1.0])
    truth = sc.truth
    print(f"grid {nx}x{ny}, snapshots every {dt:.3g} s: alpha = {fit.x[0]:.5f} ({100 * abs(fit.x[0] / truth['alpha'] - 1):.3f} %), "
          f"c = {fit.x[1]:.5f} ({100 * abs(fit.x[1] / truth['c'] - 1):.3f} %); "
          f"RMS f1 = {np.sqrt(np.mean(f1 ** 2)):.2e}, RMS f2 at the truth = "
          f"{np.sqrt(np.mean(residual([truth['alpha'], truth['c']]) ** 2)):.2e}")


if __name__ == "__main__":
    main()
