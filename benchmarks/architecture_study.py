"""Table II of the paper at full length: crowd-pinn-train on the reference problem for depth 2-5 x
width 32, 64, 96, 128 (16 networks), in segments that resume from their checkpoints, so a study
longer than one sitting goes on where it stopped; writes the table of docs/results.md.

    python benchmarks/architecture_study.py --out study/architecture [--jobs 2] [--until 10:20]
        [--only 2x32,3x64] [--extra optimizer=natgrad ...] [--table-only]
        [--block TABLE2] [--figure docs/figures/table2_adam.png]

Each network runs in ``OUT/dDEPTH_wWIDTH/seg1, seg2, ...``: a segment ends at the run's last
iteration or at ``--until`` (trainer.max_wall_s, with a checkpoint), and the next one resumes from
that checkpoint (trainer.resume). The networks run cheapest first (the step cost grows with
(depth - 1) width^2), ``--jobs`` at a time with one torch thread each. The table has, per network:
alpha-hat, eps_alpha %, c-hat, eps_c %, the paper's score eps_alpha + eps_c, the iterations done,
the wall seconds over all segments, the first logged iteration with both errors under 1 %, and the
held-out RMSE; a network not yet at its last iteration is marked as such. A network with no folder
in OUT keeps its row from the docs block, as it was measured in an earlier sitting (a fresh
checkout has no study/), until it runs again. The figure plots the
score against the width, a line per depth (open markers: not at the last iteration yet).
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import block_text, replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

DEPTHS, WIDTHS = (2, 3, 4, 5), (32, 64, 96, 128)
MIN_SEGMENT_S = 120.0  # a segment shorter than this would spend most of its time starting up


def networks() -> list[tuple[int, int]]:
    """(depth, width), cheapest step first."""
    return sorted(((d, w) for d in DEPTHS for w in WIDTHS), key=lambda dw: ((dw[0] - 1) * dw[1] ** 2, dw))


def chosen(only: str) -> list[tuple[int, int]]:
    """The networks named in ``--only`` ("2x32,3x64"), cheapest first; all 16 when it is empty."""
    if not only.strip():
        return networks()
    try:
        wanted = {tuple(int(v) for v in item.lower().split("x")) for item in only.split(",") if item.strip()}
    except ValueError:
        sys.exit(f"--only {only!r}: name networks as DEPTHxWIDTH, e.g. --only 2x32,3x64")
    unknown = wanted - set(networks())
    if unknown:
        sys.exit(f"--only: {sorted(unknown)} are not in Table II (depth {DEPTHS}, width {WIDTHS})")
    return [dw for dw in networks() if dw in wanted]


def segments(d: Path) -> list[Path]:
    return sorted((p for p in d.glob("seg*") if p.is_dir()), key=lambda p: int(p.name[3:]))


def last_result(d: Path) -> dict | None:
    for seg in reversed(segments(d)):
        f = seg / "result.json"
        if f.exists():
            return json.loads(f.read_text()) | {"segment": seg.name}
    return None


def last_checkpoint(d: Path) -> Path | None:
    """The newest segment's checkpoint (a segment ended by --until or a signal keeps one)."""
    return next((s / "checkpoint.pt" for s in reversed(segments(d)) if (s / "checkpoint.pt").exists()), None)


def total_wall_s(d: Path) -> float:
    """Fitting wall seconds over all segments: the last history row's wall_s, which a resumed run
    carries on from its checkpoint (a segment stopped by a signal counts up to its checkpoint)."""
    for seg in reversed(segments(d)):
        f = seg / "history.csv"
        if f.exists():
            rows = list(csv.DictReader(f.open()))
            if rows:
                return float(rows[-1]["wall_s"])
    return float("nan")


def target_iterations(d: Path) -> int | None:
    """The run's own iteration budget, from the first segment's config.yaml."""
    segs = segments(d)
    cfg = segs[0] / "config.yaml" if segs else None
    if not cfg or not cfg.exists():
        return None
    import yaml
    c = yaml.safe_load(cfg.read_text())
    opt_it = (c.get("optimizer") or {}).get("iterations")
    return int(opt_it if opt_it is not None else c["trainer"]["iterations"])


def finished(d: Path) -> bool:
    r, n = last_result(d), target_iterations(d)
    return r is not None and n is not None and r["iterations"] >= n


def run_segment(depth: int, width: int, out: Path, deadline: float | None, extra: list[str]):
    """One segment of one network, resuming from the previous segment's checkpoint."""
    d = out / f"d{depth}_w{width}"
    if finished(d):
        return depth, width, "done", 0.0
    left = None if deadline is None else deadline - time.time()
    if left is not None and left < MIN_SEGMENT_S:
        return depth, width, "no time left", 0.0
    segs = segments(d)
    previous = last_checkpoint(d)
    seg = d / f"seg{len(segs) + 1}"
    d.mkdir(parents=True, exist_ok=True)
    cmd = [str(Path(sys.executable).parent / "crowd-pinn-train"), f"model.depth={depth}", f"model.width={width}",
           "trainer.progress=false", "trainer.threads=1", f"hydra.run.dir={seg}",
           f"tracking.uri=sqlite:///{out.resolve()}/mlflow.db", *extra]
    if previous is not None:
        cmd.append(f"trainer.resume={previous.resolve()}")
    if left is not None:
        cmd.append(f"trainer.max_wall_s={left - 60:.0f}")  # a minute for start-up and the report
    t = time.perf_counter()
    with open(d / f"{seg.name}.stdout.txt", "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode
    return depth, width, f"rc {rc}", time.perf_counter() - t


def first_under(d: Path, percent: float) -> int | None:
    """The first logged iteration with both relative errors under ``percent`` %, over all segments."""
    for seg in segments(d):
        f = seg / "history.csv"
        if not f.exists():
            continue
        for row in csv.DictReader(f.open()):
            ea, ec = row.get("rel_error_alpha"), row.get("rel_error_c")
            if ea and ec and max(float(ea), float(ec)) < percent / 100:
                return int(float(row["iteration"]))
    return None


def stopped_row(d: Path, depth: int, width: int, thresholds=(1.0,)) -> str | None:
    """The table row of a network with no finished segment: its last checkpoint's logged values (a
    segment stopped by a signal keeps one); None where it has none."""
    ckpt = last_checkpoint(d)
    if ckpt is None:
        return None
    import torch
    state = torch.load(ckpt, weights_only=False)
    row = state["history"][-1]  # the last logged iteration, at or before the checkpoint's
    ea, ec = 100 * row["rel_error_alpha"], 100 * row["rel_error_c"]
    n = target_iterations(d)
    return (f"| {depth} x {width} | {row['alpha']:.5f} | {ea:.3f} | {row['c']:.5f} | {ec:.3f} | {ea + ec:.3f} | "
            f"{int(state['iteration']):,} of {n:,} (stopped; resumes from its checkpoint; values at {int(row['iteration']):,}) | {row['wall_s']:.0f} |" + " |" * (len(thresholds) + 1))


def study_row(d: Path, depth: int, width: int, thresholds=(1.0,)) -> str | None:
    """The table row of one network from its study folder; None where it has not run there."""
    r = last_result(d)
    if r is None:
        return stopped_row(d, depth, width, thresholds)
    ea, ec = 100 * r["rel_error"]["alpha"], 100 * r["rel_error"]["c"]
    n = target_iterations(d)
    its = f"{r['iterations']:,}" + ("" if n and r["iterations"] >= n else f" of {n:,} (unfinished)")
    h = r["heldout_rmse"]
    reached = [first_under(d, percent) for percent in thresholds]
    return (f"| {depth} x {width} | {r['params']['alpha']:.5f} | {ea:.3f} | {r['params']['c']:.5f} | {ec:.3f} | "
            f"{ea + ec:.3f} | {its} | {total_wall_s(d):.0f} | "
            + "".join("– | " if it is None else f"{it:,} | " for it in reached)
            + f"{h['rho']:.1e} / {h['vx']:.1e} / {h['vy']:.1e} |")


def row_cells(row: str) -> list[str]:
    return [cell.strip() for cell in row.strip().strip("|").split("|")]


def row_network(row: str) -> tuple[int, int] | None:
    """(depth, width) of a table row ("| 3 x 64 | ..."), None for any other line."""
    try:
        depth, width = (int(v) for v in row_cells(row)[0].split("x"))
    except ValueError:
        return None
    return depth, width


def row_finished(row: str) -> bool:
    """A row at its run's last iteration: the iterations column holds no "N of M"."""
    return " of " not in row_cells(row)[6]


def row_measured(row: str) -> bool:
    return row_cells(row)[1] != "not run"


def earlier_rows(page: Path, block: str) -> dict[tuple[int, int], str]:
    """The measured rows of the table already in ``page``'s block: a study spread over sittings
    whose folders were not all kept (a fresh checkout has no study/) keeps those rows, as they were
    measured, until the network runs again."""
    text = block_text(page, block) or ""
    rows = {}
    for line in text.splitlines():
        network = row_network(line) if line.startswith("|") else None
        if network in set(networks()) and row_measured(line):
            rows[network] = line
    return rows


def table_rows(out: Path, earlier: dict[tuple[int, int], str] | None = None,
               thresholds=(1.0,)) -> dict[tuple[int, int], str]:
    """(depth, width) -> row, all 16 networks. The study folder's row wins, except that an earlier
    row at the last iteration wins over a study row that is not (a rerun still under way)."""
    earlier = earlier or {}
    rows = {}
    for depth, width in sorted(networks()):
        here, before = study_row(out / f"d{depth}_w{width}", depth, width, thresholds), earlier.get((depth, width))
        if here is None or (before is not None and row_finished(before) and not row_finished(here)):
            here = before
        rows[depth, width] = here or f"| {depth} x {width} | not run |" + " |" * (7 + len(thresholds))
    return rows


def render(rows: dict[tuple[int, int], str], thresholds=(1.0,)) -> str:
    """The markdown table of ``table_rows``: a "to P % (it.)" column per threshold P (the first
    logged iteration with both errors under P %)."""
    reached = "".join(f"to {percent:g} % (it.) | " for percent in thresholds)
    head = ("| depth x width | alpha-hat | eps_alpha % | c-hat | eps_c % | score % | iterations | wall s | "
            + reached + "held-out RMSE rho / vx / vy |\n|" + "---|" * (9 + len(thresholds)) + "\n")
    return head + "\n".join(rows.values()) + "\n"


def table(out: Path, earlier: dict[tuple[int, int], str] | None = None, thresholds=(1.0,)) -> str:
    return render(table_rows(out, earlier, thresholds), thresholds)


def points_of(rows: dict[tuple[int, int], str]) -> dict[int, list[tuple[int, float, bool]]]:
    """depth -> [(width, eps_alpha + eps_c in %, at the last iteration)] for every measured row of
    the table: the figure shows what the table says."""
    points = {}
    for (depth, width), row in rows.items():
        if row_measured(row):
            points.setdefault(depth, []).append((width, float(row_cells(row)[5]), row_finished(row)))
    return points


def score_points(out: Path, earlier: dict[tuple[int, int], str] | None = None) -> dict[int, list[tuple[int, float, bool]]]:
    return points_of(table_rows(out, earlier))


def figure(points: dict[int, list[tuple[int, float, bool]]], path: Path, title: str) -> bool:
    """The score against the width (``points_of``), a line per depth; False (and no file) with
    nothing to plot."""
    if not points:
        return False
    import matplotlib
    import matplotlib.ticker
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for depth, pts in sorted(points.items()):
        line, = ax.plot([w for w, _, _ in pts], [s for _, s, _ in pts], "-", label=f"depth {depth}")
        for w, score, done in pts:
            ax.plot([w], [score], "o", color=line.get_color(), mfc=line.get_color() if done else "white", ms=7)
    ax.set(xscale="log", yscale="log", xlabel="width", ylabel="eps_alpha + eps_c (%)", title=title)
    ax.set_xticks(WIDTHS, [str(w) for w in WIDTHS])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    for axis in (ax.yaxis,):
        axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        axis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def deadline_of(until: str | None) -> float | None:
    if not until:
        return None
    hh, mm = (int(v) for v in until.split(":"))
    now = dt.datetime.now()
    at = now.replace(hour=hh, minute=mm, second=0, microsecond=0)
    if at <= now:
        at += dt.timedelta(days=1)
    return at.timestamp()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("study/architecture"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--until", default=None, help="HH:MM local time: every segment ends by then, with a checkpoint")
    ap.add_argument("--only", default="", help="DEPTHxWIDTH,... : run just these networks (the table keeps all 16)")
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--docs", default=str(Path(__file__).resolve().parents[1] / "docs" / "results.md"),
                    help="the page whose --block gets the table ('' leaves it)")
    ap.add_argument("--block", default="TABLE2", help="the marker of the table's block in --docs")
    ap.add_argument("--figure", type=Path, default=None,
                    help="where the score figure goes (default: OUT/table2.png)")
    ap.add_argument("--title", default=None, help="the figure's title (default: from --extra)")
    ap.add_argument("--thresholds", default="1", help="P,...: a 'to P %%' column per threshold, e.g. 1,0.1,0.01")
    ap.add_argument("--extra", nargs="*", default=[], help="more crowd-pinn-train overrides, e.g. optimizer=natgrad")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.table_only:
        from crowd_pinn.tracking.store import ensure_experiment  # once, before the parallel jobs
        os.environ["CROWD_PINN_EXPERIMENT_ID"] = ensure_experiment(f"sqlite:///{a.out.resolve()}/mlflow.db", "crowd_pinn")
        deadline = deadline_of(a.until)
        with ThreadPoolExecutor(a.jobs) as ex:
            for depth, width, status, wall in ex.map(lambda dw: run_segment(*dw, a.out, deadline, a.extra),
                                                     chosen(a.only)):
                print(f"{depth} x {width}: {status}, {wall:.0f} s", flush=True)
    earlier = earlier_rows(Path(a.docs), a.block) if a.docs else {}
    try:
        thresholds = tuple(float(v) for v in a.thresholds.split(","))
    except ValueError:
        sys.exit(f"--thresholds {a.thresholds!r}: give percentages separated by commas, e.g. --thresholds 1,0.1,0.01")
    rows = table_rows(a.out, earlier, thresholds)
    kept = [(d, w) for (d, w), row in rows.items() if row == earlier.get((d, w)) and not finished(a.out / f"d{d}_w{w}")]
    if kept:
        print(f"rows kept from {a.docs} ({a.block}; {a.out} has no finished run of them): "
              + ", ".join(f"{d}x{w}" for d, w in kept))
    t = render(rows, thresholds)
    (a.out / "table.md").write_text(t)
    print(t)
    title = a.title or "Table II: " + (" ".join(a.extra) if a.extra else "Adam, 15,000 iterations")
    if figure(points_of(rows), a.figure or a.out / "table2.png", title):
        print(f"figure: {a.figure or a.out / 'table2.png'}")
    if a.docs and not replace_block(Path(a.docs), a.block, t):
        print(f"{a.docs}: no <!-- {a.block} --> block; the table is in {a.out / 'table.md'}")


if __name__ == "__main__":
    main()
