"""The PINN's own extrapolation as a forecast row: the network of a crowd-pinn-train run on the
same data, evaluated on the held-out grid. It forecasts by extrapolating its fit in time, not by
simulating the identified model, so it is reported as a row of its own."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.forecast.fields import GridFields

__all__ = ["pinn_extrapolation"]


def pinn_extrapolation(run_dir, fields: GridFields, split: int) -> np.ndarray:
    """(L + 1, 3, ny, nx) from the network of the train run in ``run_dir`` (config.yaml and
    checkpoint.pt), which must have held out the forecast window (data.heldout_window)."""
    from crowd_pinn.training import checkpoint as ckpt
    from crowd_pinn.training.build import build_problem, load_data

    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file() or not (run_dir / "checkpoint.pt").is_file():
        raise ConfigError(f"forecast.pinn_run={run_dir}: needs the config.yaml and checkpoint.pt of a crowd-pinn-train "
                          "run (trainer.checkpoint_every > 0 writes the checkpoint)")
    config = yaml.safe_load((run_dir / "config.yaml").read_text(encoding="utf-8"))
    t_split, t_end = float(fields.times[split]), float(fields.times[-1])
    window = config.get("data", {}).get("heldout_window")
    if not window or float(window[0]) > t_split + 1e-9 or float(window[1]) < t_end - 1e-9:
        raise ConfigError(f"forecast.pinn_run={run_dir}: that run trained on the forecast window (its "
                          f"data.heldout_window is {window}); train it with data.heldout_window=[{t_split:.3f},{t_end + 1:.3f}]")
    seed = int(config["trainer"]["seed"])
    problem = build_problem(config, load_data(config, seed), seed)
    problem.net.load_state_dict(ckpt.load(run_dir / "checkpoint.pt")["net"])
    T, Y, X = np.meshgrid(fields.times[split - 1:], fields.y, fields.x, indexing="ij")
    u = problem.predict(np.column_stack([T.ravel(), X.ravel(), Y.ravel()]))
    return u.reshape(T.shape + (3,)).transpose(0, 3, 1, 2)
