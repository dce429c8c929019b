"""Sweeps: a parallel (joblib) multirun against a store that does not exist yet, its MLflow layout,
the report built from it, and the MLflow server serving the store."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from mlflow.tracking import MlflowClient

from conftest import SMALL_DATA
from processes import stop_process_group

BIN = Path(sys.executable).parent
CONF = str(Path(__file__).resolve().parents[1] / "conf")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    wd = tmp_path_factory.mktemp("sweep")
    env = dict(os.environ, CROWD_PINN_CACHE=str(wd / "cache"))
    assert not (wd / "mlflow.db").exists()
    r = subprocess.run([str(BIN / "crowd-pinn-train"), "-m", "trainer.seed=0,1", "hydra/launcher=joblib",
                        "hydra.launcher.n_jobs=2", "trainer.iterations=20", "trainer.log_every=5",
                        "tracking.experiment=study", *SMALL_DATA, f"hydra.sweep.dir={wd / 'multirun'}"],
                       cwd=wd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return wd


@pytest.mark.slow  # a system test (a joblib sweep on a fresh store): CI runs it (pytest -m slow)
def test_joblib_sweep_makes_one_parent_and_finished_children(sweep):
    client = MlflowClient(f"sqlite:///{sweep / 'mlflow.db'}")
    assert client.get_experiment_by_name("Default") is None or not client.search_runs(["0"])
    exp = client.get_experiment_by_name("study")
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if r.data.tags.get("crowd_pinn.role") == "sweep"]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    kids = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    assert len(kids) == 2 and len(runs) == 3
    for k in kids:
        assert k.info.status == "FINISHED" and k.data.tags["optimizer"] == "adam"
        for key in ("alpha", "c"):
            steps = [m.step for m in client.get_metric_history(k.info.run_id, key)]
            assert steps == [1, 5, 10, 15, 20]
        assert k.data.tags["torch.threads"] == "1"  # one torch thread per job under the joblib launcher


@pytest.mark.slow  # a system test, on the sweep above: CI runs it (pytest -m slow)
def test_report_builds_a_table_from_the_sweep(sweep):
    client = MlflowClient(f"sqlite:///{sweep / 'mlflow.db'}")
    exp = client.get_experiment_by_name("study")
    parent = [r for r in client.search_runs([exp.experiment_id]) if r.data.tags.get("crowd_pinn.role") == "sweep"][0]
    out = sweep / "report"
    r = subprocess.run([str(BIN / "crowd-pinn-report"), "--uri", f"sqlite:///{sweep / 'mlflow.db'}",
                        "--experiment", "study", "--parent", parent.info.run_id, "--by", "trainer.seed",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = (out / "table.csv").read_text().splitlines()
    assert lines[0].startswith("group,runs,alpha_hat,eps_alpha_pct") and len(lines) == 3
    assert lines[1].startswith("trainer.seed=0,1,") and lines[2].startswith("trainer.seed=1,1,")
    assert (out / "trajectories.png").stat().st_size > 1000 and "| trainer.seed=0 |" in (out / "table.md").read_text()
    bad = subprocess.run([str(BIN / "crowd-pinn-report"), "--uri", f"sqlite:///{sweep / 'nope.db'}", "--by", "x"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "no MLflow store" in bad.stderr and "Traceback" not in bad.stderr


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _search_when_up(port, body, server, log, wait_s):
    """The server's answer to runs/search once it listens. It imports MLflow in each of its workers, which
    under a loaded CI machine takes minutes; a server that exits, or answers with an HTTP error, fails at
    once with its log."""
    deadline = time.time() + wait_s
    while time.time() < deadline:
        if server.poll() is not None:
            pytest.fail(f"mlflow ui exited ({server.returncode}):\n{log.read_text()[-3000:]}")
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/2.0/mlflow/runs/search", data=body,
                                     headers={"Content-Type": "application/json"})
        try:
            return json.loads(urllib.request.urlopen(req, timeout=10).read())["runs"]
        except urllib.error.HTTPError as e:
            pytest.fail(f"runs/search answered {e.code}: {e.read()[:500]!r}\n{log.read_text()[-3000:]}")
        except OSError:
            time.sleep(1)
    pytest.fail(f"mlflow ui did not answer in {wait_s} s:\n{log.read_text()[-3000:]}")


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_mlflow_server_serves_the_store(sweep, tmp_path):
    port = _free_port()
    log = tmp_path / "mlflow-ui.log"
    # the command documented in docs/usage.md
    with log.open("w") as sink:
        p = subprocess.Popen([str(BIN / "mlflow"), "ui", "--backend-store-uri", f"sqlite:///{sweep / 'mlflow.db'}",
                              "--host", "127.0.0.1", "--port", str(port)],
                             cwd=sweep, stdout=sink, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        body = json.dumps({"experiment_ids": [MlflowClient(f"sqlite:///{sweep / 'mlflow.db'}")
                                              .get_experiment_by_name("study").experiment_id]}).encode()
        runs = _search_when_up(port, body, p, log, wait_s=300)
        assert len(runs) == 3
        kids = [r for r in runs if any(t["key"] == "mlflow.parentRunId" for t in r["data"].get("tags", []))]
        assert len(kids) == 2 and all({"alpha", "c"} <= {m["key"] for m in k["data"]["metrics"]} for k in kids)
    finally:
        killed = stop_process_group(p.pid, grace_s=120)
    assert not killed, f"mlflow ui outlived SIGTERM for 120 s; SIGKILL ended:\n{killed}\n{log.read_text()[-3000:]}"
    with socket.socket() as s:  # SIGTERM ended the server: its port no longer answers
        assert s.connect_ex(("127.0.0.1", port)) != 0


@pytest.mark.parametrize("name", ["collocation", "architecture", "optimizer", "noise"])
def test_experiment_presets_compose_with_their_sweep(name):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=[f"experiment={name}"], return_hydra_config=True)
    params = dict(cfg.hydra.sweeper.params)
    expected = {"collocation": {"sampler.n_collocation": "512,1024,2048,4096,8192"},
                "architecture": {"model.depth": "2,3,4,5", "model.width": "32,64,96,128"},
                "optimizer": {"optimizer": "adam,natgrad,kfac,ekfac"},
                "noise": {"noise.level": "0.0,0.01,0.05,0.10,0.20"}}[name]
    assert {k: str(v) for k, v in params.items()} == expected
    if name == "noise":
        assert cfg.noise.name == "gaussian"


@pytest.mark.parametrize("launcher", ["joblib", "local_parallel", "submitit_local", "slurm"])
def test_launcher_configs_compose(launcher):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=[f"hydra/launcher={launcher}"], return_hydra_config=True)
    target = cfg.hydra.launcher._target_
    assert target.endswith({"joblib": "JoblibLauncher", "local_parallel": "JoblibLauncher",
                            "submitit_local": "LocalLauncher", "slurm": "SlurmLauncher"}[launcher])
    if launcher == "slurm":
        assert {"partition", "timeout_min", "cpus_per_task", "gpus_per_node"} <= set(cfg.hydra.launcher)


def test_optuna_search_preset_composes():
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the optuna extra: pip install -e '.[optuna]'")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=["hparams_search=optuna"], return_hydra_config=True)
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper") and "optimizer.lr" in cfg.hydra.sweeper.params


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_submitit_local_launcher_runs_a_job(tmp_path):
    env = dict(os.environ, CROWD_PINN_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([str(BIN / "crowd-pinn-train"), "-m", "trainer.seed=3", "hydra/launcher=submitit_local",
                        "trainer.iterations=5", "trainer.log_every=5", *SMALL_DATA,
                        f"hydra.sweep.dir={tmp_path / 'multirun'}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("crowd_pinn").experiment_id])
    kids = [x for x in runs if x.data.tags.get("crowd_pinn.role") != "sweep"]
    assert len(runs) == 2 and len(kids) == 1 and kids[0].info.status == "FINISHED"


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_four_parallel_jobs_on_a_fresh_store_lose_nothing(tmp_path):
    env = dict(os.environ, CROWD_PINN_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([str(BIN / "crowd-pinn-train"), "-m", "trainer.seed=0,1,2,3", "hydra/launcher=joblib",
                        "hydra.launcher.n_jobs=4", "trainer.iterations=30", "trainer.log_every=3",
                        "tracking.experiment=load", *SMALL_DATA, f"hydra.sweep.dir={tmp_path / 'multirun'}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    assert [e.name for e in client.search_experiments()] in (["load", "Default"], ["Default", "load"], ["load"])
    exp = client.get_experiment_by_name("load")
    kids = [x for x in client.search_runs([exp.experiment_id]) if x.data.tags.get("crowd_pinn.role") != "sweep"]
    assert sorted(x.data.params["trainer.seed"] for x in kids) == ["0", "1", "2", "3"]
    for k in kids:
        assert k.info.status == "FINISHED"
        for key in ("loss", "loss_pde", "alpha", "c"):
            assert [m.step for m in client.get_metric_history(k.info.run_id, key)] == [1] + list(range(3, 31, 3))


def test_a_dying_sweep_marks_its_parent_failed_and_orphans_killed(tmp_path, monkeypatch):
    from omegaconf import OmegaConf

    from crowd_pinn.tracking.store import MlflowSetupCallback

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.delenv("CROWD_PINN_PARENT_RUN_ID", raising=False)  # restored at teardown
    monkeypatch.delenv("CROWD_PINN_EXPERIMENT_ID", raising=False)
    cb = MlflowSetupCallback(uri, "dying")
    cfg = OmegaConf.create({"hydra": {"overrides": {"task": ["trainer.seed=0,1"]}, "sweep": {"dir": str(tmp_path)}}})
    cb.on_multirun_start(cfg)
    parent = os.environ["CROWD_PINN_PARENT_RUN_ID"]
    client = MlflowClient(uri)
    exp = os.environ["CROWD_PINN_EXPERIMENT_ID"]
    done = client.create_run(exp, tags={"mlflow.parentRunId": parent})
    client.set_terminated(done.info.run_id, "FINISHED")
    orphan = client.create_run(exp, tags={"mlflow.parentRunId": parent})
    cb.close("FAILED")  # what the atexit hook does when the sweep dies half-way
    assert client.get_run(parent).info.status == "FAILED"
    assert client.get_run(orphan.info.run_id).info.status == "KILLED"
    assert client.get_run(done.info.run_id).info.status == "FINISHED"
    assert "CROWD_PINN_PARENT_RUN_ID" not in os.environ
