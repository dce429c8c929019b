"""The console scripts: each checks its command line before Hydra makes a run folder, then runs its
command module (train, diagnose, simulate, convert, forecast).

What is checked here, in a fraction of a second and with one sentence for each problem:
``--help`` (the command's own text), overrides that need quoting, a ``hydra.run.dir`` or ``+out``
that holds someone else's files, keys that the composed config does not have
(:func:`unknown_key_problem`), and the values the command's own check refuses
(:func:`config_problem`: it loads the command's module, so torch, but writes nothing). The data
are checked by the command itself.
"""
from __future__ import annotations

import difflib
import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["COMMANDS", "Command", "config_problem", "convert", "diagnose", "forecast", "help_text", "launch", "simulate", "tracking_problem",
           "train", "unknown_key_problem"]

# config nodes whose keys are the user's to choose: parameter values and constants of the declared
# effects, the true values of a synthetic set's effects, the optimizer settings of a diagnosis's fits
OPEN_NODES = ("identify.init", "identify.constants", "data.truth", "diagnosis.fit.settings")


@dataclass(frozen=True)
class Command:
    """One console script: its module in crowd_pinn.cli, its config, and what its --help says."""
    module: str
    job: str
    options: tuple[str, ...]
    example: str
    top_keys: tuple[str, ...] = ()  # keys the command takes as +KEY=VALUE (not in its config)
    check: str = ""  # "module:function" checking the composed config's values before Hydra makes the run folder

    @property
    def name(self) -> str:
        return f"crowd-pinn-{self.module}"


COMMANDS = {c.module: c for c in (
    Command("train", "identify (alpha, c) and any declared effects of the Bellomo-Dogbe model with a PINN, "
            "logging loss terms and parameter trajectories to MLflow",
            ("trainer.iterations=15000  trainer.seed=0  trainer.max_wall_s=null  trainer.resume=PATH",
             "trainer.device=auto  optimizer.lr=1e-3  model.depth=3  model.width=64  sampler.n_collocation=1024",
             "identify.effects=[pressure]  noise.level=0.01 (with noise=gaussian)  data.path=DIR (with data=dataset)",
             "optimized_metric=null  tracking.uri=sqlite:///ABS/mlflow.db (or http://HOST:PORT)  hydra.run.dir=DIR"),
            "crowd-pinn-train optimizer=natgrad trainer.iterations=2000 trainer.seed=1",
            check="crowd_pinn.training.build:check_command"),
    Command("diagnose", "fit the declared model, trace the residual it leaves to the effect it lacks, add that "
            "effect and report the error before and after",
            ("diagnosis.candidates=[...]  diagnosis.selector.max_effects=1  diagnosis.workers=2",
             "diagnosis.fit.iterations=N  diagnosis.fit.settings.rows=512  diagnosis.n_eval=2048",
             "diagnosis.bias_correction=true  plus every crowd-pinn-train option (trainer.*, data.*, model.*)"),
            "crowd-pinn-diagnose data=hidden_pressure diagnosis.selector.max_effects=1",
            check="crowd_pinn.diagnosis.pipeline:check_command"),
    Command("simulate", "run the finite-volume solver on a scenario and write the data set, the solution "
            "snapshots and a figure of the density to +out",
            ("+out=DIR (new, empty, or a data set crowd_pinn wrote; default simulation/)",
             "+snapshot_every=0.1  +plot_times=[0,1,2,3]",
             "data.effects=[pressure] +data.truth.kappa=0.3  data.grid=[100,50]  data.domain.t=[0.0,3.0]"),
            "crowd-pinn-simulate data=synthetic +out=my_set", ("out", "snapshot_every", "plot_times")),
    Command("convert", "turn measured pedestrian trajectories (HERMES) into a data-set directory for "
            "crowd-pinn-train data=dataset",
            ("+out=DIR (new, empty, or a data set crowd_pinn wrote; default converted/)",
             "data.run=FILE  data.box.x=[0,3.0]  data.cell=0.2"),
            "crowd-pinn-convert data=hermes_corridor data.run=uo-180-180-095.txt +out=corridor_095", ("out",)),
    Command("forecast", "calibrate crowd models by simulation on the start of a measured run and forecast the "
            "held-out rest beside the baselines (persistence, per-cell mean, Weidmann's LWR)",
            ("forecast.heldout_share=0.25  forecast.exit=measured|free  forecast.min_gain=0.05",
             "forecast.calibration.jacobian=exact|2-point  forecast.calibration.max_evaluations=40",
             "forecast.workers=2  forecast.threads=1  forecast.bootstrap=8  forecast.device=auto|cpu|cuda",
             "forecast.pinn_run=RUN_DIR  data.runs=[A.txt,B.txt]",
             "data.run=FILE (with data=hermes_corridor)  data.path=DIR (with data=dataset)"),
            "crowd-pinn-forecast data=hermes_corridor data.run=uo-180-180-095.txt"),
)}


def _defaults_groups(config: str, conf: Path) -> list[str]:
    """The config groups a command's config (and the configs it builds on) choose from."""
    import yaml

    groups: list[str] = []
    for entry in (yaml.safe_load((conf / f"{config}.yaml").read_text(encoding="utf-8")) or {}).get("defaults", []):
        if isinstance(entry, str) and entry != "_self_":
            groups += _defaults_groups(entry, conf)
        elif isinstance(entry, dict):
            groups += [g for g in entry if g not in ("hydra",) and not g.startswith("override ")]
    return list(dict.fromkeys(groups))


def help_text(command: Command) -> str:
    """The command's own --help: its job, usage, its config groups with their options, its main
    options and one example."""
    from crowd_pinn.cli.entry import config_dir

    conf = Path(config_dir())
    lines = [f"{command.name}: {command.job}.", "",
             f"Usage: {command.name} [-m] [GROUP=OPTION ...] [KEY=VALUE ...]", "", "Config groups (GROUP=OPTION):"]
    for group in _defaults_groups(command.module, conf):
        options = sorted(p.stem for p in (conf / group).glob("*.yaml"))
        lines.append(f"  {group}: {', '.join(options)}")
    lines += ["", "Main options:", *(f"  {o}" for o in command.options), "",
              f"Example:\n  {command.example}", "",
              "Quote values with spaces or non-ASCII characters: \"data.path='/home/me/my data'\".",
              "Your own configs: --config-dir DIR. The composed config: --cfg job. A sweep: -m KEY=A,B.",
              "Hydra's own flags: --hydra-help. More: the README of the crowd_pinn repository."]
    return "\n".join(lines)


def _all_keys(node, prefix: str = "") -> list[str]:
    out = []
    for k, v in node.items():
        out.append(f"{prefix}{k}")
        if isinstance(v, dict):
            out += _all_keys(v, f"{prefix}{k}.")
    return out


def _compose(config: str, choices: list[str], config_dirs: list[str], resolve: bool = False) -> dict | None:
    """The command's config under the overrides ``choices`` (group choices, or values too), as a
    plain dict, its interpolations resolved or not; None where it does not compose (Hydra then says
    why)."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    extra = [f"hydra.searchpath=[{','.join('file://' + str(Path(d).resolve()) for d in config_dirs)}]"] if config_dirs else []
    try:
        GlobalHydra.instance().clear()
        with initialize_config_module("crowd_pinn.conf", version_base="1.3"):
            cfg = compose(config, overrides=choices + extra)
        return OmegaConf.to_container(cfg, resolve=resolve)
    except Exception:  # any composition problem is Hydra's to report, with its own message
        return None
    finally:
        GlobalHydra.instance().clear()


def _split_command_line(args: list[str]) -> tuple[list[str], list[str], bool]:
    """(overrides, --config-dir folders, whether the config name was changed) of a command line."""
    overrides, dirs, renamed, i = [], [], False, 0
    while i < len(args):
        a = args[i]
        if a in ("--config-dir", "-cd", "--config-path", "-cp", "--config-name", "-cn", "--experimental-rerun"):
            if a in ("--config-dir", "-cd") and i + 1 < len(args):
                dirs.append(args[i + 1])
            renamed |= a in ("--config-name", "-cn", "--config-path", "-cp")
            i += 2
            continue
        if a.startswith("--config-dir="):
            dirs.append(a.split("=", 1)[1])
        elif not a.startswith("-") and "=" in a:
            overrides.append(a)
        i += 1
    return overrides, dirs, renamed


def _first_value(override) -> str | None:
    if not override.is_sweep_override():
        return override.get_value_element_as_str()
    try:
        return next(iter(override.sweep_string_iterator()))
    except Exception:  # an interval (Optuna) sweep: no first value to take
        return None


def unknown_key_problem(command: Command, args: list[str]) -> str | None:
    """One sentence for the first override whose key the command's config does not have
    (``+trainer.n_collocatoin=abc``, or the same without ``+``), naming the valid keys of that
    group and the nearest key anywhere in the config; None where every key is known. Groups whose
    keys are the user's (:data:`OPEN_NODES`) and the command's own ``+KEY`` options are accepted."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    overrides, dirs, renamed = _split_command_line(args)
    if renamed or not overrides:
        return None
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:  # Hydra reports what it cannot parse
        return None
    group_dirs = _group_names(dirs)
    choices, keys = [], []
    for o in parsed:
        key = o.key_or_group
        if key.startswith("hydra") or o.is_delete():
            continue
        if key in group_dirs:
            unknown = _unknown_option(key, o, dirs)
            if unknown:
                return unknown
            value = _first_value(o)
            if value is None:
                return None
            choices.append(f"{'+' if o.is_add() else ''}{key}={value}")
        else:
            keys.append((o.input_line, key, o.is_add() or o.is_force_add()))
    if not keys:
        return None
    config = _compose(command.module, choices, dirs)
    if config is None:
        return None
    return next(filter(None, (_key_problem(command, config, line, key, adds) for line, key, adds in keys)), None)


def _unknown_option(group: str, override, config_dirs: list[str]) -> str | None:
    """One sentence for a group option that no config folder has (``optimizer=adamw``), naming
    the group's options; None where every option of the override exists (or it is not a plain one)."""
    from crowd_pinn.cli.entry import config_dir

    options = sorted({p.stem for root in [config_dir(), *config_dirs] for p in (Path(root) / group).glob("*.yaml")})
    try:
        values = list(override.sweep_string_iterator()) if override.is_sweep_override() else \
            [override.get_value_element_as_str()]
    except Exception:  # an interval sweep and the like: Hydra reports what is wrong with it
        return None
    missing = [v for v in values if v not in options and v != "null"]
    if not missing:
        return None
    near = difflib.get_close_matches(missing[0], options, n=1, cutoff=0.6)
    return (f"{override.input_line}: {group} has no option {missing[0]}"
            f"{f' (did you mean {near[0]}?)' if near else ''}; the options of {group} are {', '.join(options)}. "
            "Nothing was run")


def _group_names(config_dirs: list[str]) -> set[str]:
    """The config groups, nested ones by their path (diagnosis/selector)."""
    from crowd_pinn.cli.entry import config_dir

    names = set()
    for root in map(Path, [config_dir(), *config_dirs]):
        names |= {p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.is_dir() and not any(part.startswith("_") for part in p.relative_to(root).parts)}
    return names


def _nearest_key(config: dict, key: str) -> str | None:
    """The config's key nearest to a misspelt one: the same last part spelt nearly alike first
    (trainer.n_collocatoin -> sampler.n_collocation), else the nearest whole key."""
    keys = _all_keys(config)
    leaf = difflib.get_close_matches(key.rsplit(".", 1)[-1], [k.rsplit(".", 1)[-1] for k in keys], n=1, cutoff=0.8)
    if leaf:
        return next(k for k in keys if k.rsplit(".", 1)[-1] == leaf[0])
    whole = difflib.get_close_matches(key, keys, n=1, cutoff=0.8)
    return whole[0] if whole else None


def _key_problem(command: Command, config: dict, line: str, key: str, adds: bool) -> str | None:
    parts = key.split(".")
    if len(parts) == 1 and parts[0] in command.top_keys:
        return None
    if any(key == n or key.startswith(n + ".") for n in OPEN_NODES):
        return None
    node, parent = config, []
    for part in parts[:-1]:
        if not isinstance(node, dict) or part not in node:
            break
        node, parent = node[part], parent + [part]
    else:
        if isinstance(node, dict) and (parts[-1] in node or (adds and not node and parent)):
            return None
        if not isinstance(node, dict):
            return None  # a value nested under a scalar: Hydra's own message fits that
    where = ".".join(parent) or "the top level"
    valid = sorted(node) if isinstance(node, dict) else []
    near = _nearest_key(config, key)
    hint = f" (did you mean {near}?)" if near else ""
    extras = f"; {command.name} also takes {', '.join('+' + k for k in command.top_keys)}" \
        if command.top_keys and not parent else ""
    return (f"{line}: {command.name}'s config has no key {key}{hint}; the keys of {where} are "
            f"{', '.join(valid) or '(none)'}{extras}. Nothing was run")


def config_problem(command: Command, args: list[str]) -> str | None:
    """The sentence of the command's own check of its values (``Command.check``: each fit's budget,
    the diagnosis's rules) on the composed command line, so that a refused command stops before
    Hydra makes its run folder and leaves nothing behind; None where the values pass, where the
    line sweeps (-m: each job checks its own) or where it does not compose (Hydra then says why)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from crowd_pinn.core.errors import CrowdPinnError

    if not command.check or "-m" in args or "--multirun" in args:
        return None
    overrides, dirs, renamed = _split_command_line(args)
    overrides = [o for o in overrides if not o.lstrip("+~").startswith("hydra")]
    try:
        if renamed or any(o.is_sweep_override() for o in OverridesParser.create().parse_overrides(overrides)):
            return None
    except Exception:  # Hydra reports what it cannot parse
        return None
    config = _compose(command.module, overrides, dirs, resolve=True)
    if config is None:
        return None
    module, _, function = command.check.partition(":")
    try:
        getattr(importlib.import_module(module), function)(config)
    except CrowdPinnError as e:
        return f"{e} (nothing was written)"
    return None


def tracking_problem(args: list[str]) -> str | None:
    """A ``tracking.uri`` on the command line that cannot be used (a server that does not answer, a
    database without its driver), refused before Hydra makes a run folder."""
    from crowd_pinn.tracking.store import uri_problem

    for arg in args:
        key, _, value = arg.partition("=")
        if key.lstrip("+") == "tracking.uri" and value and "," not in value and "${" not in value:
            return uri_problem(value.strip("'\""))
    return None


def launch(module: str, argv: list[str] | None = None):
    """Check the command line of ``crowd-pinn-<module>``, then run the command."""
    from crowd_pinn.cli.entry import out_dir_problem, override_problem, run_dir_problem

    command = COMMANDS[module]
    args = sys.argv[1:] if argv is None else argv
    if "--help" in args or "-h" in args:
        print(help_text(command))
        return
    problem = (override_problem(args) or tracking_problem(args) or run_dir_problem(args, command.name)
               or (out_dir_problem(args, command.name) if "out" in command.top_keys else None)
               or unknown_key_problem(command, args) or config_problem(command, args))
    if problem:
        print(f"crowd-pinn: error: {problem}", file=sys.stderr)
        sys.exit(2)
    return importlib.import_module(f"crowd_pinn.cli.{module}").hydra_main()


def train():
    return launch("train")


def diagnose():
    return launch("diagnose")


def simulate():
    return launch("simulate")


def convert():
    return launch("convert")


def forecast():
    return launch("forecast")
