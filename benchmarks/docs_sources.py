"""Where every generated block of README.md and docs/ comes from: a committed result file under
benchmarks/results/ and the command that wrote it. tests/test_studies.py finds every
``<!-- NAME -->`` block of those pages, asks that each one is listed here, and that it shows what its
file gives; a number edited by hand, a block without a source, or a rerun committed without its page
fails there.

    from docs_sources import SOURCES, blocks_on, expected_block

A source's block is the file itself (``whole``), each of its tables with prose around them
(``whole=False``), or what a study script's renderer makes of the file (``render``:
``"script:function"``, the function taking the parsed JSON, or nothing for the README's table).
"""
from __future__ import annotations

import importlib.util
import inspect
import json
import re
from pathlib import Path
from typing import NamedTuple

__all__ = ["PAGES", "ROOT", "SOURCES", "Source", "blocks_on", "expected_block", "shows_source"]

ROOT = Path(__file__).resolve().parents[1]
PAGES = ("README.md", "docs")


class Source(NamedTuple):
    result: str            # the committed result file, relative to the repository root
    command: str           # the command that wrote it
    whole: bool = True     # the block is the whole file; else it holds each of the file's tables
    render: str | None = None  # "script:function" of benchmarks/ that turns the file into the block


_PERF = "python benchmarks/performance.py --out study/performance"
_DIAG = ("python benchmarks/diagnosis_study.py --out study/today --sets main,outside --jobs 2 --threads 1 "
         "--extra diagnosis=stepwise --results benchmarks/results/diagnosis_today")
SOURCES: dict[tuple[str, str], Source] = {
    ("README.md", "RESULTS"): Source("benchmarks/results/reference/natgrad.json", "python benchmarks/readme_results.py",
                                     render="readme_results:results_block"),
    ("docs/real-data.md", "FORECAST"): Source("benchmarks/results/forecast/table.md",
                                              "python benchmarks/forecast_study.py --windows steady",
                                              render="forecast_study:committed_report"),
    ("docs/real-data.md", "LOOP"): Source("benchmarks/results/loop/table.md", "python benchmarks/loop_study.py --jobs 2"),
    ("docs/real-data.md", "JUPEDSIM"): Source("benchmarks/results/loop/jupedsim.md",
                                              "python benchmarks/jupedsim_corridor.py --scenes bottleneck --exit free"),
    ("docs/diagnosis.md", "TODAY"): Source("benchmarks/results/diagnosis_today/table.md", _DIAG),
    ("docs/diagnosis.md", "TODAY_BIAS"): Source("benchmarks/results/diagnosis_today/bias.md", _DIAG),
    ("docs/diagnosis.md", "FALSE_ALARMS"): Source("benchmarks/results/false_alarms/false_alarms.md",
                                                  "python benchmarks/diagnosis_study.py --sets nulls --out study/nulls "
                                                  "--jobs 2 --threads 1 --results benchmarks/results/false_alarms"),
    ("docs/cluster.md", "COMMAND_TIMES"): Source("benchmarks/results/command_times.json",
                                                 "python benchmarks/command_times.py", render="command_times:table"),
    ("docs/optimizers.md", "TABLE3"): Source("benchmarks/results/reference/natgrad.json",
                                             "python benchmarks/readme_results.py", render="readme_results:table3"),
    ("docs/real-data.md", "FORECAST_SPEED"): Source("benchmarks/results/forecast_speed.json",
                                                    "python benchmarks/forecast_speed.py --run uo-050-180-180",
                                                    render="forecast_speed:table"),
    ("docs/real-data.md", "CONTINUITY"): Source("benchmarks/results/continuity.json", "python benchmarks/continuity.py",
                                                render="continuity:table"),
    ("docs/performance.md", "SHARING"): Source("benchmarks/results/sharing_cores.json",
                                               "python benchmarks/sharing_cores.py", render="sharing_cores:table"),
    ("docs/optimizers.md", "STEP_COST"): Source("benchmarks/results/second_order_step.json",
                                                "python benchmarks/second_order_step.py --threads 2",
                                                render="second_order_step:table"),
    ("docs/optimizers.md", "DATA_FLOOR"): Source("benchmarks/results/data_floor.json",
                                                 "python benchmarks/data_consistency.py --out benchmarks/results/data_floor.json",
                                                 render="data_consistency:table"),
    **{("docs/performance.md", block): Source("benchmarks/results/performance/results.json", _PERF,
                                              render=f"performance:tables[{block}]")
       for block in ("PEAK", "STEP", "SOLVER", "MEMORY", "OVERHEAD", "ACCURACY")},
}


def blocks_on(page: Path) -> list[str]:
    """The names of the generated blocks on a page, in order."""
    return re.findall(r"^<!-- ([A-Z][A-Z0-9_]*) -->$", page.read_text(), flags=re.M)


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def expected_block(source: Source) -> str | None:
    """The block a rendered source gives (None for a file shown as it is). ``script:function`` is
    called with the parsed result file; ``script:function[KEY]`` takes KEY of what it returns (one
    renderer for a page's several blocks); a function of no arguments reads its own files."""
    if source.render is None:
        return None
    script, function = source.render.split(":")
    function, _, key = function.partition("[")
    render = getattr(_script(script), function)
    if not inspect.signature(render).parameters:
        return render()
    shown = render(json.loads((ROOT / source.result).read_text()))
    return shown[key.rstrip("]")] if key else shown


def shows_source(shown: str, source: Source) -> bool:
    """Whether a block's text is what its source gives."""
    rendered = expected_block(source)
    if rendered is not None:  # a rendered table kept as a file too must be that table
        return shown == rendered and (not source.result.endswith(".md") or (ROOT / source.result).read_text() == rendered)
    text = (ROOT / source.result).read_text()
    if source.whole:
        return shown == text
    tables = [t.strip() for t in text.split("\n\n") if t.strip().startswith("|")]
    return bool(tables) and all(t in shown for t in tables)
