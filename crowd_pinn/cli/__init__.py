"""The commands, one thin module each (train, diagnose, simulate, convert, report): compose, build,
run, report. build.py turns a composed config into data, problem and optimizer stages; entry.py
holds what every command shares (config location, command-line checks); commands.py holds the
console scripts, which check the command line before a command module (and torch) is loaded."""
from crowd_pinn.cli.entry import (CONFIG_PATH, check_paths, config_dir, hydra_context, hydra_log,
                                  override_problem, run_command, run_dir_problem, torch_threads)

__all__ = ["CONFIG_PATH", "check_paths", "config_dir", "hydra_context", "hydra_log",
           "override_problem", "run_command", "run_dir_problem", "torch_threads"]
