"""What every Hydra command shares: where the configs are, and a check of the command line.

The configs ship inside the package as ``crowd_pinn.conf`` (pyproject.toml maps the repository's
top-level ``conf/`` onto it), so a wheel or ``pip install .`` finds them as an editable install
does. A user's own config directory goes on the search path with ``--config-dir DIR`` (``-cd``)
or ``hydra.searchpath=[file:///ABS/DIR]``; its groups then sit beside the shipped ones.
"""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from crowd_pinn.core.config_checks import positive_int
from crowd_pinn.core.errors import ConfigError, run_cli
from crowd_pinn.core.resolvers import register_resolvers
from crowd_pinn.core.runtime import busy_cores, default_threads
from crowd_pinn.tracking.store import uri_problem

__all__ = ["CONFIG_PATH", "check_paths", "config_dir", "hydra_context", "hydra_log", "out_dir_problem", "overridden_keys",
           "override_problem", "run_command", "run_dir_problem", "torch_threads"]

log = logging.getLogger("crowd_pinn")

CONFIG_PATH = "pkg://crowd_pinn.conf"


register_resolvers()


def config_dir() -> str:
    """The shipped config directory on disk (for Hydra's compose API in tests and benchmarks)."""
    from importlib.resources import files

    return str(files("crowd_pinn.conf"))


def _needs_quotes(value: str) -> bool:
    return any(ch.isspace() or ord(ch) > 127 for ch in value) and not (value[:1] in "'\"" and value[-1:] == value[:1])


def override_problem(args: list[str]) -> str | None:
    """One sentence for a command-line override Hydra cannot parse because its value holds spaces
    or non-ASCII characters (a path such as /home/anaïs/my data), with the quoting that fixes it;
    None when every override parses (or fails for a reason Hydra's own message names)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import OverrideParseException

    parser = OverridesParser.create()
    for arg in args:
        if arg.startswith("-") or "=" not in arg:
            continue
        key, value = arg.split("=", 1)
        try:
            parser.parse_overrides([arg])
        except OverrideParseException:
            if _needs_quotes(value):
                return (f"the value of {key} holds characters (spaces with brackets, non-ASCII letters) that Hydra reads only in "
                        f"quotes; write it as \"{key}='{value}'\" (the outer double quotes are for the shell)")
            return None
    return None


def run_dir_problem(args: list[str], command: str = "crowd-pinn-train") -> str | None:
    """A hydra.run.dir that holds a user's files, or another command's, refused before Hydra writes
    .hydra/ and its log there."""
    from crowd_pinn.core.owned_dir import LOCK, MANIFEST, other_command, owned_files

    for arg in args:
        if arg.startswith("hydra.run.dir="):
            d = Path(arg.split("=", 1)[1].strip("'\""))
            other = other_command(d, command)
            if other:
                return other
            if d.is_dir() and owned_files(d) is None:
                foreign = sorted(p.name for p in d.iterdir() if p.name not in (".hydra", MANIFEST, LOCK) and p.suffix != ".log")
                if foreign:
                    return (f"hydra.run.dir={d}: {d.resolve()} already holds files that crowd_pinn did not write "
                            f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}), and a run never replaces "
                            "those; choose a new directory for hydra.run.dir (nothing was written)")
    return None


def out_dir_problem(args: list[str], command: str = "crowd-pinn-simulate") -> str | None:
    """A ``+out`` (crowd-pinn-simulate, -convert) that a command may not write to, refused before Hydra
    makes its run directory and log: a refused command then leaves nothing behind."""
    from crowd_pinn.core.owned_dir import check_writable

    for arg in args:
        key, _, value = arg.partition("=")
        if key.lstrip("+") == "out" and value:
            try:
                check_writable(value.strip("'\""), "+out", command)
            except ConfigError as e:
                return str(e)
    return None


def hydra_log() -> str | None:
    """The name of the log file Hydra writes into the run directory (``<job name>.log``)."""
    from hydra.core.hydra_config import HydraConfig

    try:
        return f"{HydraConfig.get().job.name}.log"
    except ValueError:
        return None


def hydra_context():
    """(run directory, config group choices, run name from the overrides) of this Hydra job."""
    from hydra.core.hydra_config import HydraConfig

    try:
        hc = HydraConfig.get()
        return Path(hc.runtime.output_dir), dict(hc.runtime.choices), hc.job.override_dirname or "reference"
    except ValueError:  # called outside Hydra (tests, notebooks)
        return Path.cwd(), {}, "reference"


def overridden_keys() -> set[str]:
    """The config keys this Hydra job's command line sets (``trainer.iterations=5`` gives
    trainer.iterations); empty outside Hydra."""
    from hydra.core.hydra_config import HydraConfig

    try:
        task = HydraConfig.get().overrides.task
    except ValueError:
        return set()
    return {str(o).split("=", 1)[0].lstrip("+~") for o in task}


def check_paths(out_dir: Path, uri: str):
    """Resolve and check where this run will write, before anything is written."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"the run directory {out_dir} is a file; set hydra.run.dir to a directory")
    problem = uri_problem(uri)
    if problem:
        raise ConfigError(problem)


def torch_threads(value) -> int:
    """trainer.threads, or when null: one thread per job under a parallel launcher (joblib), else
    up to 2 (torch's intra-op threads beyond the physical cores only slow this small network down),
    less the cores that other processes keep busy at the start (said in the log)."""
    from hydra.core.hydra_config import HydraConfig

    if value is not None:
        return positive_int(value, "trainer.threads")
    try:
        target = str(HydraConfig.get().launcher.get("_target_", ""))
    except ValueError:  # not under Hydra
        target = ""
    if "Joblib" in target:
        return default_threads(target)
    busy = busy_cores()
    threads, alone = default_threads(target, busy), default_threads(target)
    if threads < alone:
        log.info(f"other processes keep {busy:.1f} of {os.cpu_count()} cores busy: {threads} torch thread "
                 f"(trainer.threads={alone} to use {alone} anyway)")
    return threads


def run_command(run, cfg, what_is_marked: str = "the MLflow run is marked KILLED"):
    """A command's body under Hydra: a CrowdPinnError is one sentence (exit 2); Ctrl-C or SIGTERM
    one line (exit 130). SIGUSR2, a batch system's warning before the time limit, is the same
    checkpoint and KILLED run, then goes to the handler that was there before the command
    (submitit's, which requeues the job: the requeued job resumes from the checkpoint)."""
    import signal

    from crowd_pinn.tracking.run import killed_runs

    try:
        return run_cli(run, cfg)
    except KeyboardInterrupt as e:
        marked = what_is_marked if killed_runs() else "no MLflow run had started"
        print(f"crowd-pinn: interrupted ({str(e) or 'Ctrl-C'}); {marked}", file=sys.stderr)
        before = signal.getsignal(signal.SIGUSR2)
        if getattr(e, "signum", None) == signal.SIGUSR2 and callable(before):
            print("crowd-pinn: the time limit is near; handing the job to the launcher to requeue", file=sys.stderr)
            before(signal.SIGUSR2, None)
        sys.exit(130)
