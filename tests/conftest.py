import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # one cache per test session, never the user's ~/.cache; the xdist workers of one session
    # share it (their base temp dirs sit side by side; a data set is written whole, then renamed)
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "cache"
    monkeypatch.setenv("CROWD_PINN_CACHE", str(root))
    yield


@pytest.fixture(scope="session")
def store_template(tmp_path_factory):
    """An empty MLflow store with its schema in place. Creating a store runs MLflow's schema
    migrations (about 5 s on this machine); a test that needs a store, but does not test how one
    is created, starts from a copy of this one (seed_store). Tests of a store that does not
    exist yet (the sweeps, concurrent jobs) keep creating their own."""
    from mlflow.tracking import MlflowClient

    path = tmp_path_factory.getbasetemp() / "store_template" / "mlflow.db"
    path.parent.mkdir(exist_ok=True)
    MlflowClient(f"sqlite:///{path}").search_experiments()
    return path


def seed_store(template: Path, directory: Path) -> str:
    """Copy the empty store ``template`` to ``directory``/mlflow.db (the default store of a
    command launched there); returns its URI."""
    target = Path(directory) / "mlflow.db"
    shutil.copyfile(template, target)
    return f"sqlite:///{target}"


# the default diagnosis.candidates (conf/diagnosis/default.yaml)
DIAGNOSIS_CANDIDATES = ["pressure", "gradient_avoidance", "viscosity", "density_relaxation", "anticipation"]

SMALL_DATA = [
    "data.grid=[40,20]", "data.n_observations=400", "data.n_heldout=100", "data.n_initial=200",
    "data.domain.t=[0.0,1.0]",
]

BIN = Path(sys.executable).parent


def run_cli(args, cwd, cache, timeout=600):
    """Run one of the package's commands (args[0]) in ``cwd`` with its data cache at ``cache``."""
    env = dict(os.environ, CROWD_PINN_CACHE=str(cache))
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([str(BIN / args[0]), *args[1:]], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def sigterm_once_started(args, cwd, cache, run_dir, delay=1.0):
    """Start a command, send SIGTERM ``delay`` s after its run directory has its config.yaml;
    returns (exit code, stderr)."""
    import signal
    import time

    env = dict(os.environ, CROWD_PINN_CACHE=str(cache))
    p = subprocess.Popen([str(BIN / args[0]), *args[1:]], cwd=cwd, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (Path(run_dir) / "config.yaml").exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(delay)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    return p.returncode, err
