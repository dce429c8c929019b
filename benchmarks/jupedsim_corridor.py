"""Synthetic checks of the loop on trajectories of a microscopic simulator (JuPedSim, on PyPI:
``pip install ".[jupedsim]"``; not a dependency of the package itself): a 1.8 m corridor walked along +x by a
crowd released from a reservoir upstream, seen through the box x = -4 ... 4 m with door sensors at
its two ends, as a HERMES run is.

Scenes (--scenes):
    bottleneck   the corridor narrows to ``--exit-width`` (1.0 m) at x = 5 m, 1 m past the box: a
                 queue backs up into the box, and the flow through the box's exit face is held
                 at the bottleneck's capacity. The truth the loop must find within 10 %: the
                 bottleneck's steady flow, counted from the trajectories (each walker's crossing
                 of x = 5 m, over the central half of the crossings: the queue's discharge), per
                 metre of the corridor's width (the model's exit capacity is a flux per metre
                 of the face it limits).
    plain        no narrowing: nothing may be added.

    python benchmarks/jupedsim_corridor.py [--scenes bottleneck plain] [--phases simulate loop report]

The JuPedSim files and the loop's run folders stay in --work (default: a folder in the temp dir);
the loop's records are copied to benchmarks/results/loop/jupedsim-SCENE/ and table.md is written.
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
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "loop"
WIDTH, BOX = 1.8, (-4.0, 4.0)
NARROWING_AT = 5.0      # m: where the bottleneck starts (1 m past the box's exit face)
FPS, DT = 20, 0.01      # trajectory frames per second; JuPedSim's time step (s)
COPIED = ("diagnosis.json", "diagnosis.md", "loop_residual.png")


def geometry(scene: str, exit_width: float):
    """The walkable area: a long reservoir corridor upstream, the box, and either the bottleneck
    or the corridor going on at full width; and the exit polygon at the far end."""
    from shapely.geometry import Polygon, box
    from shapely.ops import unary_union

    corridor = box(-70.0, 0.0, NARROWING_AT, WIDTH)
    if scene == "bottleneck":
        lo = (WIDTH - exit_width) / 2
        downstream = box(NARROWING_AT - 1e-9, lo, NARROWING_AT + 3.0, lo + exit_width)
    else:
        lo, downstream = 0.0, box(NARROWING_AT - 1e-9, 0.0, NARROWING_AT + 3.0, WIDTH)
    area = unary_union([corridor, downstream])
    if not isinstance(area, Polygon):
        raise SystemExit("the walkable area is not one polygon")
    end = NARROWING_AT + 3.0
    width = exit_width if scene == "bottleneck" else WIDTH
    exit_polygon = [(end - 0.5, lo), (end, lo), (end, lo + width), (end - 0.5, lo + width)]
    return area, exit_polygon


def simulate(scene: str, path: Path, agents: int, exit_width: float, seed: int) -> dict:
    """JuPedSim's collision-free speed model; returns the bottleneck's hand-counted flow."""
    import jupedsim as jps
    from shapely.geometry import box

    area, exit_polygon = geometry(scene, exit_width)
    writer = jps.SqliteTrajectoryWriter(output_file=path, every_nth_frame=int(round(1 / (FPS * DT))))
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=area, dt=DT, trajectory_writer=writer)
    exit_id = sim.add_exit_stage(exit_polygon)
    journey = sim.add_journey(jps.JourneyDescription([exit_id]))
    reservoir = box(-68.0, 0.0, BOX[0] - 1.0, WIDTH)
    rng = np.random.default_rng(seed)
    for position in jps.distribute_by_number(polygon=reservoir, number_of_agents=agents, distance_to_agents=0.45,
                                             distance_to_polygon=0.2, seed=seed):
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
            position=position, journey_id=journey, stage_id=exit_id, radius=0.18,
            desired_speed=float(np.clip(rng.normal(1.34, 0.15), 0.9, 1.8))))
    crossed, last_x = {}, {}
    while sim.agent_count() > 0 and sim.iteration_count() < 400 / DT:
        sim.iterate()
        for agent in sim.agents():
            x = agent.position[0]
            if agent.id in last_x and last_x[agent.id] < NARROWING_AT <= x and agent.id not in crossed:
                crossed[agent.id] = sim.elapsed_time()
            last_x[agent.id] = x
    times = np.sort(np.array(list(crossed.values())))
    middle = times[len(times) // 4: 3 * len(times) // 4]  # the queue's discharge, away from its start and end
    flow = (len(middle) - 1) / (middle[-1] - middle[0])
    return {"scene": scene, "agents": agents, "exit_width_m": exit_width if scene == "bottleneck" else WIDTH,
            "crossings": int(len(times)), "bottleneck_flow_per_s": float(flow),
            "capacity_per_m_of_corridor": float(flow / WIDTH), "simulated_s": float(sim.elapsed_time())}


# The loop sees the whole run by default (data.frames=null): the crowd arriving in free flow, the
# queue backing up through the box and its discharge. The steady window (at least half the largest
# count in the box) holds the queue alone, and a queue's uniform congested state is carried as well
# by a diagram bent to it (v_max on its lower edge) as by an exit capacity: there the capacity's fit
# lowers the calibration cost by 0.04 %.
FRAMES = "null"


def loop_command(sqlite: Path, work: Path, exit: str, frames: str = FRAMES) -> list[str]:
    exe = Path(sys.executable).parent / "crowd-pinn-diagnose"
    return [str(exe), "data=hermes_corridor", f"data.root={sqlite.parent}", f"data.run={sqlite.name}",
            "data.format=jupedsim_sqlite", "data.unit=null", "data.fps=null", "data.walking_direction=auto",
            "data.walkable_area=null", f"data.box={{x: [{BOX[0]}, {BOX[1]}], y: [0.0, {WIDTH}]}}",
            f"data.slice_frames={FPS // 4}", "data.frame_step=4", f"data.frames={frames}", f"forecast.exit={exit}",
            "forecast.workers=1",
            "forecast.threads=1",
            f"hydra.run.dir={work / 'out'}", f"tracking.uri=sqlite:///{work / 'mlflow.db'}"]


def run_loop(scene: str, exit: str, sqlite: Path, work: Path, frames: str = FRAMES):
    """crowd-pinn-diagnose on the scene's trajectories; its records copied to the results."""
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.time()
    with open(work / "log.txt", "w") as log:
        rc = subprocess.run(loop_command(sqlite, work, exit, frames), cwd=work, env=env, stdout=log,
                            stderr=subprocess.STDOUT).returncode
    print(f"{scene}, exit {exit}: loop exit {rc} after {time.time() - start:.0f} s (log {work / 'log.txt'})", flush=True)
    if rc == 0:
        target = OUT / f"jupedsim-{scene}-exit-{exit}"
        target.mkdir(parents=True, exist_ok=True)
        for name in COPIED:
            shutil.copy2(work / "out" / name, target / name)
        truth = json.loads((sqlite.parent / "truth.json").read_text())
        (target / "truth.json").write_text(json.dumps({**truth, "frames": frames}, indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["bottleneck", "plain"], choices=["bottleneck", "plain"])
    ap.add_argument("--phases", nargs="+", default=["simulate", "loop", "report"], choices=["simulate", "loop", "report"])
    ap.add_argument("--agents", type=int, default=220)
    ap.add_argument("--exit-width", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "crowd_pinn_jupedsim")
    ap.add_argument("--exit", nargs="+", default=["measured", "free"], choices=["measured", "free"],
                    help="forecast.exit of the loop: the exit's door sensor fed to the model, or a free outflow")
    ap.add_argument("--frames", default=FRAMES, help="data.frames of the loop: null (the whole run) or steady")
    args = ap.parse_args(argv)
    for scene in args.scenes:
        work = args.work / scene
        work.mkdir(parents=True, exist_ok=True)
        sqlite = work / f"jupedsim-{scene}.sqlite"
        if "simulate" in args.phases:
            sqlite.unlink(missing_ok=True)
            start = time.time()
            truth = simulate(scene, sqlite, args.agents, args.exit_width, args.seed)
            (work / "truth.json").write_text(json.dumps(truth, indent=1))
            print(f"{scene}: simulated in {time.time() - start:.0f} s: {truth}", flush=True)
        if "loop" in args.phases:
            for exit in args.exit:
                run_loop(scene, exit, sqlite, work / f"exit-{exit}", args.frames)
    if "report" in args.phases:
        print(report())


def report() -> str:
    lines = ["| scene | window | exit | truth: exit capacity (1/(m s)) | kept | found | off | rho / best: before → after |",
             "|---|---|---|---|---|---|---|---|"]
    for folder in sorted(OUT.glob("jupedsim-*")):
        truth = json.loads((folder / "truth.json").read_text())
        rec = json.loads((folder / "diagnosis.json").read_text())
        final = rec["loop"]["final"]["parameters"]
        found = final.get("exit_capacity")
        want = truth["capacity_per_m_of_corridor"] if truth["scene"] == "bottleneck" else None
        off = f"{100 * (found - want) / want:+.1f} %" if found is not None and want else "-"
        ba = rec["before_after"]
        exit = folder.name.rsplit("-exit-", 1)[-1]
        window = {"null": "whole run", "steady": "steady"}.get(str(truth.get("frames", "steady")), str(truth.get("frames")))
        lines.append(f"| {truth['scene']} | {window} | {exit} | {'-' if want is None else f'{want:.3f}'} | "
                     f"{', '.join(rec['loop']['kept']) or 'nothing'} | {'-' if found is None else f'{found:.3f}'} | "
                     f"{off} | {ba['before']['ratio_rho']:.2f} → {ba['after']['ratio_rho']:.2f} |")
    text = ("### The loop on JuPedSim trajectories (`python benchmarks/jupedsim_corridor.py`)\n\n"
            "A 1.8 m corridor seen through the box x = -4 ... 4 m with door sensors, walked by a crowd released "
            "from a reservoir upstream; the bottleneck scene narrows to 1.0 m at x = 5 m. Truth: the bottleneck's "
            "discharge counted from the trajectories, per metre of the corridor's width.\n\n"
            + "\n".join(lines) + "\n")
    (OUT / "jupedsim.md").write_text(text)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from docs_blocks import replace_block
    replace_block(ROOT / "docs" / "real-data.md", "JUPEDSIM", text)
    return text


if __name__ == "__main__":
    main()
