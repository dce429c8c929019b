"""One run's default forecast table, timed: ``crowd-pinn-forecast`` run back to back on the same
machine under each calibration setting (today's default: the exact Jacobian, the structured
Gauss–Newton fit to convergence, two processes; the earlier default: forward differences with the
fit cut at 8 evaluations, one process) and, with ``--earlier DIR``, today's default command run
by the code of another checkout (an earlier commit: ``git worktree add DIR COMMIT``), each in its
own run folder and MLflow store. Records per setting the wall seconds, and per calibrated row its
convergence, simulations, parameters at a bound and held-out ratios, and the chosen model's values
against their own 90 % block-bootstrap intervals.

    python benchmarks/forecast_speed.py [--run uo-050-180-180] [--earlier DIR] [--out benchmarks/results/forecast_speed.json]

Writes docs/real-data.md's FORECAST_SPEED block.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

__all__ = ["SETTINGS", "measure", "table"]

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
# the shared measured runs beside the checkout, unless the user's environment names them
ENV = {**os.environ, "CROWD_PINN_REAL_DATA_DIR": os.environ.get("CROWD_PINN_REAL_DATA_DIR",
                                                              str(ROOT.parent / "shared" / "data" / "real"))}
SETTINGS = {
    "exact, structured Gauss–Newton, 2 processes (default)": [],
    "2-point, 8 evaluations, 1 process (earlier default)": ["forecast.calibration.jacobian=2-point",
                                                            "forecast.calibration.max_evaluations=8",
                                                            "forecast.workers=1"],
}


def table_rows(record: dict) -> list[dict]:
    keep = ("name", "converged", "stop", "evaluations", "optimality", "at_bound", "calibration_cost", "ratio_rho",
            "ratio_vx", "kept")
    return [{k: r.get(k) for k in keep} for r in record["rows"] if r.get("kind") == "calibrated"]


def chosen_inside(record: dict) -> dict:
    """{parameter: {value, low, high, inside}}: the chosen model's values against their own 90 %
    block-bootstrap intervals."""
    row = next((r for r in record["rows"] if r["name"] == record.get("chosen")), None)
    spans = record.get("intervals") or {}
    if row is None:
        return {}
    return {k: {"value": v, "low": spans[k]["low"], "high": spans[k]["high"],
                "inside": spans[k]["low"] <= v <= spans[k]["high"]} for k, v in row["parameters"].items() if k in spans}


def commit_of(checkout: Path) -> str:
    return subprocess.run(["git", "-C", str(checkout), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()


def measure(run: str, earlier: Path | None = None) -> dict:
    """Each setting's table, in turn; ``earlier``: also the default command on that checkout's code."""
    out = {"run": run, "threads": 1, "settings": {}}
    settings = {label: (overrides, ENV) for label, overrides in SETTINGS.items()}
    if earlier is not None:
        label = f"the same default command on the code of {commit_of(earlier)}"
        settings[label] = ([], {**ENV, "PYTHONPATH": str(Path(earlier).resolve())})
        out["earlier_commit"] = commit_of(earlier)
    for label, (overrides, env) in settings.items():
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "run"
            args = [str(BIN / "crowd-pinn-forecast"), "data=hermes_corridor", f"data.run={run}.txt",
                    f"hydra.run.dir={folder}", f"tracking.uri=sqlite:///{Path(tmp) / 'mlflow.db'}", *overrides]
            t0 = time.perf_counter()
            done = subprocess.run(args, cwd=tmp, capture_output=True, text=True, env=env)
            wall = time.perf_counter() - t0
            if done.returncode != 0:
                raise SystemExit(f"{label}: crowd-pinn-forecast failed:\n{done.stderr[-3000:]}")
            record = json.loads((folder / "forecast.json").read_text())
        out["settings"][label] = {"overrides": overrides, "wall_s": round(wall, 1), "chosen": record.get("chosen"),
                                  "rows": table_rows(record), "intervals": chosen_inside(record)}
        print(f"{label}: {wall:.0f} s, chosen {record.get('chosen')}", flush=True)
    return out


def table(result: dict) -> str:
    """The block: per setting its wall time, the rows converged, the chosen model's held-out ratios
    and how many of its values lie inside their own intervals; then each calibrated row."""
    lines = [f"One default table of `{result['run']}` per setting, back to back on one machine, at "
             f"{result['threads']} thread:", "",
             "| setting | wall s | rows converged | chosen | rho / vx ratio (chosen) | chosen values inside their 90 % interval |",
             "|---|---|---|---|---|---|"]
    for label, s in result["settings"].items():
        chosen = next((r for r in s["rows"] if r["name"] == s["chosen"]), None)
        ratios = f"{chosen['ratio_rho']:.3f} / {chosen['ratio_vx']:.3f}" if chosen else "-"
        inside = s.get("intervals") or {}
        lines.append(f"| {label} | {s['wall_s']:.0f} | {sum(bool(r['converged']) for r in s['rows'])} of {len(s['rows'])} "
                     f"| {s['chosen']} | {ratios} | {sum(v['inside'] for v in inside.values())} of {len(inside)} |")
    lines += ["", "| setting | row | fit | simulations | gradient | at a bound | cost |", "|---|---|---|---|---|---|---|"]
    for label, s in result["settings"].items():
        for r in s["rows"]:
            lines.append(f"| {label} | {r['name']} | {'converged' if r['converged'] else 'NOT converged'}: {r['stop']} "
                         f"| {r['evaluations']} | {r['optimality']:.2g} | {', '.join(r['at_bound']) or '-'} "
                         f"| {r['calibration_cost']:.5f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="uo-050-180-180")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "forecast_speed.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "real-data.md")
    ap.add_argument("--earlier", type=Path, default=None, help="a checkout of an earlier commit: its code runs the default too")
    a = ap.parse_args(argv)
    result = measure(a.run, a.earlier)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(a.out)
    print(f"wrote {a.out}")
    replace_block(a.docs, "FORECAST_SPEED", table(result))


if __name__ == "__main__":
    main()
