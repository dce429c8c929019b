"""A training run that shares the cores: the reference step (crowd-pinn-train's default problem)
alone, and beside one busy process, for each setting of torch's intra-op threads. Each measurement
is its own process (the OpenMP runtime reads its settings when it loads).

    python benchmarks/sharing_cores.py [--steps 100] [--repeats 3] [--threads auto] [--policies crowd_pinn,unset,...]

Writes benchmarks/results/sharing_cores.json and docs/performance.md's SHARING block.

Reports seconds per step and the ratio beside / alone. Policies: 'crowd_pinn' is what a command
does by default (OMP_WAIT_POLICY=PASSIVE from crowd_pinn/__init__.py, and with --threads auto the
thread count of train._threads: up to 2, less the cores other processes hold at the start);
'unset' is libgomp's own default (idle threads spin about 300,000 times before they sleep);
'PASSIVE' (OMP_WAIT_POLICY) sleeps at once; 'spin=N' sets GOMP_SPINCOUNT=N; 'POLICY@N' runs
that policy at N threads whatever --threads says (the default compares crowd_pinn's default with
the old one, 'unset@2').
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

__all__ = ["table"]

ROOT = Path(__file__).resolve().parent.parent
BUSY = "import time\nend = time.time() + 600\nwhile time.time() < end:\n    pass\n"


def worker(steps: int, threads: str):
    import crowd_pinn  # noqa: F401  (before torch: its OpenMP settings apply only then)

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import torch

    from performance import reference_problem
    from crowd_pinn.core.runtime import busy_cores, configure, default_threads

    configure(default_threads(busy=busy_cores()) if threads == "auto" else int(threads), "tuned")
    _, _, problem, stages = reference_problem()
    opt = stages[0][0]
    for _ in range(5):
        opt.step(problem.residuals)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        opt.step(problem.residuals)
    wall = time.perf_counter() - t0
    print(json.dumps({"s_per_step": wall / steps, "cpu_per_wall": (time.process_time() - c0) / wall,
                      "threads": torch.get_num_threads()}))


def measure(policy: str, beside_busy: bool, steps: int, threads: str) -> dict:
    """One worker process; ``policy`` may carry its own thread count, 'unset@2'."""
    policy, _, own = policy.partition("@")
    threads = own or threads
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT",
                                                             "CROWD_PINN_KEEP_OMP_DEFAULT")}
    if policy == "crowd_pinn":
        pass
    elif policy.startswith("spin="):  # libgomp's default policy with a given spin count before sleeping
        env["GOMP_SPINCOUNT"] = policy[len("spin="):]
        env["CROWD_PINN_KEEP_OMP_DEFAULT"] = "1"
    elif policy != "unset":
        env["OMP_WAIT_POLICY"] = policy
    else:
        env["CROWD_PINN_KEEP_OMP_DEFAULT"] = "1"  # crowd_pinn leaves libgomp's default alone
    busy = subprocess.Popen([sys.executable, "-c", BUSY]) if beside_busy else None
    time.sleep(1.0 if busy else 0.0)  # the busy process is running when the worker looks at the load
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
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", default="auto", help="a number, or auto: what crowd-pinn-train chooses")
    ap.add_argument("--policies", default="crowd_pinn,unset@2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "sharing_cores.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "performance.md")
    a = ap.parse_args()
    if a.worker:
        return worker(a.steps, a.threads)
    # interleaved rounds, the minimum per setting: processes on a shared VM vary by 2x between runs
    best = {}
    for _ in range(a.repeats):
        for policy in a.policies.split(","):
            for beside_busy in (False, True):
                m = measure(policy, beside_busy, a.steps, a.threads)
                key = (policy, beside_busy)
                if key not in best or m["s_per_step"] < best[key]["s_per_step"]:
                    best[key] = m
    rows = []
    for policy in a.policies.split(","):
        alone, beside = best[(policy, False)], best[(policy, True)]
        rows.append({"policy": policy, "threads_alone": alone["threads"], "threads_beside": beside["threads"],
                     "alone_s": alone["s_per_step"], "beside_s": beside["s_per_step"],
                     "ratio": beside["s_per_step"] / alone["s_per_step"]})
        print(f"{policy:10s} threads {alone['threads']} / {beside['threads']}: alone {1e3 * alone['s_per_step']:.1f} "
              f"ms/step, beside a busy process {1e3 * beside['s_per_step']:.1f} ms/step, ratio {rows[-1]['ratio']:.2f}",
              flush=True)
    result = {"steps": a.steps, "repeats": a.repeats, "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    replace_block(a.docs, "SHARING", table(result))


LABELS = {"crowd_pinn": "crowd_pinn (passive wait, adaptive threads)", "unset@2": "libgomp's default (spinning), 2 threads"}


def table(result: dict) -> str:
    """The SHARING block of docs/performance.md."""
    lines = ["| setting | threads alone / beside | alone ms/step | beside a busy process ms/step | beside / alone |",
             "|---|---|---|---|---|"]
    lines += [f"| {LABELS.get(r['policy'], r['policy'])} | {r['threads_alone']} / {r['threads_beside']} | "
              f"{1e3 * r['alone_s']:.1f} | {1e3 * r['beside_s']:.1f} | **{r['ratio']:.2f}** |" for r in result["rows"]]
    return "\n".join(lines) + (f"\n\n{result['steps']} steps after 5 warm-up steps, each setting in its own process, the "
                               f"fastest of {result['repeats']} interleaved rounds.\n")


if __name__ == "__main__":
    main()
