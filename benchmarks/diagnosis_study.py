"""The diagnosis study: crowd-pinn-diagnose on synthetic data sets with an undeclared effect in
them (one per library effect), none, one outside the library and a noisy one; writes the tables of
docs/diagnosis.md. Each set is a data option (conf/data/hidden_*.yaml) with overrides; the fits use
the command's default configuration unless --extra says otherwise (diagnosis=adam: the earlier one).

    python benchmarks/diagnosis_study.py --out study/diagnosis [--sets main,detection,null,outside]
                                         [--jobs 2] [--only pressure,none] [--extra k=v ...]

Set groups: ``main``, the eight sets of the first study; ``detection``, each library effect at 1/3
and 1/9 of its magnitude there (the detection limit; ``detection.png`` plots it); ``null``, the
no-effect set over two more seeds of the data and the fit; ``outside``, slow-downs no library entry
describes, of other shapes and strengths than slow_zone (a band across the corridor, a mild zone,
two zones), and the simulator-only entries of crowd_pinn.data.unmodelled: a zone
that forms after 1 s, a band that slows people for 1.2 s, a side door and a stair feeding people
in (sources) and a side exit taking them out (a sink); ``forced``, the slow_zone and outside sets
with a selection that lets the best candidate through, so the refit test alone decides; ``unseen``,
one set per library effect and a null on corridors unlike the study's (horizons of 4 to 6 s, other
initial states, alpha, c and magnitudes), a hall of another size and speed, and two effects outside
the library on these scenes; ``nulls``, the score test's false-alarm check: 20 sets with no effect on
four scenes at 0-3 % noise (``--results`` with ``--sets nulls`` alone writes its own table,
false_alarms.md and .json, and docs/diagnosis.md's FALSE_ALARMS block).

Runs the diagnoses (--jobs at a time, one torch thread each), then reads every diagnosis.json
under --out and prints / writes the tables (``--table-only`` skips the runs; ``--reuse`` takes
the sets already recorded in --results, for a group run over several sittings).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_blocks  # noqa: E402  (benchmarks/docs_blocks.py)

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
STUDY_VALUE = {"kappa": 0.3, "beta": 1.0, "mu": 0.5, "eta": 1.0, "ell": 1.0}  # the main sets' truths
DETECTION_FACTORS = (1 / 3, 1 / 9)


def detection_sets() -> dict:
    """Each library effect at a fraction of its main-study magnitude: name effect@fraction."""
    out = {}
    for effect in ("pressure", "gradient_avoidance", "viscosity", "density_relaxation", "anticipation"):
        k = EFFECT_PARAM[effect]
        for f in DETECTION_FACTORS:
            out[f"{effect}@{f:.3g}"] = [f"data=hidden_{effect}", f"data.truth.{k}={STUDY_VALUE[k] * f:.6g}"]
    return out


def zones(*boxes) -> str:
    """A data.slow_zones override: each (xa, xb, ya, yb, factor)."""
    items = [f"{{box:[[{xa},{xb}],[{ya},{yb}]],factor:{fac},edge:0.5}}" for xa, xb, ya, yb, fac in boxes]
    return "data.slow_zones=[" + ",".join(items) + "]"


def unmodelled(name: str, box, **kw) -> str:
    """A data.unmodelled override with one entry (crowd_pinn.data.unmodelled): box (xa, xb, ya, yb)."""
    xa, xb, ya, yb = box
    items = [f"name:{name}", f"box:[[{xa},{xb}],[{ya},{yb}]]"]
    items += [f"{k}:[{v[0]},{v[1]}]" if isinstance(v, tuple) else f"{k}:{v}" for k, v in kw.items()]
    return "data.unmodelled=[{" + ",".join(items) + "}]"


GROUPS = {
    "main": SETS,
    "detection": detection_sets(),
    "null": {f"none@seed{k}": ["data=hidden_none", f"data.seed={k}", f"trainer.seed={k}"] for k in (1, 2)},
    "outside": {  # the corridor is 20 m x 10 m; people walk along +x
        "band": ["data=hidden_slow_zone", zones((8, 11, 0, 10, 0.7))],
        "mild_zone": ["data=hidden_slow_zone", zones((12, 16, 3, 7, 0.8))],
        # a small strong zone (x 5-7, y 6-9, factor 0.3) is not a set: the crowd piles up at its
        # upstream edge to rho 4.6 within the 3 s, and the data set is refused (rho above 1)
        "two_zones": ["data=hidden_slow_zone", zones((6, 9, 1, 4, 0.6), (13, 16, 6, 9, 0.6))],
        # data/unmodelled.py: slow-downs that start or stop within the 3 s, sources and sinks
        "timed_zone": ["data=hidden_none", unmodelled("timed_slow_zone", (10, 14, 2, 8), factor=0.4, times=(1.0, 4.0))],
        "pulse_band": ["data=hidden_none", unmodelled("timed_slow_zone", (8, 11, 0, 10), factor=0.5, times=(0.8, 2.0))],
        "side_door": ["data=hidden_none", unmodelled("source", (9, 11, 0, 1.5), rate=0.15)],
        "side_exit": ["data=hidden_none", unmodelled("sink", (12, 15, 8, 10), rate=1.0)],
        "timed_source": ["data=hidden_none", unmodelled("source", (5, 7, 4, 6), rate=0.4, times=(1.0, 2.0))],
    },
}
# The refit test under stress: the out-of-library sets with a selection that lets the best
# candidate through whatever it explains, so that the refit test alone decides what is kept.
FORCED = ["diagnosis/selector=stepwise", "diagnosis.selector.significance=0", "diagnosis.selector.min_explained=0",
             "diagnosis.selector.null_factor=0", "diagnosis.selector.max_effects=1"]
GROUPS["forced"] = {f"{name}_forced": [*ov, *FORCED]
                    for name, ov in {"slow_zone": SETS["slow_zone"], **GROUPS["outside"]}.items()}


def ridges(*items) -> str:
    """A data.initial.ridges override: each (amplitude, y, sigma_y, x_front, width)."""
    body = ",".join(f"{{amplitude:{a},y:{y},sigma_y:{s},x_front:{x},width:{w}}}" for a, y, s, x, w in items)
    return f"data.initial.ridges=[{body}]"


def unseen(effect: str | None, horizon: float, truth: dict, ridge_items, velocity_fraction: float,
           vy_amplitude: float) -> list[str]:
    """The overrides of a set unlike the study's (its horizon, initial state, alpha, c and effect
    magnitude), as the issue's sets on data the project never saw were; ``effect`` None: no effect."""
    data = f"data=hidden_{effect or 'none'}"
    return [data, f"data.domain.t=[0.0,{horizon}]", ridges(*ridge_items),
            f"data.initial.velocity_fraction={velocity_fraction}", f"data.initial.vy_amplitude={vy_amplitude}",
            *(f"data.truth.{k}={v}" for k, v in truth.items())]


# Sets of other horizons, initial states, parameters and magnitudes than the study's, one per
# library effect and a null: the check that the default generalizes beyond the sets it was chosen on.
FIVE_S_RIDGES = [(0.40, 3.0, 1.5, 6.0, 2.0), (0.35, 7.0, 1.8, 11.0, 3.0)]  # the 5 s corridor's null, pressure and band
GROUPS["unseen"] = {
    "none@unseen": unseen(None, 5.0, {"alpha": 1.5, "c": 1.2}, FIVE_S_RIDGES, 0.6, 0.2),
    "pressure@unseen": unseen("pressure", 5.0, {"alpha": 1.5, "c": 1.2, "kappa": 0.3},
                              FIVE_S_RIDGES, 0.6, 0.2),
    "gradient_avoidance@unseen": unseen("gradient_avoidance", 4.0, {"alpha": 2.5, "c": 1.8, "beta": 1.5},
                                        [(0.50, 4.0, 2.0, 8.0, 2.0)], 0.4, 0.25),
    "viscosity@unseen": unseen("viscosity", 6.0, {"alpha": 1.2, "c": 1.5, "mu": 0.2},
                               [(0.45, 2.0, 1.5, 5.0, 2.5), (0.30, 6.5, 2.0, 9.0, 2.0)], 0.5, 0.3),
    "density_relaxation@unseen": unseen("density_relaxation", 4.0, {"alpha": 1.8, "c": 1.3, "eta": 0.6},
                                        [(0.40, 5.0, 2.5, 8.0, 2.0)], 0.7, 0.2),
    "anticipation@unseen": unseen("anticipation", 5.0, {"alpha": 2.2, "c": 1.6, "ell": 0.7},
                                  [(0.45, 3.0, 1.5, 7.0, 2.0), (0.35, 7.5, 1.5, 12.0, 2.5)], 0.5, 0.3),
}
# ... and a hall of another size and speed (14 m x 8 m, v_max 1.2, on a grid of the study's 0.1 m cells)
HALL = ["data.domain.x=[0.0,14.0]", "data.domain.y=[0.0,8.0]", "data.grid=[140,80]", "data.v_max=1.2",
        "data.initial.background=0.1"]
HALL_RIDGES = [(0.45, 2.5, 1.2, 5.0, 1.5), (0.30, 5.5, 1.2, 8.0, 2.0)]
GROUPS["unseen"].update({
    "none@hall": [*unseen(None, 3.5, {"alpha": 1.7, "c": 1.1}, HALL_RIDGES, 0.6, 0.2), *HALL],
    "pressure@hall": [*unseen("pressure", 3.5, {"alpha": 1.7, "c": 1.1, "kappa": 0.2}, HALL_RIDGES, 0.6, 0.2), *HALL],
    "viscosity@hall": [*unseen("viscosity", 3.5, {"alpha": 1.7, "c": 1.1, "mu": 0.3}, HALL_RIDGES, 0.6, 0.2), *HALL],
    # effects outside the library on these scenes: a band on the unseen corridor, a stair feeding the hall
    "band@unseen": [*unseen(None, 5.0, {"alpha": 1.5, "c": 1.2}, FIVE_S_RIDGES, 0.6, 0.2), zones((9, 12, 0, 10, 0.75))],
    "source@hall": [*unseen(None, 3.5, {"alpha": 1.7, "c": 1.1}, HALL_RIDGES, 0.6, 0.2), *HALL,
                    unmodelled("source", (6, 8, 7, 8), rate=0.25)],
})
# The false-alarm check of the score test: sets with no effect on four scenes (the study's corridor
# and three unseen ones: other horizons, initial states, alpha and c), each at five noise draws
# (0-3 % noise, own data and fit seeds). The detection limits do not enter the selection, so they
# are off here (they would add five fits a set).
NULL_SCENES = {
    "corridor": ["data=hidden_none"],
    "corridor5": unseen(None, 5.0, {"alpha": 1.5, "c": 1.2}, FIVE_S_RIDGES, 0.6, 0.2),
    "corridor4": unseen(None, 4.0, {"alpha": 2.5, "c": 1.8}, [(0.50, 4.0, 2.0, 8.0, 2.0)], 0.4, 0.25),
    "corridor6": unseen(None, 6.0, {"alpha": 1.2, "c": 1.5}, [(0.45, 2.0, 1.5, 5.0, 2.5), (0.30, 6.5, 2.0, 9.0, 2.0)],
                        0.5, 0.3),
}
NULL_DRAWS = [("none", 0.0, 11), ("gaussian", 0.01, 12), ("gaussian", 0.02, 13), ("gaussian", 0.03, 14),
              ("gaussian", 0.02, 15)]
GROUPS["nulls"] = {f"null@{scene}-{name}{level:g}-s{seed}": [*ov, f"noise={name}", f"noise.level={level}",
                                                             f"data.seed={seed}", f"trainer.seed={seed}",
                                                             "diagnosis.detection=null"]
                   for scene, ov in NULL_SCENES.items() for name, level, seed in NULL_DRAWS}
ALL_SETS = {name: ov for group in GROUPS.values() for name, ov in group.items()}


def run_one(name, out: Path, threads: int, extra):
    d = out / name
    if (d / "diagnosis.json").exists():
        return name, 0.0, 0
    out.mkdir(parents=True, exist_ok=True)  # the run directory is the command's: it refuses files it did not write
    cmd = [str(Path(sys.executable).parent / "crowd-pinn-diagnose"), *ALL_SETS[name], "trainer.progress=false",
           f"trainer.threads={threads}", f"hydra.run.dir={d}", f"tracking.uri=sqlite:///{out.resolve()}/mlflow.db", *extra]
    t = time.perf_counter()
    with open(out / f"{name}.stdout.txt", "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode
    return name, time.perf_counter() - t, rc


def vnorm(h: dict) -> float:
    return (h["vx"] ** 2 + h["vy"] ** 2) ** 0.5


def parameter_cell(r: dict, k: str | None, after: dict) -> str:
    if not k:
        return "-"
    true = r.get("truth", {}).get(k)
    got = after.get("params", {}).get(k)
    if got is None:
        return f"not fitted ({k} = {true:g})"
    if true is None:  # an effect tried on a set without it (outside the library)
        return f"{k} = {got:.4g} (not in the data)"
    return f"{k} = {got:.4g} ({true:g}, {100 * abs(got - true) / true:.1f} %)"


def table(out: Path, names) -> str:
    """One row per diagnosis: the selection, the refit test's verdict, the effect's parameter, alpha
    and c, held-out RMSE before and after (after: the refit, kept or not), and the wall time."""
    head = ("| data set | selected | refit | effect parameter (true) | alpha err base → aug | c err base → aug | "
            "held-out RMSE rho, v base → refit | unexplained | region (x; y; t) | wall |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for name in names:
        f = out / name / "diagnosis.json"
        if not f.exists():
            continue
        r = json.loads(f.read_text())
        after = r.get("augmented") or r.get("tried") or {}
        re_ = r.get("rel_error", {})
        b = re_.get("base") or {}
        a = {k: abs(v - r["truth"][k]) / r["truth"][k] for k, v in after.get("params", {}).items()
             if k in r.get("truth", {})}
        pct = lambda d, k: f"{100 * d[k]:.2f} %" if k in d else "-"
        hb, ha = r["base"]["heldout_rmse"], after.get("heldout_rmse")
        held = f"{hb['rho']:.4f}, {vnorm(hb):.4f}" + (f" → {ha['rho']:.4f}, {vnorm(ha):.4f}" if ha else "")
        test = r.get("refit_test")
        verdict = "-" if test is None else ("kept" if test["kept"] else "rejected")
        reg = r["unexplained_region"]
        box = "; ".join(f"{reg[q][0]:.1f}–{reg[q][1]:.1f}" for q in ("x", "y", "t"))
        k = EFFECT_PARAM.get(name.split("@")[0]) or (EFFECT_PARAM.get(r["selected"][0]) if r["selected"] else None)
        rows.append(f"| {name} | {', '.join(r['selected']) or 'nothing'} | {verdict} | {parameter_cell(r, k, after)} | "
                    f"{pct(b, 'alpha')} → {pct(a, 'alpha')} | {pct(b, 'c')} → {pct(a, 'c')} | {held} | "
                    f"{r['unexplained_fraction']:.2f} | {box} | {r['wall_s']:.0f} s |")
    return head + "\n".join(rows) + "\n"


def refit_table(out: Path, names) -> str:
    """One row per diagnosis whose refit ran: the scaled held-out MSE of the control (the base model
    trained on with the refit's budget) and of the refit, the gain in standard errors and over the
    seed spread (the mean move over base fits from other seeds, at the control's error level:
    crowd_pinn/diagnosis/refit_verdict.py), the implausible values, the verdict."""
    head = ("| data set | effect | held-out MSE control → refit | gain | gain / its SE | seed spread | "
            "gain / spread | implausible | verdict |\n|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for name in names:
        f = out / name / "diagnosis.json"
        test = json.loads(f.read_text()).get("refit_test") if f.exists() else None
        if not test or test.get("gain") is None:
            continue
        r = json.loads(f.read_text())
        spread = test.get("seed_spread")
        se = test["gain"] / test["gain_se"] if test.get("gain_se") else float("nan")
        ratio = "-" if not spread else f"{test['gain'] / spread:.1f}"
        rows.append(f"| {name} | {', '.join(r['selected'])} | {test['heldout_mse_base']:.3g} → {test['heldout_mse_after']:.3g} | "
                    f"{test['gain']:.3g} | {se:.1f} | {'-' if spread is None else f'{spread:.3g}'} | {ratio} | "
                    f"{', '.join(test.get('implausible') or {}) or '-'} | {'kept' if test['kept'] else 'rejected'} |")
    return head + "\n".join(rows) + "\n"


def bias_table(out: Path, names) -> str:
    """One row per diagnosis whose kept refit had its bias twin (diagnosis.bias_correction): each
    parameter's error after the refit and after removing the bias the twin shows, and that bias."""
    head = ("| data set | effect parameter: refit → corrected (true) | alpha err refit → corrected | "
            "c err refit → corrected | bias of the effect parameter |\n|---|---|---|---|---|\n")
    rows = []
    for name in names:
        f = out / name / "diagnosis.json"
        r = json.loads(f.read_text()) if f.exists() else {}
        if not r.get("bias_correction") or "truth" not in r:
            continue
        fitted, bias = r["augmented"]["params"], r["bias_correction"]["bias"]
        corrected, truth = r["bias_correction"]["corrected"], r["truth"]
        err = lambda v, k: f"{100 * abs(v[k] - truth[k]) / truth[k]:.2f} %"
        k = next(n for n in fitted if n not in ("alpha", "c"))
        rows.append(f"| {name} | {k} = {fitted[k]:.4g} → {corrected[k]:.4g} ({truth[k]:g}): {err(fitted, k)} → "
                    f"{err(corrected, k)} | {err(fitted, 'alpha')} → {err(corrected, 'alpha')} | "
                    f"{err(fitted, 'c')} → {err(corrected, 'c')} | {bias[k]:+.3g} |")
    return head + "\n".join(rows) + "\n"


def false_alarm_table(out: Path, names) -> tuple[str, dict]:
    """The null sets' score tests: per set the best candidate's ratio t, its family p-value against
    the rule's false-alarm rate, what was selected and kept; and the measured rate with its 95 %
    Clopper-Pearson interval. Returns (markdown, summary)."""
    from scipy import stats
    head = ("| null set | noise | best candidate | t | twins | p (family) | selected | kept |\n"
            "|---|---|---|---|---|---|---|---|\n")
    rows, alarms, kept, rates, starts = [], 0, 0, set(), set()
    sets = [n for n in names if n in GROUPS["nulls"] and (out / n / "diagnosis.json").exists()]
    for name in sets:
        r = json.loads((out / name / "diagnosis.json").read_text())
        rates.add(r["rule"].get("false_alarm"))
        starts.add(str(r.get("twin", {}).get("initial", "fitted state")).split(" (")[0])
        tests = [c["score"][0] for c in r["candidates"] if c.get("score")]
        best = max(tests, key=lambda t: t["t"]) if tests else None
        effect = next(c["effect"] for c in r["candidates"] if c.get("score") and c["score"][0] is best) if best else "-"
        noise = next((o.split("=")[1] for o in GROUPS["nulls"][name] if o.startswith("noise.level=")), "?")
        alarms += bool(r["selected"])
        kept += bool(r.get("kept"))
        rows.append(f"| {name} | {float(noise):.0%} | {effect} | {best['t']:.2f} | {len(best['null_z'])} | "
                    f"{best['p_family']:.3g} | {', '.join(r['selected']) or 'nothing'} | "
                    f"{', '.join(r.get('kept') or []) or '-'} |" if best else f"| {name} | - | - | - | - | - | - | - |")
    n = len(sets)
    lo = float(stats.beta.ppf(0.025, alarms, n - alarms + 1)) if alarms else 0.0
    hi = float(stats.beta.ppf(0.975, alarms + 1, n - alarms)) if n else 1.0
    summary = {"sets": n, "selected": alarms, "kept": kept, "rate": alarms / n if n else None,
               "interval_95": [lo, hi], "stated_rate": sorted(x for x in rates if x is not None),
               "twins_started_from": sorted(starts)}
    foot = (f"\n{n} of the group's {len(GROUPS['nulls'])} sets. "
            f"{alarms} of {n} null diagnoses selected an effect ({kept} kept after the refit test): a false-alarm "
            f"rate of {alarms / max(n, 1):.2f} (95 % interval {lo:.2f}-{hi:.2f}) against the stated "
            f"{', '.join(f'{x:g}' for x in summary['stated_rate']) or '-'}. The twins started from: "
            f"{', '.join(summary['twins_started_from']) or '-'}.\n")
    return head + "\n".join(rows) + "\n" + foot, summary


def detection_points(out: Path) -> dict:
    """{effect: [(magnitude / the main study's, explained fraction on data, on the twin, verdict)]}
    from the main and detection sets present under ``out``; the verdict is "kept" (selected, and
    the refit test kept it), "rejected" (selected, the refit test did not keep it) or "not selected"."""
    points = {}
    for name in [*SETS, *GROUPS["detection"]]:
        effect, _, frac = name.partition("@")
        f = out / name / "diagnosis.json"
        if effect not in EFFECT_PARAM or effect == "noisy_pressure" or not f.exists():
            continue
        r = json.loads(f.read_text())
        row = next((c for c in r["candidates"] if c["effect"] == effect), None)
        if row is None:
            continue
        twin = row.get("null_explained_fraction", float("nan"))
        verdict = "not selected" if effect not in r["selected"] else ("kept" if effect in r.get("kept", []) else "rejected")
        points.setdefault(effect, []).append((float(frac) if frac else 1.0, row["explained_fraction"], twin, verdict))
    return {k: sorted(v) for k, v in points.items()}


MARKER_FILL = {"kept": "full", "rejected": "bottom", "not selected": "none"}


def detection_plot(out: Path) -> Path | None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    points = detection_points(out)
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for effect, pts in points.items():
        x = [p[0] for p in pts]
        line, = ax.plot(x, [p[1] for p in pts], "-", label=effect)
        for xi, p in zip(x, pts):
            ax.plot(xi, p[1], "o", color=line.get_color(), fillstyle=MARKER_FILL[p[3]], ms=8)
            ax.plot(xi, p[2], "x", color=line.get_color(), ms=6)
    rules = {json.loads(f.read_text()).get("rule", {}).get("min_explained") for f in out.glob("*/diagnosis.json")}
    rules.discard(None)
    if len(rules) == 1:  # the selection's floor, where every diagnosis here used the same one
        ax.axhline(rules.pop(), ls=":", color="grey", lw=1, label="min_explained")
    ax.set_xscale("log")
    ax.set_ylim(0, 1)
    ax.set_xlabel("effect magnitude / the main study's (kappa 0.3, beta 1, mu 0.5, eta 1, ell 1)")
    ax.set_ylabel("fraction of the base residual explained")
    ax.set_title("Detection limit: filled = kept, half = selected, refit rejected,\nopen = not selected; x = on the null twin",
                 fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "detection.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("study/diagnosis"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--sets", default="main", help=f"set groups, comma-separated: {', '.join(GROUPS)}")
    ap.add_argument("--only", default="")
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--extra", nargs="*", default=[])
    ap.add_argument("--results", type=Path, default=None,
                    help="commit the study: copy its diagnosis.json files and tables here (benchmarks/results/diagnosis_today) "
                         "and write docs/diagnosis.md's blocks")
    ap.add_argument("--reuse", action="store_true",
                    help="take the sets already recorded in --results (each SET.json) instead of running them again: "
                         "a group spread over several sittings; the records must come from the same code")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch threads per diagnosis (default: 1 with --jobs above 1, else 2); 1 where another "
                         "study shares the cores")
    a = ap.parse_args()
    unknown = [g for g in a.sets.split(",") if g not in GROUPS]
    if unknown:
        ap.error(f"unknown set group '{unknown[0]}'; valid: {', '.join(GROUPS)}")
    if a.results and "nulls" in a.sets.split(",") and a.sets != "nulls":
        ap.error("--results with the nulls group: run it on its own (--sets nulls); its table has its own block")
    group_names = [n for g in a.sets.split(",") for n in GROUPS[g]]
    names = [n for n in group_names if not a.only or n in a.only.split(",")]
    a.out.mkdir(parents=True, exist_ok=True)
    if a.reuse:
        if not a.results:
            ap.error("--reuse reads the records in --results; give --results")
        reuse_records(a.results, a.out, names)
    if not a.table_only:
        # create the store once, before parallel jobs (they would race creating it)
        from crowd_pinn.tracking.store import ensure_experiment
        os.environ["CROWD_PINN_EXPERIMENT_ID"] = ensure_experiment(f"sqlite:///{a.out.resolve()}/mlflow.db", "crowd_pinn")
        threads = a.threads or (1 if a.jobs > 1 else 2)
        with ThreadPoolExecutor(a.jobs) as ex:
            for name, wall, rc in ex.map(lambda n: run_one(n, a.out, threads, a.extra), names):
                print(f"{name}: rc {rc}, {wall:.0f} s", flush=True)
    done = [n for n in ALL_SETS if (a.out / n / "diagnosis.json").exists()]
    t = table(a.out, done)
    print(t)
    (a.out / "table.md").write_text(t)
    refits = refit_table(a.out, done)
    print(refits)
    (a.out / "refit.md").write_text(refits)
    corrected = bias_table(a.out, done)
    print(corrected)
    (a.out / "bias.md").write_text(corrected)
    plot = detection_plot(a.out)
    if plot:
        print(f"detection limit: {plot}")
    nulls = [n for n in done if n in GROUPS["nulls"]]
    if nulls:
        alarms, summary = false_alarm_table(a.out, nulls)
        print(alarms)
        (a.out / "false_alarms.md").write_text(alarms)
        (a.out / "false_alarms.json").write_text(json.dumps(summary, indent=1))
    if a.results and a.sets == "nulls":
        commit_false_alarms(a.out, nulls, a.results)
    elif a.results:
        commit_results(a.out, done, a.results)


def reuse_records(results: Path, out: Path, names: list[str]) -> list[str]:
    """Copies each set's record SET.json from ``results`` to ``out``/SET/diagnosis.json where the
    set has no diagnosis there yet, so that run_one skips it and the tables count it."""
    reused = []
    for name in names:
        record, target = results / f"{name}.json", out / name / "diagnosis.json"
        if record.exists() and not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(record, target)
            reused.append(name)
    print(f"reused {len(reused)} recorded sets from {results}", flush=True)
    return reused


def commit_false_alarms(out: Path, done: list[str], results: Path) -> None:
    """Copies each null set's diagnosis.json and the false-alarm table and summary to ``results``
    and writes docs/diagnosis.md's FALSE_ALARMS block from them."""
    results.mkdir(parents=True, exist_ok=True)
    for name in done:
        shutil.copyfile(out / name / "diagnosis.json", results / f"{name}.json")
    for result_file in ("false_alarms.md", "false_alarms.json"):
        shutil.copyfile(out / result_file, results / result_file)
    page = Path(__file__).resolve().parents[1] / "docs" / "diagnosis.md"
    written = replace_blocks(page, {"FALSE_ALARMS": (results / "false_alarms.md").read_text()})
    print(f"{results}: {len(done)} null diagnoses and their table; {page}: {', '.join(written) or 'no block'}")


def commit_results(out: Path, done: list[str], results: Path) -> None:
    """Copies each set's diagnosis.json (as SET.json) and the tables to ``results`` and writes
    docs/diagnosis.md's TODAY and TODAY_BIAS blocks from them (tests/test_studies.py checks them)."""
    results.mkdir(parents=True, exist_ok=True)
    for name in done:
        shutil.copyfile(out / name / "diagnosis.json", results / f"{name}.json")
    for table_file in ("table.md", "refit.md", "bias.md"):
        shutil.copyfile(out / table_file, results / table_file)
    page = Path(__file__).resolve().parents[1] / "docs" / "diagnosis.md"
    written = replace_blocks(page, {"TODAY": (results / "table.md").read_text(), "TODAY_BIAS": (results / "bias.md").read_text()})
    print(f"{results}: {len(done)} diagnoses and their tables; {page}: {', '.join(written) or 'no block'}")


if __name__ == "__main__":
    main()
