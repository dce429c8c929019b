"""The measured-data forecast study (docs/real-data.md): for each 1.8 m HERMES corridor run, the
forecast table of crowd-pinn-forecast (baselines, Weidmann's LWR, the calibrated ladder) on the
held-out last quarter, for the steady window (the default data.frames) and for the whole run
(data.frames=null: filling and emptying included); then leave-one-run-out: the model named by
--transfer (pressure by default, one model for every run) calibrated on the six other runs forecasts
the seventh from its own start state and boundary data.

    python benchmarks/forecast_study.py [--jobs 2] [--max-evaluations 4] [--out DIR] [--runs uo-050-180-180 ...]

Runs as at most two 1-thread processes (the cores are shared). Phases (--phases): tables, transfer
(leave-one-run-out with --transfer MODEL), intervals (the chosen model's block bootstrap), pinn (the
PINN's own extrapolation of the held-out window, a row of its own: crowd-pinn-train with that window
held out, runs kept under FORECAST_PINN_DIR, default a folder in the temp dir), figures
(each run's forecast maps, with the chosen model's error map, and error over time, re-simulated
from the recorded parameters: figures/RUN/), report (table.md from the JSON files).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)


RUNS = ["uo-180-180-070", "uo-180-180-095", "uo-050-180-180", "uo-060-180-180", "uo-070-180-180", "uo-145-180-180",
        "uo-180-180-180"]  # the longest first: two workers finish together
ROOT = Path(__file__).resolve().parents[1]


def settings():
    from omegaconf import OmegaConf
    cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "forecast_settings" / "default.yaml"))
    if os.environ.get("FORECAST_MAX_EVALUATIONS"):  # --max-evaluations, passed to the worker processes
        cfg["calibration"]["max_evaluations"] = int(os.environ["FORECAST_MAX_EVALUATIONS"])
    if os.environ.get("FORECAST_MODELS"):  # --models: the first steps of the ladder only
        names = os.environ["FORECAST_MODELS"].split(",")
        unknown = [n for n in names if n not in cfg["models"]]
        if unknown:
            raise SystemExit(f"--models: unknown model '{unknown[0]}'; the ladder has {', '.join(cfg['models'])}")
        cfg["models"] = {n: m for n, m in cfg["models"].items() if n in names}
    return cfg


def fields_of(run: str, frames, data_root: str):
    """The run's fields as crowd-pinn-forecast reads them, converted once per study: kept as a
    pickle under FORECAST_FIELDS_CACHE (default: a folder in the system's temp dir), keyed by the
    data config, the run file's size and modification time, so a changed converter or file
    converts again."""
    import hashlib
    import pickle
    import tempfile

    from omegaconf import OmegaConf
    from crowd_pinn.data.trajectories import to_dataset
    from crowd_pinn.forecast import GridFields
    d = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "data" / "hermes_corridor.yaml"))
    d.update(root=data_root, run=f"{run}.txt", frames=frames)
    source = Path(data_root) / f"{run}.txt"
    code = b"".join((ROOT / "crowd_pinn" / "data" / name).read_bytes() for name in ("kernel.py", "trajectories.py", "doors.py"))
    key = hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode() + code
                         + f"{source.stat().st_size}:{source.stat().st_mtime_ns}".encode()).hexdigest()[:16]
    cache = Path(os.environ.get("FORECAST_FIELDS_CACHE", Path(tempfile.gettempdir()) / "crowd_pinn_forecast_fields"))
    path = cache / f"{run}_{key}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    f = GridFields.of(to_dataset(d), run)
    f.name = run
    cache.mkdir(parents=True, exist_ok=True)
    part = path.with_suffix(f".{os.getpid()}.part")
    part.write_bytes(pickle.dumps(f))
    part.replace(path)  # whole or absent: a worker never reads a half-written file
    return f


def start(run: str, window: str, data_root: str):
    """A worker's set-up: one torch thread, the settings, the run's fields and its split."""
    import torch
    torch.set_num_threads(1)
    s = settings()
    f = fields_of(run, "steady" if window == "steady" else None, data_root)
    return s, f, f.split_index(s["heldout_share"]), time.time()


def write_whole(path: Path, rec: dict) -> None:
    """The JSON record whole or not at all: another job of the study may be reading it."""
    part = path.with_suffix(f".{os.getpid()}.part")
    part.write_text(json.dumps(rec, indent=1))
    part.replace(path)


def save(out: str, name: str, rec: dict, t0: float, what: str) -> dict:
    rec["wall_s"] = time.time() - t0
    write_whole(Path(out) / name, rec)
    print(f"{name}: {what}, {rec['wall_s']:.0f} s", flush=True)
    return rec


def one(job):
    from crowd_pinn.forecast.study import best_baseline, far_distance, ladder_specs, run_table
    run, window, data_root, out = job
    s, f, split, t0 = start(run, window, data_root)
    rows, chosen = run_table(f, split, ladder_specs(s["models"], s["start"]), s["exit"], s["calibration"], s["min_gain"],
                             far_from_ends=s.get("far_from_ends_m"))
    best, best_far = best_baseline(rows), best_baseline(rows, far=True)
    rec = {"run": run, "window": window, "chosen": chosen, "best_baseline": best, "best_baseline_far": best_far,
           "boundary_data": f.scenario.extra.get("boundary_data"), "far_distance_m": far_distance(f, s.get("far_from_ends_m")),
           "rows": [r.record(best, best_far) for r in rows]}
    return save(out, f"{run}_{window}.json", rec, t0, f"chosen {chosen}")


# The joint fit over six runs costs six single-run fits per simulation. It starts from the
# median of the six runs' own calibrated values of the model (the left-out run's never enters)
# and uses every second shooting window of each run: six runs give 3x the windows of one. It
# runs to the same tolerances as a single-run fit.
TRANSFER_SPACING = 2


def others_median(out: str, names: list[str], window: str, model: str) -> dict:
    """The median over ``names`` of their single-run calibrated values of ``model`` (tables phase)."""
    values: dict[str, list[float]] = {}
    for name in names:
        path = Path(out) / f"{name}_{window}.json"
        if not path.exists():
            continue
        row = next((r for r in json.loads(path.read_text())["rows"] if r["name"] == model), None)
        for key, value in (row or {}).get("parameters", {}).items():
            values.setdefault(key, []).append(value)
    return {key: float(np.median(v)) for key, v in values.items()}


def regime(run: str) -> str:
    """From the file name uo-<entrance>-<corridor>-<exit> (cm): which end limits the flow."""
    entrance, corridor, exit = (int(v) for v in run.split("-")[1:4])
    return "exit-limited" if exit < corridor else "entrance-limited" if entrance < corridor else "unconstricted"


def transfer_name(run: str, window: str, within: bool, effects: tuple = ()) -> str:
    """The record of one leave-one-run-out forecast: the ladder model's, or with ``effects`` added."""
    return f"{run}_{window}_{'regime_' if within else ''}transfer{''.join('+' + e for e in effects)}.json"


def with_effects(spec, effects: tuple):
    """``spec`` with library ``effects`` added, their strength parameters free from their initial values."""
    from crowd_pinn.forecast.calibrate import ModelSpec, get_effect_init
    from crowd_pinn.model import get_effect
    if not effects:
        return spec
    free = [k for e in effects for k in get_effect(e).parameters if k not in get_effect(e).constants]
    return ModelSpec(f"{spec.name}+{'+'.join(effects)}", spec.first_order, spec.effects + tuple(effects),
                     spec.free + tuple(free), {**spec.values, **{k: get_effect_init(k) for k in free}})


def transfer(job):
    """Leave-one-run-out: calibrate the named model (with ``effects`` added) on the other runs
    (``within``: only those of the run's regime), forecast ``run``."""
    from crowd_pinn.forecast.study import best_baseline, ladder_specs, run_table
    run, window, data_root, out, model, within, effects = job
    names = [r for r in RUNS if r != run and (not within or regime(r) == regime(run))]
    if not names:
        print(f"{run}: no other run of its regime ({regime(run)}), no transfer within it", flush=True)
        return None
    s, target, split, t0 = start(run, window, data_root)
    others = [fields_of(r, "steady" if window == "steady" else None, data_root) for r in names]
    ends = [o.split_index(s["heldout_share"]) for o in others]
    start_values = {**s["start"], **others_median(out, names, window, model)}
    spec = [with_effects(sp, tuple(effects)) for sp in ladder_specs(s["models"], start_values) if sp.name == model]
    calibration = {**s["calibration"], "every": s["calibration"]["every"] * TRANSFER_SPACING}
    rows, _ = run_table(target, split, spec, s["exit"], calibration, 0.0, runs=others, ends=ends,
                        far_from_ends=s.get("far_from_ends_m"))
    best, best_far = best_baseline(rows), best_baseline(rows, far=True)
    rec = {"run": run, "window": window, "model": spec[0].name, "calibrated_on": names, "start": start_values,
           "calibration": calibration, "best_baseline": best, "best_baseline_far": best_far,
           "rows": [r.record(best, best_far) for r in rows],
           "within": regime(run) if within else None}
    return save(out, transfer_name(run, window, within, tuple(effects)), rec, t0, "transfer")


def intervals(job):
    """The chosen model's 90 % block-bootstrap intervals, refitted from its calibrated values."""
    from crowd_pinn.forecast.calibrate import Calibration, ModelSpec, bootstrap
    run, window, data_root, out, replicates = job
    rec = json.loads((Path(out) / f"{run}_{window}.json").read_text())
    row = next(r for r in rec["rows"] if r["name"] == rec["chosen"])
    s, f, split, t0 = start(run, window, data_root)
    spec = ModelSpec(row["name"], row["first_order"], tuple(row["effects"]), tuple(row["parameters"]), dict(s["start"]))
    cal = Calibration(spec, row["parameters"], row["calibration_cost"], row["evaluations"])
    spans = bootstrap([f], [split], cal, replicates, s["calibration"], s["exit"])
    rec["intervals"] = {k: vars(v) for k, v in spans.items()}
    wall = rec["wall_s"]
    rec = save(out, f"{run}_{window}.json", rec, t0, "intervals")
    rec["intervals_wall_s"], rec["wall_s"] = rec["wall_s"], wall
    write_whole(Path(out) / f"{run}_{window}.json", rec)


def figures(job):
    """The forecast maps (measured, baselines, chosen model and its error) and the error over
    forecast time of one run's table, its model rows re-simulated from the recorded parameters."""
    from crowd_pinn.forecast.calibrate import ModelSpec
    from crowd_pinn.forecast.report import forecast_figures
    from crowd_pinn.forecast.scoring import rmse
    from crowd_pinn.forecast.study import Row, baseline_rows, model_forecast

    run, window, data_root, out = job
    rec = json.loads((Path(out) / f"{run}_{window}.json").read_text())
    s, f, split, t0 = start(run, window, data_root)
    rows = baseline_rows(f, split, s["exit"])
    for r in rec["rows"]:
        if r["kind"] == "calibrated":
            spec = ModelSpec(r["name"], r["first_order"], tuple(r["effects"]), tuple(r["parameters"]), dict(s["start"]))
            rows.append(Row(r["name"], "calibrated", model_forecast(f, split, spec, r["parameters"], s["exit"])))
    truth, mask = f.values[split - 1:], f.interior()
    for row in rows:
        row.scores = rmse(row.forecast[1:], truth[1:], mask)
    again = {r.name: r.scores["rho"] for r in rows}
    assert all(abs(again[r["name"]] - r["rmse_rho"]) < 1e-9 for r in rec["rows"]), "the re-simulated rows differ"
    where = Path(out) / "figures" / run
    where.mkdir(parents=True, exist_ok=True)
    paths = forecast_figures(where, f, split, rows, rec["chosen"])
    print(f"{run}: {', '.join(str(p) for p in paths)}, {time.time() - t0:.0f} s", flush=True)


# The PINN row's fit: the diagnosis's base fit (natgrad, float64, 512 Gramian rows, 150 iterations)
PINN_FIT = ["optimizer=natgrad", "optimizer.iterations=150", "optimizer.rows=512", "optimizer.damping_decay=0.95"]


def pinn(job):
    """The PINN's own extrapolation as a row of its own: crowd-pinn-train on the run with the
    forecast window held out (data.heldout_window), its network evaluated on the held-out grid
    and scored on the same interior cells as the table's rows."""
    import subprocess
    import sys
    import tempfile
    from crowd_pinn.forecast.pinn_row import pinn_extrapolation
    from crowd_pinn.forecast.scoring import rmse
    run, window, data_root, out = job
    s, f, split, t0 = start(run, window, data_root)
    work = Path(os.environ.get("FORECAST_PINN_DIR", Path(tempfile.gettempdir()) / "crowd_pinn_forecast_pinn"))
    run_dir = work / f"{run}_{window}"
    if not (run_dir / "checkpoint.pt").exists():
        t_split, t_end = float(f.times[split]), float(f.times[-1])
        cmd = [str(Path(sys.executable).parent / "crowd-pinn-train"), "data=hermes_corridor", f"data.root={data_root}",
               f"data.run={run}.txt", f"data.frames={'steady' if window == 'steady' else 'null'}",
               f"data.heldout_window=[{t_split:.4f},{t_end + 1:.4f}]", "trainer.threads=1", "trainer.progress=false",
               f"hydra.run.dir={run_dir}", f"tracking.uri=sqlite:///{work.resolve()}/mlflow.db",
               "trainer.checkpoint_every=50", *PINN_FIT]  # the row reads the network from the checkpoint
        work.mkdir(parents=True, exist_ok=True)
        with open(work / f"{run}_{window}.stdout.txt", "w") as log:
            subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=True)
    forecast = pinn_extrapolation(run_dir, f, split)
    truth, mask = f.values[split - 1:], f.interior()
    scores = rmse(forecast[1:], truth[1:], mask)
    best = json.loads((Path(out) / f"{run}_{window}.json").read_text())["best_baseline"]
    fit = json.loads((run_dir / "result.json").read_text())
    rec = {"run": run, "window": window, "fit": PINN_FIT, "params": fit["params"], "fit_wall_s": fit["wall_s"],
           **{f"rmse_{k}": float(v) for k, v in scores.items()},
           **{f"ratio_{k}": float(scores[k] / best[k]) for k in scores if best.get(k)}}
    return save(out, f"{run}_{window}_pinn.json", rec, t0, f"PINN rho {scores['rho']:.4f}")


def far_cell(row: dict) -> str:
    """The row's rho / vx ratios on the far cells, or 'not scored' for a record without them."""
    if "ratio_far_rho" not in row:
        return "not scored"
    return f"{row['ratio_far_rho']:.2f} / {row.get('ratio_far_vx', float('nan')):.2f}"


def fmt_ratio(row, key):
    return f"{row[f'rmse_{key}']:.4f} ({row.get(f'ratio_{key}', float('nan')):.2f})"


def report(out: Path, window: str) -> str:
    """The markdown tables of docs/real-data.md from the JSON files."""
    from crowd_pinn.forecast.report import fit_phrase
    recs = [json.loads((out / f"{r}_{window}.json").read_text()) for r in RUNS if (out / f"{r}_{window}.json").exists()]
    if not recs:
        return ""
    sensors = sorted({str(rec.get("boundary_data") or "kernel") for rec in recs})
    far = sorted({float(rec.get("far_distance_m") or 2.0) for rec in recs})
    lines = [f"### Forecast of the held-out last quarter ({window} window, boundary data: {', '.join(sensors)}): "
             "rho and vx RMSE (ratio to the best baseline)", "",
             f"Far cells: at least {', '.join(f'{d:g}' for d in far)} m from both open ends; each ratio there is to the "
             "best baseline on the same cells.", "",
             "| run | persistence | per-cell mean | Weidmann LWR | chosen model | chosen | chosen, far cells: rho / vx ratio "
             "| PINN extrapolation |",
             "|---|---|---|---|---|---|---|---|"]
    for rec in recs:
        by = {r["name"]: r for r in rec["rows"]}
        best = by[rec["chosen"]]
        cells = [f"{by[n]['rmse_rho']:.4f} / {by[n]['rmse_vx']:.3f}" for n in ("persistence", "per_cell_mean", "weidmann_lwr")]
        f_pinn = out / f"{rec['run']}_{window}_pinn.json"
        net = json.loads(f_pinn.read_text()) if f_pinn.exists() else None
        pinn_cell = f"{fmt_ratio(net, 'rho')} / {fmt_ratio(net, 'vx')}" if net else "not run"
        lines.append(f"| {rec['run']} | " + " | ".join(cells) +
                     f" | **{best['rmse_rho']:.4f}** ({best['ratio_rho']:.2f}) / {best['rmse_vx']:.3f} ({best['ratio_vx']:.2f}) | "
                     f"{rec['chosen']} | {far_cell(best)} | {pinn_cell} |")
    names = list(dict.fromkeys(r["name"] for rec in recs for r in rec["rows"] if r["kind"] == "calibrated"))
    lines += ["", "### The loop on each run: calibration cost (residual) / held-out rho RMSE, step by step; "
              "before (the base model, bellomo_dogbe) and after (the chosen model)", "",
              "| run | " + " | ".join(names) + " | kept | residual before → after | rho RMSE before → after |",
              "|---|" + "---|" * (len(names) + 3)]
    for rec in recs:
        by = {r["name"]: r for r in rec["rows"] if r["kind"] == "calibrated"}
        cells = [f"{by[n]['calibration_cost']:.3f} / {by[n]['rmse_rho']:.4f}" if n in by else "-" for n in names]
        base, chosen = by[names[0]], by.get(rec["chosen"], by[names[0]])
        lines.append(f"| {rec['run']} | " + " | ".join(cells) + " | " + ", ".join(n for n in names if n in by and by[n]["kept"])
                     + f" | {base['calibration_cost']:.3f} → {chosen['calibration_cost']:.3f} | "
                       f"{base['rmse_rho']:.4f} → {chosen['rmse_rho']:.4f} |")
    lines += ["", "### Parameters of the chosen model, with 90 % block-bootstrap intervals", "",
              "| run | model | parameters (interval) | not identified | fit |", "|---|---|---|---|---|"]
    for rec in recs:
        row = next(r for r in rec["rows"] if r["name"] == rec["chosen"])
        spans = rec.get("intervals", {})
        par = ", ".join(f"{k} {v:.3g}" + (f" [{spans[k]['low']:.3g}, {spans[k]['high']:.3g}]" if k in spans else "")
                        for k, v in row["parameters"].items())
        bad = ", ".join(f"{k} ({v['why']})" for k, v in spans.items() if not v["identified"]) or ("-" if spans else "not run")
        lines.append(f"| {rec['run']} | {rec['chosen']} | {par} | {bad} | {fit_phrase(row)} |")
    variants = sorted({p.name.split("transfer", 1)[1][:-len(".json")] for p in out.glob(f"*_{window}_*transfer*.json")})
    for kind, title in (("", "calibrated on the six other runs"), ("regime_", "calibrated on the other runs of its regime")):
        for added in variants:
            lines += transfer_lines(out, window, kind, added, title)
    return "\n".join(lines) + "\n"


def transfer_lines(out: Path, window: str, kind: str, added: str, title: str) -> list[str]:
    """The leave-one-run-out table of one variant (``kind``: "" or "regime_"; ``added``: "" or
    "+effect..."), or nothing when no run has it."""
    from crowd_pinn.forecast.report import fit_phrase
    paths = [out / f"{r}_{window}_{kind}transfer{added}.json" for r in RUNS]
    transfers = [json.loads(p.read_text()) for p in paths if p.exists()]
    if not transfers:
        return []
    lines = ["", f"### Leave-one-run-out ({transfers[0].get('model', 'pressure')}): {title}, forecasting this one", "",
             "| run | calibrated on | best baseline rho / vx | transferred model rho (ratio) / vx (ratio) "
             "| far cells: rho / vx ratio | fit | parameters |",
             "|---|---|---|---|---|---|---|"]
    for rec in transfers:
        row = next(r for r in rec["rows"] if r["kind"] == "calibrated")
        par = ", ".join(f"{k} {v:.3g}" for k, v in row["parameters"].items())
        on = "the six others" if not kind else ", ".join(rec["calibrated_on"])
        lines.append(f"| {rec['run']} | {on} | {rec['best_baseline']['rho']:.4f} / {rec['best_baseline']['vx']:.3f} | "
                     f"{fmt_ratio(row, 'rho')} / {fmt_ratio(row, 'vx')} | {far_cell(row)} | {fit_phrase(row)} | {par} |")
    return lines


def committed_report() -> str:
    """The tables of the committed study (benchmarks/results/forecast/, steady window): what
    docs/real-data.md's FORECAST block and table.md show (tests/test_studies.py)."""
    return report(ROOT / "benchmarks" / "results" / "forecast", "steady")


def call(job):
    """(function, arguments) of one study job, for a pool map over jobs of several phases."""
    function, arguments = job
    return function(arguments)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "forecast"))
    ap.add_argument("--runs", nargs="*", default=RUNS)
    ap.add_argument("--windows", nargs="*", default=["steady", "full"])
    ap.add_argument("--max-evaluations", type=int, default=None, help="residual evaluations per fit (conf: forecast.calibration.max_evaluations)")
    ap.add_argument("--phases", nargs="*", default=["tables", "transfer", "intervals", "report"])
    ap.add_argument("--models", default=None, help="comma-separated ladder steps to run (conf: all of forecast.models)")
    ap.add_argument("--replicates", type=int, default=8, help="bootstrap replicates (intervals)")
    ap.add_argument("--transfer", default="pressure", help="the ladder model for leave-one-run-out ('' skips it)")
    ap.add_argument("--transfer-effects", nargs="*", default=[],
                    help="library effects added to the --transfer model, their strength free (records of their own)")
    ap.add_argument("--within-regime", action="store_true",
                    help="leave-one-run-out within the run's regime (entrance- or exit-limited) instead of all others")
    ap.add_argument("--data-root", default=os.environ.get("CROWD_PINN_REAL_DATA", str(
        ROOT.parent / "shared" / "data" / "real" / "hermes-2009-unidirectional-corridor")))
    a = ap.parse_args()
    if a.max_evaluations:
        os.environ["FORECAST_MAX_EVALUATIONS"] = str(a.max_evaluations)
    if a.models:
        os.environ["FORECAST_MODELS"] = a.models
        settings()  # an unknown name stops here, before any worker starts
    Path(a.out).mkdir(parents=True, exist_ok=True)
    jobs = [(r, w, a.data_root, a.out) for w in a.windows for r in a.runs]
    if "pinn" in a.phases:  # the PINN runs' store, created once before parallel jobs would race for it
        import tempfile
        from crowd_pinn.tracking.store import ensure_experiment
        work = Path(os.environ.get("FORECAST_PINN_DIR", Path(tempfile.gettempdir()) / "crowd_pinn_forecast_pinn"))
        work.mkdir(parents=True, exist_ok=True)
        os.environ["CROWD_PINN_EXPERIMENT_ID"] = ensure_experiment(f"sqlite:///{work.resolve()}/mlflow.db", "crowd_pinn")
    with Pool(a.jobs) as pool:
        if "tables" in a.phases:
            pool.map(one, jobs, chunksize=1)
        # once the tables are written, the intervals and leave-one-run-out fits wait on nothing:
        # one queue for both, so that no worker idles while the other finishes a phase
        later = []
        if "intervals" in a.phases:
            later += [(intervals, (*j, a.replicates)) for j in jobs]
        if "transfer" in a.phases and a.transfer:
            later += [(transfer, (r, w, a.data_root, a.out, a.transfer, a.within_regime, tuple(a.transfer_effects)))
                      for w in a.windows[:1]
                      for r in a.runs]
        pool.map(call, later, chunksize=1)
        if "figures" in a.phases:
            pool.map(figures, jobs, chunksize=1)
        if "pinn" in a.phases:
            pool.map(pinn, jobs, chunksize=1)
    if "report" in a.phases:
        text = "".join(report(Path(a.out), w) for w in a.windows)
        (Path(a.out) / "table.md").write_text(text)
        print(text)
        if Path(a.out).resolve() == (ROOT / "benchmarks" / "results" / "forecast").resolve():
            replace_block(ROOT / "docs" / "real-data.md", "FORECAST", text)  # the page shows the committed file


if __name__ == "__main__":
    main()
