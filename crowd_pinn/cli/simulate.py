"""crowd-pinn-simulate: run the forward solver on a scenario config and write, to ``+out`` (default
``simulation/``), the data set (observations.csv, heldout.csv, initial.csv, scenario.yaml), the
solution on the cell centres every ``+snapshot_every`` seconds (snapshots.npz: t, x, y, rho, vx, vy
in float32, solid, outflow; 0.1 s by default, 3.9 MB for the reference scenario) and a PNG of
density snapshots. ``crowd-pinn-simulate data=illustration`` draws the paper's Fig. 1.

    crowd-pinn-simulate data=synthetic +out=DIR [+plot_times=[0,1,2,3]] [+snapshot_every=0.5]

``+out`` must be a new or empty directory, or one an earlier crowd_pinn command wrote (it has a
``.crowd_pinn-manifest.json``): only the files listed there are ever replaced.
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from crowd_pinn.core.config_checks import positive_float
from crowd_pinn.data.dataset import write_dataset
from crowd_pinn.core.errors import run_cli
from crowd_pinn.data.sources import check_serves
from crowd_pinn.core.owned_dir import check_writable
from crowd_pinn.reporting.plots import density_snapshots
from crowd_pinn.core.runtime import busy_cores, configure, default_threads
from crowd_pinn.data.synthetic import generate_with_solution
from crowd_pinn.cli.entry import CONFIG_PATH

__all__ = ["hydra_main", "main", "snapshot_writer"]

log = logging.getLogger("crowd_pinn")


def snapshot_writer(sol, every: float):
    """Writes the solution every ``every`` seconds (at least the solver's own snapshots) in float32:
    the solver keeps a snapshot per data time step (0.01 s), 144 MB in float64 for the reference."""
    stride = max(1, int(round(every / max(float(np.diff(sol.times).mean()), 1e-12)))) if len(sol.times) > 1 else 1
    keep = np.unique(np.r_[np.arange(0, len(sol.times), stride), len(sol.times) - 1])
    X, Y = sol.grid.centres()
    states = sol.states[keep].astype(np.float32)

    def write(path: Path):
        np.savez_compressed(path, t=sol.times[keep], x=X, y=Y, rho=states[:, 0], vx=states[:, 1], vy=states[:, 2],
                            solid=sol.solid, outflow=sol.outflow[keep])
    return write


def run(cfg: DictConfig) -> Path:
    d = OmegaConf.to_container(cfg.data, resolve=True)
    check_serves(d, "simulate", "crowd-pinn-simulate")
    out = check_writable(cfg.get("out") or "simulation")  # refused before the (long) solve, not after
    every = positive_float(cfg.get("snapshot_every", 0.1), "+snapshot_every")
    configure(default_threads(busy=busy_cores()), "tuned")
    sim_cfg = {k: v for k, v in d.items() if k not in ("kind", "cache_dir", "heldout_fraction", "heldout_window")}
    ds, sol = generate_with_solution(sim_cfg)
    for n in ds.notes:
        log.warning(n)
    t0, t1 = sim_cfg["domain"]["t"]
    times = cfg.get("plot_times") or list(np.linspace(t0, t1, 4))
    nx, ny = sim_cfg["grid"]
    visc = float(sim_cfg.get("viscosity", 0.0))
    title = (f"{sim_cfg['name']}: {nx}x{ny} cells, " + (f"declared viscosity mu = {visc:g} m^2/s" if visc > 0
             else "no viscosity") + f"; rho range [{sol.rho_min:.2f}, {sol.rho_max:.2f}]")
    extra = {"snapshots.npz": snapshot_writer(sol, every),
             "density_snapshots.png": lambda p: density_snapshots(sol, times, p, title)}
    write_dataset(out, ds, extra=extra, command="crowd-pinn-simulate")
    log.info(f"wrote the data set, snapshots.npz and density_snapshots.png to {out}")
    return out


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="simulate")
def hydra_main(cfg: DictConfig):
    run_cli(run, cfg)



def main():
    """The console script (crowd_pinn.cli.commands), also for ``python -m crowd_pinn.cli.simulate``."""
    from crowd_pinn.cli.commands import launch

    return launch("simulate")

if __name__ == "__main__":
    main()
