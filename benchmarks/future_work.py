"""The paper's future work, measured: each option against the reference configuration on the same
data, the same iteration budget and three seeds; writes the tables and figures of
docs/future-work.md.

    python benchmarks/future_work.py --out study/future [--seeds 0 1 2] [--iterations 15000] [--jobs 2]

Options: loss=annealing, loss=ntk, sampler=rad, model=rbf, and the partial observations
observe=density_only / velocity_only (shares 0.5, 0.2) / sensors / gap.
"""
from __future__ import annotations

import argparse
import csv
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

OPTIONS = {
    "reference": [],
    "annealing": ["loss=annealing"],
    "ntk": ["loss=ntk"],
    "rad": ["sampler=rad"],
    "rbf": ["model=rbf"],
    "density_only": ["observe=density_only"],
    "velocity_only_50": ["observe=velocity_only", "observe.fraction=0.5"],
    "velocity_only_20": ["observe=velocity_only", "observe.fraction=0.2"],
    "sensors": ["observe=sensors"],
    "gap": ["observe=gap"],
}


def _run(name, seed, out: Path, store: str, iterations: int, extra):
    d = out / name / f"seed{seed}"
    if (d / "result.json").exists():
        return name, seed, 0, 0.0
    d.mkdir(parents=True, exist_ok=True)
    cmd = [str(Path(sys.executable).parent / "crowd-pinn-train"), *OPTIONS[name], f"trainer.seed={seed}",
           f"trainer.iterations={iterations}", "trainer.progress=false", "trainer.threads=1",
           f"hydra.run.dir={d}", f"tracking.uri={store}", *extra]
    t = time.perf_counter()
    with open(d / "stdout.txt", "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode
    return name, seed, rc, time.perf_counter() - t


def summarize(out: Path, seeds):
    rows = []
    for name in OPTIONS:
        res = [json.loads((out / name / f"seed{s}" / "result.json").read_text()) for s in seeds
               if (out / name / f"seed{s}" / "result.json").exists()]
        if not res:
            continue
        ea = 100 * np.array([r["rel_error"]["alpha"] for r in res])
        ec = 100 * np.array([r["rel_error"]["c"] for r in res])
        h = np.array([[r["heldout_rmse"][k] for k in ("rho", "vx", "vy")] for r in res])
        per_it = np.array([r["wall_s"] / r["iterations"] for r in res])
        share = float(np.mean([r.get("observed_share", 1.0) for r in res]))
        rows.append((name, len(res), ea.mean(), ea.std(), ec.mean(), ec.std(), h.mean(0), 1e3 * per_it.mean(), share))
    ref = next((r for r in rows if r[0] == "reference"), None)
    lines = ["| option | seeds | observed share | alpha error % | c error % | held-out RMSE rho / vx / vy | ms / iteration | helped? |",
             "|---|---|---|---|---|---|---|---|"]
    for name, n, ea, sa, ec, sc, h, ms, share in rows:
        helped = "-" if ref is None or name == "reference" else (
            "yes" if ea + ec < ref[2] + ref[4] - (sa + sc + ref[3] + ref[5]) else
            "no" if ea + ec > ref[2] + ref[4] + (sa + sc + ref[3] + ref[5]) else "within the seed spread")
        lines.append(f"| {name} | {n} | {share:.2f} | {ea:.3f} ± {sa:.3f} | {ec:.3f} ± {sc:.3f} | "
                     + " / ".join(f"{v:.4f}" for v in h) + f" | {ms:.1f} | {helped} |")
    return "\n".join(lines) + "\n"


def early_c(out: Path, seeds, path: Path):
    """c against iterations in the first 3,000 iterations: reference against the adaptive weights."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for name, color in (("reference", "k"), ("annealing", "tab:blue"), ("ntk", "tab:orange")):
        for s in seeds:
            f = out / name / f"seed{s}" / "history.csv"
            if f.exists():
                rows = [r for r in csv.DictReader(open(f)) if float(r["iteration"]) <= 3000]
                ax.plot([float(r["iteration"]) for r in rows], [float(r["c"]) for r in rows], color=color,
                        alpha=0.7, label=name if s == seeds[0] else None)
    ax.axhline(1.5, color="gray", ls="--", lw=1)
    ax.set_xlabel("iteration")
    ax.set_ylabel("c")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


PARTIAL = ("reference", "density_only", "velocity_only_50", "velocity_only_20", "sensors", "gap")


def share_plot(out: Path, seeds, path: Path):
    """alpha and c errors (mean and spread over seeds) against the share of the field values observed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for name in PARTIAL:
        res = [json.loads((out / name / f"seed{s}" / "result.json").read_text()) for s in seeds
               if (out / name / f"seed{s}" / "result.json").exists()]
        if not res:
            continue
        share = np.mean([r.get("observed_share", 1.0) for r in res])
        for k, m, dx in (("alpha", "o", -0.004), ("c", "s", 0.004)):
            e = 100 * np.array([r["rel_error"][k] for r in res])
            ax.errorbar(share + dx, max(e.mean(), 1e-3), yerr=e.std(), fmt=m, color="tab:blue" if k == "alpha" else "tab:red",
                        label=k if name == "reference" else None, capsize=3)
        ax.annotate(name, (share, max(100 * np.mean([r["rel_error"]["alpha"] for r in res]), 1e-3)),
                    textcoords="offset points", xytext=(5, 5), fontsize=7)
    ax.set_xlabel("share of the reference data's field values observed")
    ax.set_ylabel("relative error (%)")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_docs(out: Path, table: str, docs: Path):
    """The table between <!-- TABLE --> markers of docs/future-work.md; figures to docs/figures/."""
    import shutil
    figs = docs.parent / "figures"
    figs.mkdir(exist_ok=True)
    for src, dst in ((out / "early_c.png", "future_early_c.png"), (out / "share.png", "future_share.png"),
                     (out / "rad" / "seed0" / "collocation_points.png", "future_rad_points.png")):
        if src.exists():
            shutil.copy(src, figs / dst)
    replace_blocks(docs, {"TABLE": table})


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("study/future"))
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--iterations", type=int, default=15000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default="")
    ap.add_argument("--extra", nargs="*", default=[])
    ap.add_argument("--docs", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "future-work.md")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    store = f"sqlite:///{a.out.resolve()}/mlflow.db"
    from crowd_pinn.tracking.store import ensure_experiment
    os.environ["CROWD_PINN_EXPERIMENT_ID"] = ensure_experiment(store, "crowd_pinn_future")
    names = [n for n in OPTIONS if not a.only or n in a.only.split(",")]
    jobs = [(n, s) for n in names for s in a.seeds]
    with ThreadPoolExecutor(a.jobs) as ex:
        for name, seed, rc, wall in ex.map(lambda j: _run(*j, a.out, store, a.iterations, a.extra), jobs):
            print(f"{name} seed {seed}: rc {rc}, {wall:.0f} s", flush=True)
    table = summarize(a.out, a.seeds)
    print(table)
    (a.out / "table.md").write_text(table)
    early_c(a.out, a.seeds, a.out / "early_c.png")
    share_plot(a.out, a.seeds, a.out / "share.png")
    write_docs(a.out, table, a.docs)


if __name__ == "__main__":
    main()
