"""The project's own error type: one sentence naming the file, the field and the fix."""

__all__ = ["ConfigError", "CrowdPinnError", "DataError", "Interrupted", "run_cli"]


class CrowdPinnError(Exception):
    """A problem with the user's input that they can act on. Printed without a traceback."""


class DataError(CrowdPinnError):
    """A data set, trajectory or scenario file is malformed."""


class ConfigError(CrowdPinnError):
    """A configuration value is invalid."""


class Interrupted(KeyboardInterrupt):
    """A signal that stops a command between steps: SIGINT, SIGTERM (a scheduler's kill) or SIGUSR2
    (the batch system's warning before the time limit, submitit's ``--signal=USR2@...``).
    ``signum`` says which; the message says where it stopped."""

    def __init__(self, signum: int, message: str = ""):
        super().__init__(message or f"signal {signum}")
        self.signum = signum


def run_cli(run, cfg):
    """Call ``run(cfg)`` for a command: a CrowdPinnError becomes its one sentence on stderr and exit
    code 2; HYDRA_FULL_ERROR=1 or debug=true show the traceback instead."""
    import os
    import sys

    try:
        return run(cfg)
    except CrowdPinnError as e:
        if os.environ.get("HYDRA_FULL_ERROR") == "1" or cfg.get("debug", False):
            raise
        print(f"crowd-pinn: error: {e}", file=sys.stderr)
        sys.exit(2)

