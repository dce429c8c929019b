"""Cost of one step of each second-order optimizer on the reference problem, split into its parts,
as ratios to one Adam step (loss + gradient) timed in the same process.

    python benchmarks/second_order_step.py [--threads 1] [--steps 5] [--rows 1024]
                                           [--out benchmarks/results/second_order_step.json]

Writes the result file and docs/optimizers.md's STEP_COST block.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import crowd_pinn.tracking.store  # noqa: F401  (the ${cwd:} resolver)
from crowd_pinn.training.build import build_problem, build_stages, load_data

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

__all__ = ["table", "timed"]

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "conf")


def timed(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def table(result: dict) -> str:
    """The STEP_COST block: ms per step and the ratio to the Adam step timed in the same process."""
    lines = ["| optimizer | dtype | ms / step | x Adam step |", "|---|---|---|---|"]
    base = result["rows"][0]["ms"]
    lines += [f"| {r['optimizer']} | {r['dtype']} | {r['ms']:.1f} | {r['ms'] / base:.1f} |" for r in result["rows"]]
    return "\n".join(lines) + (f"\n\n{result['threads']} thread(s), {result['rows_sampled']} sampled rows for natgrad and lm, "
                               f"the mean of {result['steps']} steps after one warm-up step.\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--rows", type=int, default=1024)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "second_order_step.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "optimizers.md")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    rows = []
    for name in ("adam", "natgrad", "lm", "kfac", "ekfac"):
        over = [f"optimizer={name}"] + ([f"optimizer.rows={a.rows}"] if name in ("natgrad", "lm") else [])
        with initialize_config_dir(config_dir=CONF, version_base="1.3"):
            cfg = OmegaConf.to_container(compose("train", overrides=over), resolve=True)
        data = load_data(cfg, 0)
        pb = build_problem(cfg, data, 0)
        (opt, _), = build_stages(cfg, pb, 100)
        s = timed(lambda: opt.step(pb.residuals), a.steps)
        rows.append({"optimizer": name, "dtype": cfg["optimizer"].get("dtype") or cfg["trainer"]["dtype"], "ms": 1e3 * s})
        print(f"{name:8s} {rows[-1]['dtype']}: {rows[-1]['ms']:8.1f} ms/step  x{rows[-1]['ms'] / rows[0]['ms']:6.1f} "
              "of an Adam step", flush=True)
    result = {"threads": a.threads, "steps": a.steps, "rows_sampled": a.rows, "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    replace_block(a.docs, "STEP_COST", table(result))


if __name__ == "__main__":
    main()
