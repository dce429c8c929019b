"""How long the console scripts take before any work: ``--help`` and a refused misspelt key, per
command, each the fastest of ``--repeats`` runs of the installed script (a fresh process each time,
so Python's start-up and the imports are in it); writes docs/cluster.md's block.

    python benchmarks/command_times.py [--repeats 5] [--out benchmarks/results/command_times.json]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

__all__ = ["measure", "table"]

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MISSPELT = {"train": "+trainer.n_collocatoin=1", "diagnose": "+diagnosis.signficance=1", "forecast": "+forecast.exitt=free",
            "simulate": "+snapshot_evry=1", "convert": "+data.rho_maxx=7"}


def _seconds(args: list[str], cwd: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    r = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=120)
    return time.perf_counter() - t0, r.returncode


def measure(repeats: int) -> dict:
    """The fastest wall seconds of each command's --help (exit 0) and misspelt key (exit 2)."""
    rows = []
    with tempfile.TemporaryDirectory() as cwd:
        for command, key in MISSPELT.items():
            script = str(BIN / f"crowd-pinn-{command}")
            helps, refusals = [], []
            for _ in range(repeats):
                s, rc = _seconds([script, "--help"], cwd)
                assert rc == 0, f"{script} --help exited {rc}"
                helps.append(s)
                s, rc = _seconds([script, key], cwd)
                assert rc == 2, f"{script} {key} exited {rc}, not 2 (refused)"
                refusals.append(s)
            rows.append({"command": f"crowd-pinn-{command}", "misspelt": key, "help_s": min(helps),
                         "refusal_s": min(refusals)})
    return {"repeats": repeats, "rows": rows}


def table(result: dict) -> str:
    lines = [f"| command | `--help` s | a misspelt key refused, s (the key) |", "|---|---|---|"]
    lines += [f"| `{r['command']}` | {r['help_s']:.2f} | {r['refusal_s']:.2f} (`{r['misspelt']}`) |" for r in result["rows"]]
    return "\n".join(lines) + f"\n\nThe fastest of {result['repeats']} runs each, a fresh process every time.\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "command_times.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "cluster.md")
    a = ap.parse_args()
    result = measure(a.repeats)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    print(table(result))
    replace_block(a.docs, "COMMAND_TIMES", table(result))


if __name__ == "__main__":
    main()
