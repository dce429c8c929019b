"""MLflow tracking: the local SQLite store, the experiment, batched metric logging, run status.

The store and experiment are created once (``ensure_experiment``) before any job starts: Hydra's
multirun calls :class:`MlflowSetupCallback` in the launching process, so parallel jobs never race
on creating a fresh SQLite schema; separate launches started together serialize that step on a lock
file beside the store (:func:`store_lock`). Commands that log nothing (simulate, convert) never
open the store.
"""
from __future__ import annotations

import logging
import os
import time
from pathlib import Path

from hydra.experimental.callback import Callback

log = logging.getLogger(__name__)
MAX_BATCH = 1000
from crowd_pinn.core.resolvers import register_resolvers

__all__ = ["MAX_BATCH", "MAX_RUN_NAME", "RUN_DIR_TAG", "MAX_TAG_VALUE", "SERVER_TIMEOUT_S", "STORE_LOCK_TIMEOUT_S", "MetricBuffer",
           "MlflowSetupCallback", "artifact_root", "clip", "ensure_experiment", "flatten", "job_experiment", "last_tries", "safe_tags",
           "store_lock", "uri_problem"]

# the limits of MLflow's SQL stores (PostgreSQL enforces them; SQLite takes longer strings silently)
MAX_RUN_NAME = 250      # runs.name is a VARCHAR(250)
MAX_TAG_VALUE = 5000    # tags.value: MLflow validates at most 8000; kept well inside it
RUN_DIR_TAG = "crowd_pinn.run_dir"  # a job's folder: the tries of one requeued job share it
SERVER_TIMEOUT_S = 10   # a tracking server that does not answer its health check in this time is refused

register_resolvers()


def clip(text: str, limit: int) -> str:
    """``text`` cut to at most ``limit`` characters, its end marked with '...' where it was cut."""
    text = str(text)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def safe_tags(tags: dict) -> dict:
    """Tags whose values fit every MLflow store (see :data:`MAX_TAG_VALUE`)."""
    return {str(k)[:250]: clip(v, MAX_TAG_VALUE) for k, v in tags.items()}


def _server_problem(uri: str) -> str | None:
    """One sentence when the MLflow tracking server at ``uri`` does not answer its health check
    within :data:`SERVER_TIMEOUT_S` (MLflow's own client would retry for minutes)."""
    import urllib.error
    import urllib.request

    url = uri.rstrip("/") + "/health"
    try:
        with urllib.request.urlopen(url, timeout=SERVER_TIMEOUT_S) as answer:
            if answer.status == 200:
                return None
            reason = f"HTTP {answer.status}"
    except urllib.error.HTTPError as e:
        reason = f"HTTP {e.code}"
    except (OSError, ValueError) as e:  # refused, unreachable, timed out, not a URL
        reason = str(getattr(e, "reason", e))
    return (f"tracking.uri={uri}: no MLflow tracking server answers there ({reason}); start one "
            "(mlflow server --backend-store-uri ... --host 127.0.0.1 --port 5000) or use a local store, "
            "tracking.uri=sqlite:///ABSOLUTE/PATH/mlflow.db")


def _driver_problem(uri: str) -> str | None:
    """One sentence when a database URI's driver is not installed (SQLAlchemy names the package it
    looked for in a traceback)."""
    import importlib.util

    scheme = uri.split(":", 1)[0]
    drivers = {"postgresql": ("psycopg", "psycopg2"), "postgresql+psycopg": ("psycopg",),
               "postgresql+psycopg2": ("psycopg2",), "mysql": ("MySQLdb", "pymysql")}.get(scheme)
    if drivers and not any(importlib.util.find_spec(d) for d in drivers):
        return (f"tracking.uri={uri}: the database driver for {scheme} is not installed; "
                "pip install 'crowd_pinn[server]' (psycopg for PostgreSQL)")
    return None


def uri_problem(uri: str) -> str | None:
    """Why a tracking URI cannot be used (one sentence), or None: a relative or directory SQLite
    path, a database without its driver, or a tracking server that does not answer."""
    if uri.startswith(("http://", "https://")):
        return _server_problem(uri)
    if _driver_problem(uri):
        return _driver_problem(uri)
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):])
        if not db.is_absolute():
            return f"tracking.uri={uri} is relative; use sqlite:///ABSOLUTE/PATH/mlflow.db"
        if db.is_dir():
            return f"tracking.uri={uri} names a directory; point it at a file such as {db / 'mlflow.db'}"
    return None


STORE_LOCK_TIMEOUT_S = 300


def store_lock(uri: str):
    """A lock held while a SQLite store's schema is created or migrated and the experiment looked up
    or created. Two launches that start together on a fresh store would otherwise both create the
    tables ("table ... already exists") or both add a column ("duplicate column name"). The lock
    file lives in the system's temporary directory, named after the store's absolute path, so the
    launch directory gets no extra file (a SQLite store belongs on a local disk anyway). Other
    stores (a tracking server) need no lock."""
    import contextlib
    import hashlib
    import tempfile

    from filelock import FileLock

    if not uri.startswith("sqlite:///"):
        return contextlib.nullcontext()
    db = Path(uri[len("sqlite:///"):])
    db.parent.mkdir(parents=True, exist_ok=True)
    tag = hashlib.sha256(str(db.resolve()).encode()).hexdigest()[:16]
    return FileLock(str(Path(tempfile.gettempdir()) / f"crowd_pinn-store-{tag}.lock"), timeout=STORE_LOCK_TIMEOUT_S)


def ensure_experiment(uri: str, name: str) -> str:
    """The experiment's id, creating the store and the experiment where they do not exist yet;
    safe when several processes start at once (see :func:`store_lock`)."""
    import mlflow
    from mlflow.tracking import MlflowClient

    with store_lock(uri):
        mlflow.set_tracking_uri(uri)
        client = MlflowClient(uri)
        client.search_experiments(max_results=1)  # opens the store: schema creation and migration
        exp = client.get_experiment_by_name(name)
        if exp is None:
            return client.create_experiment(name, artifact_location=artifact_root(uri, name))
    return exp.experiment_id


def artifact_root(uri: str, experiment: str) -> str | None:
    """Where a new experiment of a SQLite store keeps its runs' files: ``mlruns/<experiment>``
    beside the store. MLflow's own default is ``./mlruns`` of the process that creates the
    experiment, so a store given elsewhere (``tracking.uri=sqlite:////data/mlflow.db``) would have
    its figures and checkpoints written into whatever folder the command was launched from. For the
    default store (``mlflow.db`` in the launch directory) the two agree. Other stores (a tracking
    server) keep their own default: None."""
    if not uri.startswith("sqlite:///"):
        return None
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in experiment).lstrip(".") or "experiment"
    return (Path(uri[len("sqlite:///"):]).resolve().parent / "mlruns" / safe).as_uri()


def job_experiment(uri: str, name: str) -> tuple[str, str | None]:
    """(experiment id, parent run id) for the run of this job: in a multirun, what the launching
    process created (:class:`MlflowSetupCallback`, passed down in the environment); in a single run
    the store's own, whatever a parent shell may have left in the environment."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    try:
        multirun = HydraConfig.get().mode == RunMode.MULTIRUN
    except ValueError:  # not under Hydra
        multirun = False
    exp_id = os.environ.get("CROWD_PINN_EXPERIMENT_ID") if multirun else None
    parent = os.environ.get("CROWD_PINN_PARENT_RUN_ID") if multirun else None
    return exp_id or ensure_experiment(uri, name), parent


class MlflowSetupCallback(Callback):
    """For a multirun: creates the store and experiment in the launching process, before any job starts, and passes
    its id to the jobs (CROWD_PINN_EXPERIMENT_ID). A sweep also gets a parent run
    (CROWD_PINN_PARENT_RUN_ID) that every job's run hangs under; it ends FINISHED when all its
    children did, FAILED otherwise, also when the sweep dies half-way."""

    def __init__(self, tracking_uri: str, experiment: str):
        self.uri, self.experiment = tracking_uri, experiment
        self.parent = None

    def on_multirun_start(self, config, **kwargs):
        import atexit

        from mlflow.tracking import MlflowClient

        problem = uri_problem(self.uri)
        if problem:
            raise SystemExit(f"crowd-pinn: error: {problem}")
        exp_id = ensure_experiment(self.uri, self.experiment)
        os.environ["CROWD_PINN_EXPERIMENT_ID"] = exp_id
        overrides = list(config.hydra.overrides.task)
        client = MlflowClient(self.uri)
        shown = [o for o in overrides if not o.split("=", 1)[0].lstrip("+~").startswith("tracking.")]
        run = client.create_run(exp_id, run_name=clip("sweep " + " ".join(shown), MAX_RUN_NAME),
                                tags=safe_tags({"crowd_pinn.role": "sweep", "sweep.dir": str(config.hydra.sweep.dir),
                                                "sweep.overrides": " ".join(shown)}))
        self.parent = run.info.run_id
        os.environ["CROWD_PINN_PARENT_RUN_ID"] = self.parent
        log.info(f"MLflow sweep parent run {self.parent} in experiment {exp_id} ({self.uri})")
        atexit.register(self.close, "FAILED")

    def on_multirun_end(self, config, **kwargs):
        from mlflow.tracking import MlflowClient

        if self.parent is None:
            return
        exp_id = os.environ["CROWD_PINN_EXPERIMENT_ID"]
        kids = MlflowClient(self.uri).search_runs([exp_id], f"tags.mlflow.parentRunId = '{self.parent}'")
        self.close("FINISHED" if kids and all(k.info.status == "FINISHED" for k in last_tries(kids)) else "FAILED")

    def close(self, status):
        from mlflow.tracking import MlflowClient

        if self.parent is None:
            return
        client = MlflowClient(self.uri)
        if status != "FINISHED":  # jobs killed with the sweep (SIGKILL leaves no chance to say so)
            exp_id = client.get_run(self.parent).info.experiment_id
            for kid in client.search_runs([exp_id], f"tags.mlflow.parentRunId = '{self.parent}' and "
                                                    "attributes.status = 'RUNNING'"):
                client.set_terminated(kid.info.run_id, "KILLED")
        if client.get_run(self.parent).info.status == "RUNNING":
            client.set_terminated(self.parent, status)
        os.environ.pop("CROWD_PINN_PARENT_RUN_ID", None)
        self.parent = None


def last_tries(runs) -> list:
    """The last run of each job: a job that a batch system requeued after its time-limit warning has
    one run per try in its folder (the earlier ones KILLED); the sweep succeeded when each job's last
    try FINISHED."""
    last = {}
    for r in sorted(runs, key=lambda r: r.info.start_time or 0):
        last[r.data.tags.get(RUN_DIR_TAG, r.info.run_id)] = r
    return list(last.values())


def flatten(d, prefix=""):
    out = {}
    for k, v in (d or {}).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


class MetricBuffer:
    """Collects metric rows and writes them with MlflowClient.log_batch, at most once every
    ``flush_s`` seconds (a synchronous log_metric on SQLite costs ~20 ms a call), and at the end."""

    def __init__(self, client, run_id: str, flush_s: float = 10.0):
        self.client, self.run_id, self.flush_s = client, run_id, flush_s
        self.pending, self.last = [], time.monotonic()
        self.seconds = 0.0  # wall time spent writing to the store (the logging cost)

    def add(self, row: dict, step: int):
        from mlflow.entities import Metric

        ts = int(time.time() * 1000)
        for k, v in row.items():
            if k != "iteration" and isinstance(v, (int, float)):
                self.pending.append(Metric(k, float(v), ts, step))
        if time.monotonic() - self.last >= self.flush_s:
            self.flush()

    def flush(self):
        t = time.perf_counter()
        while self.pending:
            chunk, self.pending = self.pending[:MAX_BATCH], self.pending[MAX_BATCH:]
            self.client.log_batch(self.run_id, metrics=chunk)
        self.seconds += time.perf_counter() - t
        self.last = time.monotonic()
