"""The MLflow run lifecycle, written once for every command.

    with tracked_run(client, experiment_id, "base", tags, params=config) as run:
        ...                      # run.metrics.add(row, step), run.log_artifact(path), run.set_tag(...)

creates the run, logs the params in batches of 100 (MLflow's limit per call), turns SIGTERM and
SIGUSR2 into a KeyboardInterrupt while the block runs (a scheduler's kill leaves a KILLED run, not a RUNNING
one), flushes the buffered metrics whatever happens (never masking why the block stopped), and
ends the run FINISHED, KILLED (interrupt) or FAILED (any other exception), re-raising.
"""
from __future__ import annotations

import contextlib
import logging
import signal

from crowd_pinn.core.errors import Interrupted
from crowd_pinn.tracking.store import MAX_RUN_NAME, MetricBuffer, clip, flatten, safe_tags

__all__ = ["PARAM_BATCH", "PARAM_MAX_CHARS", "TrackedRun", "killed_runs", "tracked_run"]

log = logging.getLogger("crowd_pinn")
PARAM_BATCH = 100
PARAM_MAX_CHARS = 6000  # MLflow's limit on a param value


class TrackedRun:
    """The open run: its id, a metric buffer, and artifact and tag helpers."""

    def __init__(self, client, run_id: str):
        self.client, self.run_id = client, run_id
        self.metrics = MetricBuffer(client, run_id)

    def log_params(self, config: dict):
        from mlflow.entities import Param

        items = [(k, str(v)[:PARAM_MAX_CHARS]) for k, v in flatten(config).items()]
        for i in range(0, len(items), PARAM_BATCH):
            self.client.log_batch(self.run_id, params=[Param(k, v) for k, v in items[i:i + PARAM_BATCH]])

    def log_artifact(self, path, folder: str | None = None):
        self.client.log_artifact(self.run_id, str(path), artifact_path=folder)

    def log_outputs(self, paths):
        """Files beside the run into MLflow: figures under figures/, everything else at the top."""
        for p in paths:
            self.log_artifact(p, "figures" if p.suffix == ".png" else None)

    def set_tag(self, key: str, value: str):
        self.client.set_tag(self.run_id, key, value)

    def flush_quietly(self):
        """Keep the metrics of a run that stops early; never mask the reason it stopped."""
        try:
            self.metrics.flush()
        except Exception as e:  # the store itself may be the problem
            log.warning(f"could not write the last metrics: {e}")


_KILLED: list[str] = []  # the runs this process ended KILLED, for the command's last line


def killed_runs() -> list[str]:
    """The ids of the runs this process has ended KILLED (none when it stopped before opening one)."""
    return list(_KILLED)


def _raise_interrupt(signum, frame):
    raise Interrupted(signum, signal.Signals(signum).name)


@contextlib.contextmanager
def _signals_as_interrupt():
    """SIGTERM and SIGUSR2 raise :class:`Interrupted` while a run is open (a training loop inside
    turns them into a flag it reads between steps, with a checkpoint)."""
    old = {}
    try:
        for s in (signal.SIGTERM, signal.SIGUSR2):
            old[s] = signal.signal(s, _raise_interrupt)
    except ValueError:  # not the main thread: signals stay as they are
        pass
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def tracked_run(client, experiment_id: str, run_name: str, tags: dict, params: dict | None = None):
    run = TrackedRun(client, client.create_run(experiment_id, run_name=clip(run_name, MAX_RUN_NAME), tags=safe_tags(tags)).info.run_id)
    with _signals_as_interrupt():
        try:
            if params:
                run.log_params(params)
            yield run
            run.metrics.flush()
        except KeyboardInterrupt:
            run.flush_quietly()
            client.set_terminated(run.run_id, "KILLED")
            _KILLED.append(run.run_id)
            raise
        except BaseException:
            run.flush_quietly()
            client.set_terminated(run.run_id, "FAILED")
            raise
    client.set_terminated(run.run_id, "FINISHED")
