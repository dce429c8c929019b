"""Where a converged fit stops along a flat valley: the chosen model of each run's forecast table
(benchmarks/results/forecast/RUN_steady.json), fitted again from its recorded values at ever
tighter cost tolerances (forecast.calibration.ftol), with the distance each value moves beside
its 90 % block-bootstrap interval. A value that moves by a sizeable share of its interval's width
while the cost changes by less than ftol of itself lies on a valley floor, where the stop, not
the data, sets it.

    python benchmarks/valley_stop.py [--runs uo-060-180-180 ...] [--ftol 1e-6 1e-9 1e-12]

Writes benchmarks/results/forecast/valley_stop.json (one thread; about a minute per run and tolerance).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import forecast_study as study  # noqa: E402  (benchmarks/forecast_study.py)

RESULTS = study.ROOT / "benchmarks" / "results" / "forecast"


def refits(run: str, tolerances: list[float], data_root: str) -> dict:
    """The chosen model of ``run``'s table fitted again from its recorded values at each tolerance."""
    from crowd_pinn.forecast.calibrate import ModelSpec, calibrate
    rec = json.loads((RESULTS / f"{run}_steady.json").read_text())
    row = next(r for r in rec["rows"] if r["name"] == rec["chosen"])
    s, f, split, _ = study.start(run, "steady", data_root)
    spec = ModelSpec(row["name"], row["first_order"], tuple(row["effects"]), tuple(row["parameters"]),
                     {**s["start"], **row["parameters"]})
    out = {"run": run, "model": row["name"], "table": {"parameters": row["parameters"], "cost": row["calibration_cost"],
                                                      "optimality": row["optimality"]},
           "intervals": rec.get("intervals", {}), "refits": []}
    for ftol in tolerances:
        started = time.time()
        cal = calibrate([f], [split], spec, exit=s["exit"], **{**s["calibration"], "ftol": ftol, "max_evaluations": 100})
        spans = out["intervals"]
        out["refits"].append({
            "ftol": ftol, "parameters": cal.theta, "cost": cal.cost, "cost_change": cal.cost / row["calibration_cost"] - 1.0,
            "simulations": cal.evaluations, "stop": cal.stop, "converged": cal.converged, "optimality": cal.optimality,
            "inside_interval": {k: spans[k]["low"] <= v <= spans[k]["high"] for k, v in cal.theta.items() if k in spans},
            "move_over_width": {k: (v - row["parameters"][k]) / (spans[k]["high"] - spans[k]["low"])
                                for k, v in cal.theta.items() if k in spans and spans[k]["high"] > spans[k]["low"]},
            "wall_s": time.time() - started})
        print(f"{run} ftol {ftol:g}: " + ", ".join(f"{k} {v:.5g}" for k, v in cal.theta.items())
              + f", cost {cal.cost:.10g} ({cal.stop}, {cal.evaluations} simulations)", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", default=study.RUNS)
    ap.add_argument("--ftol", nargs="+", type=float, default=[1e-6, 1e-9, 1e-12])
    ap.add_argument("--data-root", default=str(study.ROOT.parent / "shared" / "data" / "real" /
                                               "hermes-2009-unidirectional-corridor"))
    a = ap.parse_args(argv)
    records = [refits(run, a.ftol, a.data_root) for run in a.runs]
    (RESULTS / "valley_stop.json").write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
