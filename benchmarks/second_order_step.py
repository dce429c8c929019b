"""Cost of one step of each second-order optimizer on the reference problem, split into its parts,
as ratios to one Adam step (loss + gradient) timed in the same process.

    python benchmarks/second_order_step.py [--threads 1] [--steps 5] [--rows 1024]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import crowd_pinn.tracking.store  # noqa: F401  (the ${cwd:} resolver)
from crowd_pinn.training.build import build_problem, build_stages, load_data

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def timed(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--rows", type=int, default=1024)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    base = None
    for name in ("adam", "natgrad", "lm", "kfac", "ekfac"):
        over = [f"optimizer={name}"] + ([f"optimizer.rows={a.rows}"] if name in ("natgrad", "lm") else [])
        with initialize_config_dir(config_dir=CONF, version_base="1.3"):
            cfg = OmegaConf.to_container(compose("train", overrides=over), resolve=True)
        data = load_data(cfg, 0)
        pb = build_problem(cfg, data, 0)
        (opt, _), = build_stages(cfg, pb, 100)
        s = timed(lambda: opt.step(pb.residuals), a.steps)
        base = base or s
        print(f"{name:8s} {cfg['optimizer'].get('dtype') or cfg['trainer']['dtype']}: {1e3 * s:8.1f} ms/step  "
              f"x{s / base:6.1f} of an Adam step")


if __name__ == "__main__":
    main()
