"""The cluster path as a user takes it: sweeps through ``hydra/launcher=slurm`` on a single-node
SLURM, logging over HTTP to an MLflow tracking server whose store is PostgreSQL; a job that
reaches its time limit checkpoints, ends KILLED, is requeued and finishes from its checkpoint.

The services are started for this module and stopped by PID (tests/cluster.py). Where they cannot
be started (no root, no packages) the module is skipped with the reason, unless
CROWD_PINN_CLUSTER_TEST=required (as .ci/run sets it once it has installed them): then it fails.

A diagnosis is not among these: its fits run as processes inside the diagnosis's own job
(diagnosis.workers), not as SLURM jobs. The fits share the data and the twin in memory and wait
on each other's results (the control follows the refit, the bias twin the kept refit); a sweep of
diagnoses through SLURM is a sweep like the one tested here, one job per diagnosis.
"""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import SMALL_DATA
import cluster

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def services():
    reason = cluster.missing()
    if reason:
        if os.environ.get("CROWD_PINN_CLUSTER_TEST") == "required":
            pytest.fail(f"the cluster test must run here, but {reason}")
        pytest.skip(reason)
    c = cluster.Cluster()
    try:
        c.start_slurm(cpus=os.cpu_count() or 2)
        store = c.start_postgres()
        c.start_mlflow(store)
        yield c
    finally:
        c.stop()


def _client(c):
    from mlflow.tracking import MlflowClient

    return MlflowClient(c.tracking_uri)


def _launch(c, wd: Path, *overrides, timeout=900):
    env = dict(c.env, CROWD_PINN_CACHE=str(wd / "cache"))
    return subprocess.run([str(BIN / "crowd-pinn-train"), "-m", "hydra/launcher=slurm", "hydra.launcher.partition=debug",
                           "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1", "trainer.threads=1",
                           "trainer.progress=false", f"tracking.uri={c.tracking_uri}", *overrides],
                          cwd=wd, env=env, capture_output=True, text=True, timeout=timeout)


def _runs(c, experiment: str):
    client = _client(c)
    exp = client.get_experiment_by_name(experiment)
    assert exp is not None, f"no experiment {experiment} on the server"
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if r.data.tags.get("crowd_pinn.role") == "sweep"]
    return parents, [r for r in runs if r.data.tags.get("crowd_pinn.role") != "sweep"]


def test_a_slurm_sweep_logs_to_the_server_under_one_parent_even_with_a_long_override_list(services, tmp_path):
    long_list = [*SMALL_DATA, "model.depth=2", "model.width=16", "sampler.n_collocation=256", "optimizer.lr=0.001",
                 "optimizer.lr_final=0.0005", "trainer.log_every=5", "trainer.checkpoint_every=10",
                 "identify.init.alpha=0.6", "identify.init.c=0.4", "loss.weights.data=1.0", "loss.weights.pde=1.0",
                 "loss.weights.ic=1.0", "loss.weights.bc=1.0"]
    overrides = ["trainer.seed=0,1", "trainer.iterations=20", "tracking.experiment=cluster_sweep", *long_list]
    assert len("sweep " + " ".join(overrides)) > 250  # past the name limit of MLflow's SQL stores
    r = _launch(services, tmp_path, *overrides, "hydra.launcher.timeout_min=10")
    assert r.returncode == 0, r.stderr[-4000:]
    parents, kids = _runs(services, "cluster_sweep")
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    assert len(parents[0].info.run_name) <= 250 and "tracking.uri" not in parents[0].info.run_name
    assert len(kids) == 2 and {k.data.tags.get("mlflow.parentRunId") for k in kids} == {parents[0].info.run_id}
    assert all(k.info.status == "FINISHED" for k in kids)
    assert sorted(k.data.params["trainer.seed"] for k in kids) == ["0", "1"]
    assert all("tracking.uri" not in k.info.run_name and len(k.info.run_name) <= 250 for k in kids)
    folders = {Path(k.data.tags["crowd_pinn.run_dir"]) for k in kids}
    assert len(folders) == 2
    for k in kids:  # each job's results in its own folder, and its metrics on the server
        folder = Path(k.data.tags["crowd_pinn.run_dir"])
        assert (folder / "result.json").is_file() and folder.parents[2] == tmp_path / "multirun"
        assert len(folder.name.split("_", 1)[1]) <= 120  # the long override list, cut to a name with a hash
        steps = [m.step for m in _client(services).get_metric_history(k.info.run_id, "alpha")]
        assert steps[-1] == 20


def test_a_job_at_its_time_limit_checkpoints_ends_killed_and_its_requeue_finishes(services, tmp_path):
    # a 2-minute limit with SLURM's warning (SIGUSR2) 60 s before it: the warning comes 30-60 s in,
    # while the fit (time-boxed at 75 s of training a try) still runs. submitit requeues the job;
    # the test then lifts the requeued job's limit, so that the second try is not warned too.
    wd = tmp_path
    env = dict(services.env, CROWD_PINN_CACHE=str(wd / "cache"))
    p = subprocess.Popen([str(BIN / "crowd-pinn-train"), "-m", "hydra/launcher=slurm", "hydra.launcher.partition=debug",
                          "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1", "hydra.launcher.timeout_min=2",
                          "hydra.launcher.signal_delay_s=60", "hydra.launcher.max_num_timeout=2", "trainer.threads=1",
                          "trainer.progress=false", f"tracking.uri={services.tracking_uri}",
                          "tracking.experiment=cluster_timeout", "trainer.seed=7", "trainer.iterations=10000000",
                          "trainer.max_wall_s=75", "trainer.log_every=50", "trainer.checkpoint_every=0", *SMALL_DATA],
                         cwd=wd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lifted, deadline = False, time.time() + 600
        while p.poll() is None and time.time() < deadline:
            if not lifted:
                killed = [k for k in _kids_or_none(services, "cluster_timeout") if k.info.status == "KILLED"]
                if killed:
                    job = services.squeue("-o", "%i").split()
                    assert job, "the timed-out job was not requeued"
                    services.scontrol("update", f"JobId={job[0]}", "TimeLimit=10")
                    lifted = True
            time.sleep(0.5)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err[-4000:]
    parents, kids = _runs(services, "cluster_timeout")
    first, second = sorted(kids, key=lambda k: k.info.start_time)
    assert first.info.status == "KILLED" and second.info.status == "FINISHED"
    assert parents[0].info.status == "FINISHED"  # the job's last try finished
    folder = Path(first.data.tags["crowd_pinn.run_dir"])
    assert second.data.tags["crowd_pinn.run_dir"] == str(folder)  # the requeued job came back to its folder
    assert second.data.tags["resumed_from"] == str(folder / "checkpoint.pt")
    client = _client(services)
    first_steps = [m.step for m in client.get_metric_history(first.info.run_id, "alpha")]
    second_steps = [m.step for m in client.get_metric_history(second.info.run_id, "alpha")]
    # it continued from the checkpoint taken at the warning, between two logged steps, not from the start
    assert first_steps and first_steps[-1] < second_steps[0] <= first_steps[-1] + 50
    log = (folder / "train.log").read_text() if (folder / "train.log").exists() else ""
    assert "requeued" in log or "SLURM_RESTART_COUNT" in log, log[-2000:]


def _kids_or_none(c, experiment):
    client = _client(c)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return []
    return [r for r in client.search_runs([exp.experiment_id]) if r.data.tags.get("crowd_pinn.role") != "sweep"]


def test_an_unreachable_server_is_one_sentence_within_30_s(tmp_path):
    port = cluster.free_port()  # nothing listens there
    t0 = time.perf_counter()
    r = subprocess.run([str(BIN / "crowd-pinn-train"), f"tracking.uri=http://127.0.0.1:{port}", "trainer.iterations=2",
                        *SMALL_DATA], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, CROWD_PINN_CACHE=str(tmp_path / "cache")))
    assert time.perf_counter() - t0 < 30
    assert r.returncode == 2 and "no MLflow tracking server answers" in r.stderr and "Traceback" not in r.stderr
    assert len([line for line in r.stderr.splitlines() if line.startswith("crowd-pinn: error")]) == 1
    assert not (tmp_path / "outputs").exists()  # refused before Hydra made a run folder
