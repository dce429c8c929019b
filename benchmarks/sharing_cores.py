"""A training run that shares the cores: the reference step (crowd-pinn-train's default problem and
threads) alone, and beside one busy process, for each OpenMP wait policy of torch's intra-op
threads. Each measurement is its own process (the policy is read when the OpenMP runtime loads).

    python benchmarks/sharing_cores.py [--steps 60] [--threads 2] [--out study/sharing.json]

Reports seconds per step and the ratio beside / alone. 'unset' is libgomp's default (threads spin
for a while before they sleep); PASSIVE makes a waiting thread yield its core at once; crowd_pinn
sets PASSIVE unless OMP_WAIT_POLICY is already set (crowd_pinn/__init__.py).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUSY = "import time\nend = time.time() + 600\nwhile time.time() < end:\n    pass\n"


def worker(steps: int, threads: int):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import torch

    from performance import reference_problem
    from crowd_pinn.runtime import configure

    configure(threads, "tuned")
    problem, stages = reference_problem()
    opt = stages[0][0]
    for _ in range(5):
        opt.step(problem.residuals)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        opt.step(problem.residuals)
    wall = time.perf_counter() - t0
    print(json.dumps({"s_per_step": wall / steps, "cpu_per_wall": (time.process_time() - c0) / wall,
                      "threads": torch.get_num_threads()}))


def measure(policy: str, beside_busy: bool, steps: int, threads: int) -> dict:
    env = dict(os.environ)
    env.pop("OMP_WAIT_POLICY", None)
    if policy != "unset":
        env["OMP_WAIT_POLICY"] = policy
    else:
        env["CROWD_PINN_KEEP_OMP_DEFAULT"] = "1"  # crowd_pinn leaves libgomp's default alone
    busy = subprocess.Popen([sys.executable, "-c", BUSY]) if beside_busy else None
    try:
        out = subprocess.run([sys.executable, __file__, "--worker", "--steps", str(steps), "--threads", str(threads)],
                             env=env, capture_output=True, text=True, check=True)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--policies", default="unset,PASSIVE")
    ap.add_argument("--out", type=Path, default=ROOT / "study" / "sharing.json")
    a = ap.parse_args()
    if a.worker:
        return worker(a.steps, a.threads)
    rows = []
    for policy in a.policies.split(","):
        alone = measure(policy, False, a.steps, a.threads)
        beside = measure(policy, True, a.steps, a.threads)
        rows.append({"policy": policy, "threads": alone["threads"], "alone_s": alone["s_per_step"],
                     "beside_s": beside["s_per_step"], "ratio": beside["s_per_step"] / alone["s_per_step"],
                     "cpu_per_wall_alone": alone["cpu_per_wall"], "cpu_per_wall_beside": beside["cpu_per_wall"]})
        print(f"{policy:8s} {alone['threads']} threads: alone {1e3 * alone['s_per_step']:.1f} ms/step, beside a busy "
              f"process {1e3 * beside['s_per_step']:.1f} ms/step, ratio {rows[-1]['ratio']:.2f}", flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
