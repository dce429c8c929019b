"""The diagnosis study: crowd-pinn-diagnose on synthetic data sets with an undeclared effect in
them (one per library effect), none, one outside the library and a noisy one; writes the table of
docs/diagnosis.md. Each set is a data option (conf/data/hidden_*.yaml); the fits use the default
configuration (Adam, 15,000 iterations, 10,000 observations).

    python benchmarks/diagnosis_study.py --out study/diagnosis [--jobs 2] [--only pressure,none] [--extra k=v ...]

Runs the diagnoses (--jobs at a time, one torch thread each), then reads every diagnosis.json
under --out and prints / writes the table (``--table-only`` skips the runs).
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

SETS = {  # name: overrides
    "none": ["data=hidden_none"],
    "pressure": ["data=hidden_pressure"],
    "gradient_avoidance": ["data=hidden_gradient_avoidance"],
    "viscosity": ["data=hidden_viscosity"],
    "density_relaxation": ["data=hidden_density_relaxation"],
    "anticipation": ["data=hidden_anticipation"],
    "slow_zone": ["data=hidden_slow_zone"],
    "noisy_pressure": ["data=hidden_pressure", "noise=gaussian", "noise.level=0.1"],
}
EFFECT_PARAM = {"pressure": "kappa", "gradient_avoidance": "beta", "viscosity": "mu",
                "density_relaxation": "eta", "anticipation": "ell", "noisy_pressure": "kappa"}


def run_one(name, out: Path, threads: int, extra):
    d = out / name
    if (d / "diagnosis.json").exists():
        return name, 0.0, 0
    d.mkdir(parents=True, exist_ok=True)
    cmd = [str(Path(sys.executable).parent / "crowd-pinn-diagnose"), *SETS[name], "trainer.progress=false",
           f"trainer.threads={threads}", f"hydra.run.dir={d}", f"tracking.uri=sqlite:///{out.resolve()}/mlflow.db", *extra]
    t = time.perf_counter()
    with open(d / "stdout.txt", "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode
    return name, time.perf_counter() - t, rc


def table(out: Path) -> str:
    head = ("| data set | selected | effect parameter (true) | alpha err base → aug | c err base → aug | "
            "held-out RMSE rho, v base → aug | unexplained | region (x; y; t) | wall |\n|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for name in SETS:
        f = out / name / "diagnosis.json"
        if not f.exists():
            continue
        r = json.loads(f.read_text())
        re_ = r.get("rel_error", {})
        b, a = re_.get("base") or {}, re_.get("augmented") or {}
        pct = lambda d, k: f"{100 * d[k]:.2f} %" if k in d else "-"
        hb = r["base"]["heldout_rmse"]
        ha = (r["augmented"] or {}).get("heldout_rmse")
        v = lambda h: (h["vx"] ** 2 + h["vy"] ** 2) ** 0.5
        held = f"{hb['rho']:.4f}, {v(hb):.4f}" + (f" → {ha['rho']:.4f}, {v(ha):.4f}" if ha else "")
        k = EFFECT_PARAM.get(name)
        par = "-"
        if k:
            true = r.get("truth", {}).get(k)
            got = (r["augmented"] or {}).get("params", {}).get(k)
            par = f"{k} = {got:.4g} ({true:g}, {100 * abs(got - true) / true:.1f} %)" if got is not None else f"not fitted ({k} = {true:g})"
        reg = r["unexplained_region"]
        box = "; ".join(f"{reg[q][0]:.1f}–{reg[q][1]:.1f}" for q in ("x", "y", "t"))
        rows.append(f"| {name} | {', '.join(r['selected']) or 'nothing'} | {par} | {pct(b, 'alpha')} → {pct(a, 'alpha')} | "
                    f"{pct(b, 'c')} → {pct(a, 'c')} | {held} | {r['unexplained_fraction']:.2f} | {box} | {r['wall_s']:.0f} s |")
    return head + "\n".join(rows) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("study/diagnosis"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default="")
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--extra", nargs="*", default=[])
    a = ap.parse_args()
    names = [n for n in SETS if not a.only or n in a.only.split(",")]
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.table_only:
        # create the store once, before parallel jobs (they would race creating it)
        from crowd_pinn.tracking.store import ensure_experiment
        os.environ["CROWD_PINN_EXPERIMENT_ID"] = ensure_experiment(f"sqlite:///{a.out.resolve()}/mlflow.db", "crowd_pinn")
        threads = 1 if a.jobs > 1 else 2
        with ThreadPoolExecutor(a.jobs) as ex:
            for name, wall, rc in ex.map(lambda n: run_one(n, a.out, threads, a.extra), names):
                print(f"{name}: rc {rc}, {wall:.0f} s", flush=True)
    t = table(a.out)
    print(t)
    (a.out / "table.md").write_text(t)


if __name__ == "__main__":
    main()
