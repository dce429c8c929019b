"""The one writer of what a run leaves beside itself: result.json (or diagnosis.json),
history.csv and the figures of a fit. Commands call these; none writes those files itself."""
from __future__ import annotations

import json
from pathlib import Path

from crowd_pinn.reporting import plots

__all__ = ["fit_figures", "write_history", "write_json"]


def write_json(path: Path, record: dict) -> Path:
    path.write_text(json.dumps(record, indent=2))
    return path


def write_history(path: Path, rows: list[dict]) -> Path:
    """The logged rows as CSV, with the last row's columns (every row has them after the first
    log; a missing value is left empty)."""
    keys = list(rows[-1])
    with open(path, "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(str(r.get(k, "")) for k in keys) + "\n")
    return path


def fit_figures(out_dir: Path, history, problem, data, values: dict) -> list[Path]:
    """Convergence of the parameters, the identified fundamental diagram over the data, the initial
    density against the fit, and the last collocation sets of an adaptive sampler."""
    sc = data.dataset.scenario
    figs = [plots.convergence(history, sc.truth, out_dir / "convergence.png", tuple(values)),
            plots.fundamental_diagram(values, sc.truth, sc.v_max, out_dir / "fundamental_diagram.png", data.train,
                                      sc.rho_max),
            plots.initial_density(data.initial, problem.predict(data.initial[:, :3]), out_dir / "initial_density.png")]
    snaps = getattr(problem.sampler, "snapshots", None)  # adaptive samplers keep their last sets
    if snaps:
        figs.append(plots.collocation_snapshots(snaps, sc.domain, out_dir / "collocation_points.png"))
    return figs
