"""The results table of README.md, written from the result files committed under
benchmarks/results/ (tests/test_studies.py checks that the README shows what the files give).

    python benchmarks/readme_results.py            # rewrite the README's RESULTS block

Each row names the command that wrote its file:
- ``reference/adam.json``, ``reference/natgrad.json``: result.json of
  ``crowd-pinn-train trainer.threads=1 hydra.run.dir=DIR`` (and ``optimizer=natgrad``), each at one
  thread beside another one-thread job on this 2-core machine (their wall times are for that);
- ``diagnosis_today/pressure.json``: diagnosis.json of ``benchmarks/diagnosis_study.py`` (docs/diagnosis.md);
- ``forecast/uo-180-180-095_steady.json``: ``python benchmarks/forecast_study.py`` (docs/real-data.md);
- ``loop/uo-145-180-180/diagnosis.json``: ``python benchmarks/loop_study.py`` (docs/real-data.md), one run's
  ``crowd-pinn-diagnose data=hermes_corridor``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

__all__ = ["RESULTS", "README", "results_block", "table3"]

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
README = ROOT / "README.md"
PAPER = {"alpha": 0.0120, "c": 0.0105}  # the published errors to beat
TRAINING = [("reference/adam.json", "crowd-pinn-train trainer.threads=1", "Adam, 15,000 iterations, float32"),
            ("reference/natgrad.json", "crowd-pinn-train optimizer=natgrad trainer.threads=1",
             "natgrad, 1,000 iterations, float64")]
FORECAST = ("forecast/uo-180-180-095_steady.json", "python benchmarks/forecast_study.py")
DIAGNOSIS = ("diagnosis_today/pressure.json", "crowd-pinn-diagnose data=hidden_pressure diagnosis=stepwise trainer.threads=1")
LOOP = ("loop/uo-145-180-180/diagnosis.json", "crowd-pinn-diagnose data=hermes_corridor data.run=uo-145-180-180.txt")


def _link(name: str) -> str:
    return f"[{name}](benchmarks/results/{name})"


def _training_row(name: str, command: str, what: str) -> str:
    r = json.loads((RESULTS / name).read_text())
    p, e = r["params"], r["rel_error"]
    return (f"| `{command}` ({what}) | alpha {p['alpha']:.5f} ({100 * e['alpha']:.3f} %), "
            f"c {p['c']:.5f} ({100 * e['c']:.3f} %) | {r['wall_s']:.0f} s | {_link(name)} |")


def _forecast_row(name: str, command: str) -> str:
    r = json.loads((RESULTS / name).read_text())
    chosen = next(row for row in r["rows"] if row["name"] == r["chosen"])
    best = min((row for row in r["rows"] if row["kind"] in ("baseline", "published")), key=lambda row: row["rmse_rho"])
    return (f"| `{command}`: {r['run']}, last quarter forecast by the chosen model ({r['chosen']}) | rho RMSE "
            f"{chosen['rmse_rho']:.4f}, {chosen['ratio_rho']:.2f} of the best baseline ({best['name']}, "
            f"{best['rmse_rho']:.4f}) | {r['wall_s'] / 60:.0f} min | {_link(name)} |")


def _diagnosis_row(name: str, command: str) -> str:
    r = json.loads((RESULTS / name).read_text())
    kept = list(r["kept"] or [])
    found = ", ".join(kept) or "nothing"
    values = r["bias_correction"]["corrected"] if r.get("bias_correction") else r["augmented"]["params"]
    errors = r["rel_error"]["corrected" if r.get("bias_correction") else "final"]
    shown = ", ".join(f"{k} {values[k]:.5g} ({100 * errors[k]:.2f} %)" for k in errors if k in values)
    return (f"| `{command}`: an undeclared effect in synthetic data | found {found}; with the fit's bias removed "
            f"{shown} | {r['wall_s'] / 60:.0f} min | {_link(name)} |")


def _loop_row(name: str, command: str) -> str:
    r = json.loads((RESULTS / name).read_text())
    before, after = r["before_after"]["before"], r["before_after"]["after"]
    kept = ", ".join(r["loop"]["kept"]) or "nothing"
    return (f"| `{command}`: the loop on a measured run | kept {kept}; last quarter forecast rho "
            f"{before['ratio_rho']:.2f} → {after['ratio_rho']:.2f}, vx {before['ratio_vx']:.2f} → {after['ratio_vx']:.2f} "
            f"of the best baseline | {r['wall_s'] / 60:.0f} min | {_link(name)} |")


def results_block() -> str:
    """The README's RESULTS block, from the result files."""
    rows = ["| run | result | wall | result file |", "|---|---|---|---|"]
    rows += [_training_row(*t) for t in TRAINING]
    rows.append(f"| the published PINN identification, to beat | alpha {100 * PAPER['alpha']:.2f} %, c {100 * PAPER['c']:.2f} % | | |")
    rows.append(_diagnosis_row(*DIAGNOSIS))
    rows.append(_forecast_row(*FORECAST))
    rows.append(_loop_row(*LOOP))
    return "\n".join(rows) + "\n"


def table3() -> str:
    """docs/optimizers.md's Table III: the reference fit by each optimizer with a committed result."""
    rows = ["| optimizer (command) | iterations | alpha-hat | eps_alpha % | c-hat | eps_c % | wall s | "
            "held-out RMSE rho / vx / vy | result file |", "|---|---|---|---|---|---|---|---|---|"]
    for name, command, what in TRAINING:
        r = json.loads((RESULTS / name).read_text())
        p, e, h = r["params"], r["rel_error"], r["heldout_rmse"]
        rows.append(f"| {what.split(',')[0]} (`{command}`) | {r['iterations']:,} | {p['alpha']:.5f} | "
                    f"{100 * e['alpha']:.3f} | {p['c']:.5f} | {100 * e['c']:.3f} | {r['wall_s']:.0f} | "
                    f"{h['rho']:.1e} / {h['vx']:.1e} / {h['vy']:.1e} | {_link(name).replace('(benchmarks', '(../benchmarks')} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print("README.md updated" if replace_block(README, "RESULTS", results_block()) else "README.md has no RESULTS block")
    page = ROOT / "docs" / "optimizers.md"
    print(f"{page} updated" if replace_block(page, "TABLE3", table3()) else f"{page} has no TABLE3 block")
