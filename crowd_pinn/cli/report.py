"""crowd-pinn-report: the paper's tables from runs read back through MLflow's client.

    crowd-pinn-report --by sampler.n_collocation [--parent RUN_ID | --filter "tags.optimizer = 'kfac'"]
                      [--uri sqlite:///ABS/mlflow.db] [--experiment crowd_pinn] [--out report]

Rows are grouped by the value of a config key (a logged param, e.g. ``model.depth``; several keys
joined by commas) and averaged over the runs of each group (seeds): alpha-hat, eps_alpha %, c-hat,
eps_c %, the score eps_alpha + eps_c (Table II), mean and standard deviation over seeds, wall
seconds and seconds per iteration, the first logged iteration (and its wall time) at which both
errors are under 1 % and under 0.1 % (a mean over the runs that got there), and the held-out RMSE. Writes
``table.md``, ``table.csv`` and ``trajectories.png`` (alpha-hat and c-hat of every run, overlaid).
"""
from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
from pathlib import Path

from crowd_pinn.core.errors import CrowdPinnError
from crowd_pinn.core.owned_dir import OwnedDir, check_writable

__all__ = ["COLUMNS", "check_keys", "collect", "first_below", "main", "table", "trajectories_figure", "write"]

COLUMNS = ["group", "runs", "alpha_hat", "eps_alpha_pct", "c_hat", "eps_c_pct", "score_pct", "std_eps_alpha_pct",
           "std_eps_c_pct", "wall_s", "iterations", "s_per_iter", "iter_to_1pct", "wall_to_1pct", "iter_to_0.1pct",
           "wall_to_0.1pct", "heldout_rmse_rho", "heldout_rmse_vx", "heldout_rmse_vy"]


def _history(client, run_id, key):
    return sorted((m.step, m.value) for m in client.get_metric_history(run_id, key))


def first_below(hist_a, hist_c, tol):
    """First step at which both relative errors are <= tol (None if never)."""
    c = dict(hist_c)
    for step, ea in hist_a:
        if ea <= tol and step in c and c[step] <= tol:
            return step
    return None


def check_keys(runs, keys):
    """Every --by key must be a param or a tag of at least one run; else one sentence with the
    closest valid keys."""
    import difflib

    known = set()
    for r in runs:
        known |= set(r.data.params) | {t for t in r.data.tags if not t.startswith("mlflow.")}
    for k in keys:
        if k not in known:
            close = difflib.get_close_matches(k, sorted(known), n=5, cutoff=0.4) or sorted(known)[:8]
            raise CrowdPinnError(f"--by {k}: no selected run has a param or tag '{k}'; valid keys include "
                                 f"{', '.join(close)}")


def collect(client, exp_ids, filter_string, keys):
    runs = [r for r in client.search_runs(exp_ids, filter_string, max_results=50000)
            if r.data.tags.get("crowd_pinn.role") != "sweep" and r.info.status == "FINISHED"]
    if runs:
        check_keys(runs, keys)
    rows = []
    for r in runs:
        m, p = r.data.metrics, r.data.params
        ha, hc = _history(client, r.info.run_id, "rel_error_alpha"), _history(client, r.info.run_id, "rel_error_c")
        wall = dict(_history(client, r.info.run_id, "wall_s"))
        reach = {tol: first_below(ha, hc, tol) for tol in (0.01, 0.001)}
        iters = max((s for s, _ in ha), default=None)
        rows.append({"run_id": r.info.run_id, "name": r.info.run_name,
                     "group": ", ".join(f"{k}={p.get(k, r.data.tags.get(k, '?'))}" for k in keys),
                     "alpha": m.get("alpha"), "c": m.get("c"), "eps_alpha": m.get("rel_error_alpha"),
                     "eps_c": m.get("rel_error_c"), "wall_s": m.get("wall_s"),
                     "iterations": iters, "s_per_iter": (m.get("wall_s") / iters) if iters and m.get("wall_s") else None,
                     "iter_to_1pct": reach[0.01], "wall_to_1pct": wall.get(reach[0.01]),
                     "iter_to_0.1pct": reach[0.001], "wall_to_0.1pct": wall.get(reach[0.001]),
                     **{f"heldout_rmse_{k}": m.get(f"heldout_rmse_{k}") for k in ("rho", "vx", "vy")},
                     "traj": {"alpha": _history(client, r.info.run_id, "alpha"), "c": _history(client, r.info.run_id, "c")}})
    return rows


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return statistics.fmean(xs) if xs else None


def _std(xs):
    xs = [x for x in xs if x is not None]
    return statistics.stdev(xs) if len(xs) > 1 else 0.0 if xs else None


def table(rows):
    groups = {}
    for r in rows:
        groups.setdefault(r["group"], []).append(r)
    out = []
    for g, rs in groups.items():
        pct = lambda k: [None if r[k] is None else 100 * r[k] for r in rs]
        ea, ec = _mean(pct("eps_alpha")), _mean(pct("eps_c"))
        out.append({"group": g, "runs": len(rs), "alpha_hat": _mean([r["alpha"] for r in rs]), "eps_alpha_pct": ea,
                    "c_hat": _mean([r["c"] for r in rs]), "eps_c_pct": ec,
                    "score_pct": None if ea is None or ec is None else ea + ec,
                    "std_eps_alpha_pct": _std(pct("eps_alpha")), "std_eps_c_pct": _std(pct("eps_c")),
                    "wall_s": _mean([r["wall_s"] for r in rs]), "iterations": _mean([r["iterations"] for r in rs]),
                    **{k: _mean([r[k] for r in rs]) for k in ("s_per_iter", "iter_to_1pct", "wall_to_1pct",
                                                               "iter_to_0.1pct", "wall_to_0.1pct")},
                    **{k: _mean([r[k] for r in rs]) for k in COLUMNS if k.startswith("heldout")}})
    return sorted(out, key=lambda r: _sort_key(r["group"]))


def _sort_key(g):
    parts = []
    for kv in g.split(", "):
        v = kv.split("=", 1)[-1]
        try:
            parts.append((0, float(v), ""))
        except ValueError:
            parts.append((1, 0.0, v))
    return parts


def _fmt(v):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.0f}" if v == int(v) and abs(v) >= 10 else f"{v:.5g}"
    return str(v)


def write(rows, trows, out: Path, title: str):
    """table.csv, table.md and trajectories.png into ``out``: a new or empty folder, or one an
    earlier report wrote (core/owned_dir.py); a folder with anyone else's files is refused."""
    owned = OwnedDir(out, "crowd-pinn-report", "--out")

    def csv_table(path):
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, COLUMNS)
            w.writeheader()
            w.writerows(trows)
    lines = [f"# {title}", "", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_fmt(r[k]) for k in COLUMNS) + " |" for r in trows]
    owned.write("table.csv", csv_table)
    owned.write("table.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    owned.write("trajectories.png", lambda p: trajectories_figure(rows, title, p))
    owned.close()


def trajectories_figure(rows, title: str, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for r in rows:
        for ax, k in zip(axes, ("alpha", "c")):
            s, v = zip(*r["traj"][k]) if r["traj"][k] else ((), ())
            ax.plot(s, v, lw=1, label=r["group"])
    for ax, k in zip(axes, ("alpha", "c")):
        ax.set_xlabel("iteration")
        ax.set_ylabel(f"{k} (identified)")
    handles, labels = axes[0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    axes[1].legend(uniq.values(), uniq.keys(), fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="crowd-pinn-report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--uri", default=f"sqlite:///{os.getcwd()}/mlflow.db")
    ap.add_argument("--experiment", default="crowd_pinn")
    ap.add_argument("--parent", help="only the child runs of this sweep's parent run")
    ap.add_argument("--filter", default="", help="an MLflow filter string, e.g. \"tags.optimizer = 'kfac'\"")
    ap.add_argument("--by", required=True, help="config key(s) to group by, comma-separated, e.g. model.depth,model.width")
    ap.add_argument("--out", default="report")
    ap.add_argument("--title", default=None)
    a = ap.parse_args(argv)
    try:
        from mlflow.tracking import MlflowClient

        if a.uri.startswith("sqlite:///") and not Path(a.uri[len("sqlite:///"):]).exists():
            raise CrowdPinnError(f"no MLflow store at {a.uri}: pass --uri sqlite:///ABSOLUTE/PATH/mlflow.db")
        check_writable(a.out, "--out", "crowd-pinn-report")  # before reading the store: nothing is written to a refused folder
        client = MlflowClient(a.uri)
        exp = client.get_experiment_by_name(a.experiment)
        if exp is None:
            raise CrowdPinnError(f"the store {a.uri} has no experiment '{a.experiment}'; pass --experiment NAME")
        filt = [f for f in (a.filter, f"tags.mlflow.parentRunId = '{a.parent}'" if a.parent else "") if f]
        rows = collect(client, [exp.experiment_id], " and ".join(filt), a.by.split(","))
        if not rows:
            raise CrowdPinnError(f"no FINISHED runs match in experiment '{a.experiment}' (filter: {' and '.join(filt) or 'none'})")
        trows = table(rows)
        write(rows, trows, Path(a.out), a.title or f"grouped by {a.by}")
        print((Path(a.out) / "table.md").read_text())
    except CrowdPinnError as e:
        print(f"crowd-pinn-report: error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
