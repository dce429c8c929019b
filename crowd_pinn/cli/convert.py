"""crowd-pinn-convert: measured trajectories (a data=hermes_* config) to a data-set directory
(observations.csv, initial.csv, scenario.yaml), ready for ``crowd-pinn-train data=dataset``.

    crowd-pinn-convert data=hermes_corridor data.run=uo-300-300-200.txt data.box.x=[0,3.0] +out=DIR
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from crowd_pinn.data.dataset import write_dataset
from crowd_pinn.core.errors import run_cli
from crowd_pinn.data.sources import check_serves
from crowd_pinn.cli.entry import CONFIG_PATH
from crowd_pinn.data.trajectories import to_dataset

__all__ = ["hydra_main", "main"]

log = logging.getLogger("crowd_pinn")


def run(cfg: DictConfig) -> Path:
    d = OmegaConf.to_container(cfg.data, resolve=True)
    check_serves(d, "convert", "crowd-pinn-convert")
    out = Path(cfg.get("out") or "converted")
    ds = to_dataset(d)
    write_dataset(out, ds, command="crowd-pinn-convert")
    for n in ds.notes:
        log.info(n)
    log.info(f"wrote the data set to {out}")
    return out


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="convert")
def hydra_main(cfg: DictConfig):
    run_cli(run, cfg)



def main():
    """The console script (crowd_pinn.cli.commands), also for ``python -m crowd_pinn.cli.convert``."""
    from crowd_pinn.cli.commands import launch

    return launch("convert")

if __name__ == "__main__":
    main()
