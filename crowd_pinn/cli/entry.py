"""What every Hydra command shares: where the configs are, and a check of the command line.

The configs ship inside the package as ``crowd_pinn.conf`` (pyproject.toml maps the repository's
top-level ``conf/`` onto it), so a wheel or ``pip install .`` finds them as an editable install
does. A user's own config directory goes on the search path with ``--config-dir DIR`` (``-cd``)
or ``hydra.searchpath=[file:///ABS/DIR]``; its groups then sit beside the shipped ones.
"""
from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["CONFIG_PATH", "config_dir", "entry", "override_problem", "register_resolvers"]

CONFIG_PATH = "pkg://crowd_pinn.conf"


def register_resolvers():
    """``${cwd:}``: the launch directory, absolute (the default MLflow store lives there)."""
    import os

    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd())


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


def run_dir_problem(args: list[str]) -> str | None:
    """A hydra.run.dir that holds a user's files, refused before Hydra writes .hydra/ and its log there."""
    from crowd_pinn.core.owned_dir import MANIFEST, owned_files

    for arg in args:
        if arg.startswith("hydra.run.dir="):
            d = Path(arg.split("=", 1)[1].strip("'\""))
            if d.is_dir() and owned_files(d) is None:
                foreign = sorted(p.name for p in d.iterdir() if p.name not in (".hydra", MANIFEST) and p.suffix != ".log")
                if foreign:
                    return (f"hydra.run.dir={d}: {d.resolve()} already holds files that crowd_pinn did not write "
                            f"({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}), and a run never replaces "
                            "those; choose a new directory for hydra.run.dir (nothing was written)")
    return None


def entry(hydra_main):
    """The console-script entry point around a ``@hydra.main`` function: overrides that need
    quoting get one sentence and exit code 2 before Hydra starts."""
    def main():
        problem = override_problem(sys.argv[1:]) or run_dir_problem(sys.argv[1:])
        if problem:
            print(f"crowd-pinn: error: {problem}", file=sys.stderr)
            sys.exit(2)
        return hydra_main()
    main.__doc__ = hydra_main.__doc__
    return main
