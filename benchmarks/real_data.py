"""The identification and the loop on the measured HERMES data; writes docs/real-data.md.

    python benchmarks/real_data.py --out study/real [--seeds 0 1 2] [--jobs 2] [--extra k=v ...]

For each run of RUNS: crowd-pinn-train with each seed (alpha, c: mean and spread over seeds), then
crowd-pinn-diagnose with the last quarter of the time window held out (data.heldout_window): the
base and augmented held-out RMSE are a forecast error. Then the fundamental diagram of all runs
over their measured speed-density scatter with Weidmann's, and the tables.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_blocks  # noqa: E402  (benchmarks/docs_blocks.py)

CORRIDOR_300 = ("data.box.x=[0.0,3.0]", "data.walkable_area=[[4.0,-6.5],[4.0,-4],[3.0,-4],[3.0,4],[4.0,4],[4.0,8],"
                "[-1,8],[-1,4],[0,4],[0,-4],[-1,-4],[-1,-6.5]]")
SUBSAMPLE = ("data.n_observations=10000",)  # the reference's 10,000 observations, drawn from all converted cells
RUNS = {  # name: overrides (the steady-state windows: frames, from PedPy's notebook for 070)
    "uo-180-180-070": ["data=hermes_corridor", "data.run=uo-180-180-070.txt", "data.frames=[500,1399]", *SUBSAMPLE],
    "uo-300-300-200": ["data=hermes_corridor", "data.run=uo-300-300-200.txt", "data.frames=[400,1299]", *CORRIDOR_300,
                       *SUBSAMPLE],
    "AO_300": ["data=hermes_bottleneck", *SUBSAMPLE],
}


def _cmd(tool, overrides, out: Path, store: str, extra):
    return [str(Path(sys.executable).parent / tool), *overrides, "trainer.progress=false", "trainer.threads=1",
            f"hydra.run.dir={out}", f"tracking.uri={store}", *extra]


def _run(cmd, out: Path):
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    with open(out / "stdout.txt", "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode
    return rc, time.perf_counter() - t


def _window(overrides):
    """The last quarter of the analysed time span (s from the first slice) for data.heldout_window."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from crowd_pinn.cli.entry import config_dir
    CONF_DIR = config_dir()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        c = OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)
    d = c["data"]
    if d["frames"] == "steady":
        from crowd_pinn.data.trajectories import load, steady_window
        tr = load(Path(d["root"]) / d["run"], d["unit"], d.get("fps"))
        d["frames"] = steady_window(tr.data.data, d["box"])
    f0, f1 = d["frames"]
    span = (f1 - f0) / float(c["data"]["fps"])
    return [0.75 * span, span + 1.0]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("study/real"))
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--runs", default=",".join(RUNS))
    ap.add_argument("--extra", nargs="*", default=[])
    ap.add_argument("--docs", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "real-data.md")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    store = f"sqlite:///{a.out.resolve()}/mlflow.db"
    from crowd_pinn.tracking.store import ensure_experiment
    os.environ["CROWD_PINN_EXPERIMENT_ID"] = ensure_experiment(store, "crowd_pinn_real")
    runs = [r for r in RUNS if r in a.runs.split(",")]
    jobs = []
    for r in runs:
        for s in a.seeds:
            d = a.out / r / f"seed{s}"
            if not (d / "result.json").exists():
                jobs.append((_cmd("crowd-pinn-train", RUNS[r] + [f"trainer.seed={s}"], d, store, a.extra), d))
        d = a.out / r / "diagnose"
        if not (d / "diagnosis.json").exists():
            w = _window(RUNS[r])
            jobs.append((_cmd("crowd-pinn-diagnose", RUNS[r] + [f"data.heldout_window=[{w[0]:.3f},{w[1]:.3f}]"], d,
                              store, a.extra), d))
    with ThreadPoolExecutor(a.jobs) as ex:
        for (cmd, d), (rc, wall) in zip(jobs, ex.map(lambda j: _run(*j), jobs)):
            print(f"{d}: rc {rc}, {wall:.0f} s", flush=True)
    write_docs(a.out, runs, a.seeds, a.docs)


def write_docs(out: Path, runs, seeds, docs: Path):
    rows, diag, fd, verdicts = [], [], [], []
    for r in runs:
        res = [json.loads((out / r / f"seed{s}" / "result.json").read_text()) for s in seeds
               if (out / r / f"seed{s}" / "result.json").exists()]
        if res:
            al = np.array([x["params"]["alpha"] for x in res])
            cc = np.array([x["params"]["c"] for x in res])
            h = np.array([[x["heldout_rmse"][k] for k in ("rho", "vx", "vy")] for x in res])
            rows.append(f"| {r} | {len(res)} | {al.mean():.4f} ± {al.std(ddof=1) if len(al) > 1 else 0:.4f} | "
                        f"{cc.mean():.4f} ± {cc.std(ddof=1) if len(cc) > 1 else 0:.4f} | "
                        + " / ".join(f"{v:.4f}" for v in h.mean(0)) + f" | {np.mean([x['wall_s'] for x in res]):.0f} s |")
            fd.append((r, res[0]))
        f = out / r / "diagnose" / "diagnosis.json"
        if f.exists():
            d = json.loads(f.read_text())
            hb, ha = d["base"]["heldout_rmse"], (d["augmented"] or {}).get("heldout_rmse")
            fmt = lambda h: f"{h['rho']:.4f} / {h['vx']:.4f} / {h['vy']:.4f}"
            params = ", ".join(f"{k} = {v:.4g}" for k, v in (d["augmented"] or d["base"])["params"].items())
            top = ", ".join(f"{c['effect']} {c['explained_fraction']:.2f}" for c in d["candidates"][:3])
            reg = d["unexplained_region"]
            diag.append(f"| {r} | {d['base_excess_floor_units']:.2f} | {top} | {', '.join(d['selected']) or 'nothing'} | "
                        f"{params} | {fmt(hb)} | {fmt(ha) if ha else '-'} | {d['unexplained_fraction']:.2f} | "
                        + "; ".join(f"{reg[q][0]:.1f}–{reg[q][1]:.1f}" for q in ("x", "y", "t")) + " |")
            verdicts.append(f"- **{r}**: {d['verdict']}")
    table1 = ("| run | seeds | alpha (1/s) | c | held-out RMSE rho / vx / vy | wall per fit |\n|---|---|---|---|---|---|\n"
              + "\n".join(rows) + "\n")
    table2 = ("| run | base residual above the floor (floors) | top candidates (explained fraction) | selected | "
              "parameters after | held-out RMSE before (rho / vx / vy) | after | unexplained | region (x; y; t) |\n"
              "|---|---|---|---|---|---|---|---|---|\n" + "\n".join(diag) + "\n\n" + "\n".join(verdicts) + "\n")
    figs = docs.parent / "figures"
    figs.mkdir(exist_ok=True)
    import shutil
    for r in runs:
        for src, dst in ((out / r / "seed0" / "fundamental_diagram.png", f"real_{r}_fd.png"),
                         (out / r / "diagnose" / "residual_base.png", f"real_{r}_residual_base.png"),
                         (out / r / "diagnose" / "residual_augmented.png", f"real_{r}_residual_augmented.png"),
                         (out / r / "diagnose" / "candidates.png", f"real_{r}_candidates.png")):
            if src.exists():
                shutil.copy(src, figs / dst)
    (out / "tables.md").write_text(table1 + "\n" + table2)
    print(table1 + "\n" + table2)
    replace_blocks(docs, {"TABLE1": table1, "TABLE2": table2})


if __name__ == "__main__":
    main()
