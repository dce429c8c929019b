"""Can the box's fields tell an exit capacity from a fundamental diagram? On JuPedSim's bottleneck
scene (benchmarks/jupedsim_corridor.py: a 1.8 m corridor narrowing to 1.0 m 1 m past the box, its
discharge counted from the trajectories), for the steady window and for the whole run:

- the loop's base model (fundamental_diagram) calibrated from the configured start;
- the same with an exit capacity, from the configured start (the capacity at the exit sensor's
  flow, forecast/loop_fitter.py) and from the base fit's values;

each with its capacity against the counted truth and the share of the calibration cost it removes
(the loop keeps an effect only if it lowers the validation error by diagnosis.simulation.min_gain).

    python benchmarks/jupedsim_corridor.py --scenes bottleneck --phases simulate   # the trajectories
    python benchmarks/capacity_identifiability.py [--work DIR]

Writes benchmarks/results/loop/capacity_identifiability.json (one thread, a few minutes).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import jupedsim_corridor as scene  # noqa: E402  (benchmarks/jupedsim_corridor.py)

OUT = scene.OUT / "capacity_identifiability.json"


def fields_of(sqlite: Path, frames):
    """The scene's fields as the loop's data config reads them (jupedsim_corridor.loop_command)."""
    from omegaconf import OmegaConf
    from crowd_pinn.data.trajectories import to_dataset
    from crowd_pinn.forecast import GridFields
    d = OmegaConf.to_container(OmegaConf.load(scene.ROOT / "conf" / "data" / "hermes_corridor.yaml"))
    d.update(root=str(sqlite.parent), run=sqlite.name, format="jupedsim_sqlite", unit=None, fps=None,
             walking_direction="auto", walkable_area=None, box={"x": list(scene.BOX), "y": [0.0, scene.WIDTH]},
             slice_frames=scene.FPS // 4, frame_step=4, frames=frames)
    f = GridFields.of(to_dataset(d), sqlite.stem)
    f.name = sqlite.stem
    return f


def fit_row(label: str, fitter, effects: tuple, values: dict, exit: str, calibration: dict) -> dict:
    from crowd_pinn.forecast.calibrate import calibrate
    started = time.time()
    cal = calibrate(fitter.runs, fitter.fit_ends, fitter.spec(effects, values), exit=exit, **calibration)
    print(f"  {label}: " + ", ".join(f"{k} {v:.4g}" for k, v in cal.theta.items()) + f"; cost {cal.cost:.6g}", flush=True)
    return {"fit": label, "parameters": cal.theta, "cost": cal.cost, "at_bound": cal.at_bound, "converged": cal.converged,
            "simulations": cal.evaluations, "wall_s": time.time() - started}


def window_rows(f, exit: str, truth: float) -> dict:
    import torch
    from omegaconf import OmegaConf
    from crowd_pinn.forecast.loop_fitter import EXIT_CAPACITY, SimulationFitter
    from crowd_pinn.forecast.loop_run import base_spec
    torch.set_num_threads(1)
    s = OmegaConf.to_container(OmegaConf.load(scene.ROOT / "conf" / "forecast_settings" / "default.yaml"))
    fitter = SimulationFitter([f], [f.split_index(s["heldout_share"])], base_spec(s, "fundamental_diagram"),
                              s["calibration"], exit)
    base = fit_row("base", fitter, (), {}, exit, s["calibration"])
    rows = [base, fit_row("capacity, configured start", fitter, (EXIT_CAPACITY,), {}, exit, s["calibration"]),
            fit_row("capacity, from the base fit", fitter, (EXIT_CAPACITY,), base["parameters"], exit, s["calibration"])]
    for row in rows[1:]:
        row["cost_fall"] = 1.0 - row["cost"] / base["cost"]
        row["capacity_off"] = row["parameters"][EXIT_CAPACITY] / truth - 1.0
    return {"slices": int(f.values.shape[0]), "exit_flow_start": fitter.exit_flow(), "rows": rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "crowd_pinn_jupedsim")
    ap.add_argument("--exit", default="free", choices=["measured", "free"])
    a = ap.parse_args(argv)
    folder = a.work / "bottleneck"
    sqlite, truth = folder / "jupedsim-bottleneck.sqlite", json.loads((folder / "truth.json").read_text())
    if not sqlite.exists():
        raise SystemExit(f"{sqlite} is missing: run python benchmarks/jupedsim_corridor.py --scenes bottleneck "
                         f"--phases simulate --work {a.work}")
    want = truth["capacity_per_m_of_corridor"]
    record = {"scene": truth, "exit": a.exit, "truth_capacity": want, "windows": {}}
    for label, frames in (("steady", "steady"), ("whole run", None)):
        print(f"{label}:", flush=True)
        record["windows"][label] = window_rows(fields_of(sqlite, frames), a.exit, want)
    OUT.write_text(json.dumps(record, indent=1))
    print(OUT)


if __name__ == "__main__":
    main()
