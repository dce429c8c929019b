"""The measured-data forecast study (docs/real-data.md): for each 1.8 m HERMES corridor run, the
forecast table of crowd-pinn-forecast (baselines, Weidmann's LWR, the calibrated ladder) on the
held-out last quarter, for the steady window (the default data.frames) and for the whole run
(data.frames=null: filling and emptying included); then leave-one-run-out: the chosen model
calibrated on the six other runs forecasts the seventh from its own start state and boundary data.

    python benchmarks/forecast_study.py [--jobs 2] [--max-evaluations 4] [--out DIR] [--runs uo-050-180-180 ...]

Runs as at most two 1-thread processes (the cores are shared). Writes one JSON per run and
window, and table.md.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

RUNS = ["uo-180-180-070", "uo-180-180-095", "uo-050-180-180", "uo-060-180-180", "uo-070-180-180", "uo-145-180-180",
        "uo-180-180-180"]  # the longest first: two workers finish together
ROOT = Path(__file__).resolve().parents[1]


def settings():
    from omegaconf import OmegaConf
    cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "forecast.yaml").forecast)
    if os.environ.get("FORECAST_MAX_EVALUATIONS"):  # --max-evaluations, passed to the worker processes
        cfg["calibration"]["max_evaluations"] = int(os.environ["FORECAST_MAX_EVALUATIONS"])
    return cfg


def fields_of(run: str, frames, data_root: str):
    from omegaconf import OmegaConf
    from crowd_pinn.data.trajectories import to_dataset
    from crowd_pinn.forecast import GridFields
    d = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "data" / "hermes_corridor.yaml"))
    d.update(root=data_root, run=f"{run}.txt", frames=frames)
    f = GridFields.of(to_dataset(d), run)
    f.name = run
    return f


def one(job):
    import torch
    torch.set_num_threads(1)
    from crowd_pinn.forecast.study import best_baseline, ladder_specs, run_table
    run, window, data_root, out = job
    s = settings()
    frames = "steady" if window == "steady" else None
    t0 = time.time()
    f = fields_of(run, frames, data_root)
    split = f.split_index(s["heldout_share"])
    rows, chosen = run_table(f, split, ladder_specs(s["models"], s["start"]), s["exit"], s["calibration"], s["min_gain"])
    best = best_baseline(rows)
    rec = {"run": run, "window": window, "chosen": chosen, "best_baseline": best, "wall_s": time.time() - t0,
           "rows": [r.record(best) for r in rows]}
    (Path(out) / f"{run}_{window}.json").write_text(json.dumps(rec, indent=1))
    print(f"{run} {window}: chosen {chosen}, {time.time() - t0:.0f} s", flush=True)
    return rec


def transfer(job):
    """Leave-one-run-out: calibrate the named model on the other runs, forecast ``run``."""
    import torch
    torch.set_num_threads(1)
    from crowd_pinn.forecast.study import best_baseline, ladder_specs, run_table
    run, window, data_root, out, model = job
    s = settings()
    frames = "steady" if window == "steady" else None
    t0 = time.time()
    target = fields_of(run, frames, data_root)
    others = [fields_of(r, frames, data_root) for r in RUNS if r != run]
    split = target.split_index(s["heldout_share"])
    ends = [o.split_index(s["heldout_share"]) for o in others]
    spec = [sp for sp in ladder_specs(s["models"], s["start"]) if sp.name == model]
    rows, _ = run_table(target, split, spec, s["exit"], s["calibration"], 0.0, runs=others, ends=ends)
    best = best_baseline(rows)
    rec = {"run": run, "window": window, "model": model, "calibrated_on": [r for r in RUNS if r != run],
           "best_baseline": best, "wall_s": time.time() - t0, "rows": [r.record(best) for r in rows]}
    (Path(out) / f"{run}_{window}_transfer.json").write_text(json.dumps(rec, indent=1))
    print(f"{run} {window} transfer: {time.time() - t0:.0f} s", flush=True)
    return rec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "forecast"))
    ap.add_argument("--runs", nargs="*", default=RUNS)
    ap.add_argument("--windows", nargs="*", default=["steady", "full"])
    ap.add_argument("--max-evaluations", type=int, default=None, help="least-squares iterations (conf: 8)")
    ap.add_argument("--transfer", default="pressure", help="the ladder model for leave-one-run-out ('' skips it)")
    ap.add_argument("--data-root", default=os.environ.get("CROWD_PINN_REAL_DATA", str(
        ROOT.parent / "shared" / "data" / "real" / "hermes-2009-unidirectional-corridor")))
    a = ap.parse_args()
    if a.max_evaluations:
        os.environ["FORECAST_MAX_EVALUATIONS"] = str(a.max_evaluations)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    jobs = [(r, w, a.data_root, a.out) for w in a.windows for r in a.runs]
    with Pool(a.jobs) as pool:
        pool.map(one, jobs, chunksize=1)
        if a.transfer:
            pool.map(transfer, [(r, w, a.data_root, a.out, a.transfer) for w in a.windows[:1] for r in a.runs], chunksize=1)


if __name__ == "__main__":
    main()
