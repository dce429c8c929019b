"""MLflow: the local SQLite store and its experiment, batched metrics, the sweep's parent run, and
the one run lifecycle every command uses (run.py: ``tracked_run``)."""
from crowd_pinn.tracking.store import (MAX_BATCH, STORE_LOCK_TIMEOUT_S, MetricBuffer, MlflowSetupCallback,
                                       ensure_experiment, flatten, job_experiment, store_lock, uri_problem)
from crowd_pinn.tracking.run import PARAM_BATCH, PARAM_MAX_CHARS, TrackedRun, tracked_run

__all__ = ["MAX_BATCH", "MetricBuffer", "MlflowSetupCallback", "PARAM_BATCH", "PARAM_MAX_CHARS",
           "STORE_LOCK_TIMEOUT_S", "TrackedRun", "ensure_experiment", "flatten", "job_experiment",
           "store_lock", "tracked_run", "uri_problem"]
