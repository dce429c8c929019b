"""The loop on measured runs (docs/real-data.md, "The loop on measured data"): for each HERMES run,
``crowd-pinn-diagnose data=hermes_corridor data.run=RUN`` as a user runs it (the simulation
fitter: base model, score-test ranking, refits kept by the validation forecast's block-bootstrap
test, then the base and the final model forecasting the held-out last quarter beside the
baselines). Each run's diagnosis.json, diagnosis.md and loop_residual.png are copied to
benchmarks/results/loop/RUN/, and table.md and the page's LOOP block are written from them.

    python benchmarks/loop_study.py [--jobs 2] [--runs uo-050-180-180 ...] [--phases runs report]
    python benchmarks/loop_study.py --runs uo-300-300-200 --override data.box.x=[0,3.0] ...   # the 3.0 m run
    python benchmarks/loop_study.py --window full     # the whole run (data.frames=null): filling and emptying

``--window full`` runs each diagnosis on the whole run instead of the steady window; its records go to
benchmarks/results/loop/full/RUN/, its table to benchmarks/results/loop/full/table.md and the page's
LOOP_FULL block.

Runs as at most two 1-thread processes (forecast.workers=1 each: the cores are shared).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

ROOT = Path(__file__).resolve().parents[1]
RUNS = ["uo-180-180-070", "uo-180-180-095", "uo-145-180-180", "uo-180-180-180", "uo-050-180-180", "uo-060-180-180",
        "uo-070-180-180"]  # the longest first: two workers finish together
OUT = ROOT / "benchmarks" / "results" / "loop"
WINDOWS = {"steady": ([], OUT, "LOOP"), "full": (["data.frames=null"], OUT / "full", "LOOP_FULL")}
COPIED = ("diagnosis.json", "diagnosis.md", "loop_residual.png")
# the 3.0 m corridor: its box and walkable area (docs/real-data.md, "Adding an experiment")
WIDE = {"uo-300-300-200": ["data.box.x=[0,3.0]",
                           "data.walkable_area=[[4.0,-6.5],[4.0,-4],[3.0,-4],[3.0,4],[4.0,4],[4.0,8],[-1,8],[-1,4],"
                           "[0,4],[0,-4],[-1,-4],[-1,-6.5]]"]}


def command(run: str, work: Path, extra: list[str]) -> list[str]:
    exe = Path(sys.executable).parent / "crowd-pinn-diagnose"
    return [str(exe), "data=hermes_corridor", f"data.run={run}.txt", "forecast.workers=1", "forecast.threads=1",
            f"hydra.run.dir={work / 'out'}", f"tracking.uri=sqlite:///{work / 'mlflow.db'}", *WIDE.get(run, []), *extra]


def run_one(run: str, extra: list[str], scratch: Path, out: Path = OUT) -> tuple[str, float, int]:
    work = scratch / run
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env.setdefault("CROWD_PINN_REAL_DATA_DIR", str(ROOT.parent / "shared" / "data" / "real"))
    start = time.time()
    with open(work / "log.txt", "w") as log:
        rc = subprocess.run(command(run, work, extra), cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT).returncode
    wall = time.time() - start
    if rc == 0:
        target = out / run
        target.mkdir(parents=True, exist_ok=True)
        for name in COPIED:
            shutil.copy2(work / "out" / name, target / name)
    print(f"{run}: exit {rc} after {wall:.0f} s (log {work / 'log.txt'})", flush=True)
    return run, wall, rc


def ratio(r: dict, key: str) -> str:
    v = r.get(key)
    return "-" if v is None else f"{v:.2f}"


def measured_records(out: Path = OUT) -> list[Path]:
    """The measured runs' records in ``out`` (the JuPedSim scenes of jupedsim_corridor.py have their own table)."""
    return [p for p in sorted(out.glob("*/diagnosis.json")) if not p.parent.name.startswith("jupedsim-")]


def share(step: dict) -> str:
    return "n/a" if step["share"] is None else f"{step['share']:.0%}"


def report(out: Path = OUT) -> str:
    """table.md: per run, the kept effects, the steps with their reasons, and before → after."""
    lines = ["| run | kept | tried (score-test share; calibration cost fall; verdict) | unexplained | "
             "rho / best: before → after | vx / best: before → after | far rho: before → after | "
             "far vx: before → after | wall |",
             "|---|---|---|---|---|---|---|---|---|"]
    for path in measured_records(out):
        rec = json.loads(path.read_text())
        loop, ba = rec["loop"], rec["before_after"]
        tried = "; ".join(f"{s['effect']} ({share(s)}; {s['cost_fall']:.1%}; {'kept' if s['kept'] else 'rejected'})"
                          for s in loop["steps"])
        b, a = ba["before"], ba["after"]
        lines.append(f"| {rec['dataset']} | {', '.join(loop['kept']) or 'nothing'} | {tried or '-'} | "
                     f"{loop['unexplained_share']:.1%} | {ratio(b, 'ratio_rho')} → {ratio(a, 'ratio_rho')} | "
                     f"{ratio(b, 'ratio_vx')} → {ratio(a, 'ratio_vx')} | {ratio(b, 'ratio_far_rho')} → "
                     f"{ratio(a, 'ratio_far_rho')} | {ratio(b, 'ratio_far_vx')} → {ratio(a, 'ratio_far_vx')} | "
                     f"{rec['wall_s'] / 60:.0f} min |")
    reasons = []
    for path in measured_records(out):
        rec = json.loads(path.read_text())
        for s in rec["loop"]["steps"]:
            reasons.append(f"- {rec['dataset']}, round {s['round']}, + {s['effect']}: {s['why']}")
    return "\n".join(lines) + "\n\nWhy each trial was kept or rejected:\n\n" + "\n".join(reasons) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", default=RUNS)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--phases", nargs="+", default=["runs", "report"], choices=["runs", "report"])
    ap.add_argument("--override", nargs="*", default=[], help="further overrides for every run")
    ap.add_argument("--window", choices=sorted(WINDOWS), default="steady",
                    help="steady: the steady window (data.frames default); full: the whole run (data.frames=null)")
    args = ap.parse_args(argv)
    frames, out, block = WINDOWS[args.window]
    if "runs" in args.phases:
        scratch = Path(tempfile.mkdtemp(prefix="crowd_pinn_loop_"))
        with ThreadPoolExecutor(max(1, min(2, args.jobs))) as pool:
            done = list(pool.map(lambda r: run_one(r, [*frames, *args.override], scratch, out), args.runs))
        failed = [r for r, _, rc in done if rc]
        if failed:
            print(f"failed: {', '.join(failed)} (logs in {scratch})", file=sys.stderr)
    if "report" in args.phases:
        where = out.relative_to(ROOT)
        title = ("### The loop on each run (`python benchmarks/loop_study.py`; benchmarks/results/loop/)" if args.window == "steady"
                 else f"### The loop on each whole run (`python benchmarks/loop_study.py --window full`; {where}/)")
        text = (title + "\n\n"
                "Ratios: the forecast of the held-out last quarter over the best baseline on the same cells, by the "
                "base model (before) and the loop's final model (after), both recalibrated on the whole calibration "
                "window. Unexplained: the final model's calibration cost over the base model's.\n\n" + report(out))
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(text)
        replace_block(ROOT / "docs" / "real-data.md", block, text)
        print(text)


if __name__ == "__main__":
    main()
