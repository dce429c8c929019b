"""crowd-pinn-simulate: run the forward solver on a scenario config, write the data set, the
snapshots (snapshots.npz: t, x, y, rho, vx, vy on the cell centres) and a PNG of density snapshots. ``crowd-pinn-simulate data=illustration`` draws the paper's Fig. 1.

    crowd-pinn-simulate data=synthetic +out=DIR [+plot_times=[0,1,2,3]]
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from .dataset import write_dataset
from .errors import ConfigError, run_cli
from .plots import density_snapshots
from .simulate import generate_with_solution
from .train import CONF_DIR

log = logging.getLogger("crowd_pinn")


def run(cfg: DictConfig) -> Path:
    d = OmegaConf.to_container(cfg.data, resolve=True)
    if d.get("kind") != "synthetic":
        raise ConfigError("crowd-pinn-simulate needs a scenario config: use data=synthetic or data=illustration")
    out = Path(cfg.get("out") or "simulation")
    sim_cfg = {k: v for k, v in d.items() if k not in ("kind", "cache_dir", "heldout_fraction", "heldout_window")}
    ds, sol = generate_with_solution(sim_cfg)
    write_dataset(out, ds)
    for n in ds.notes:
        log.warning(n)
    X, Y = sol.grid.centres()
    np.savez_compressed(out / "snapshots.npz", t=sol.times, x=X, y=Y, rho=sol.states[:, 0], vx=sol.states[:, 1],
                        vy=sol.states[:, 2], solid=sol.solid, outflow=sol.outflow)
    t0, t1 = sim_cfg["domain"]["t"]
    times = cfg.get("plot_times") or list(np.linspace(t0, t1, 4))
    nx, ny = sim_cfg["grid"]
    visc = float(sim_cfg.get("viscosity", 0.0))
    title = (f"{sim_cfg['name']}: {nx}x{ny} cells, " + (f"declared viscosity mu = {visc:g} m^2/s" if visc > 0
             else "no viscosity") + f"; rho range [{sol.rho_min:.2f}, {sol.rho_max:.2f}]")
    density_snapshots(sol, times, out / "density_snapshots.png", title)
    log.info(f"wrote the data set and density_snapshots.png to {out}")
    return out


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(cfg: DictConfig):
    run_cli(run, cfg)


if __name__ == "__main__":
    main()
