"""Every run in its own folder, and no command writing into another's: launches in the same second,
the folder's lock, manifests that keep each command to its own purpose."""
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from conftest import SMALL_DATA, run_cli
from crowd_pinn.cli.entry import config_dir
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.owned_dir import check_writable, claim_run_dir
from crowd_pinn.core.resolvers import MAX_DIR_NAME, folder_name

BIN = Path(sys.executable).parent
TINY = ["trainer.iterations=3", "trainer.log_every=1", "trainer.progress=false", "trainer.figures=false", "trainer.threads=1",
        *SMALL_DATA]


def _run_dir(composed) -> str:
    return str(composed.hydra.run.dir)


def test_two_composed_runs_get_two_folders_and_one_run_keeps_its_own():
    names = []
    for _ in range(2):
        with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
            cfg = compose("train", return_hydra_config=True)
        first, again = _run_dir(cfg), _run_dir(cfg)
        assert first == again  # resolved twice, one folder: the token is cached with the config
        names.append(first)
    assert names[0] != names[1] and all(n.startswith("outputs/") for n in names)


def test_a_long_override_list_makes_a_bounded_folder_name_that_stays_distinct():
    a, b = "x=1," * 100 + "seed=0", "x=1," * 100 + "seed=1"
    assert len(folder_name(a)) == MAX_DIR_NAME and folder_name(a) != folder_name(b)
    assert folder_name("trainer.seed=1") == "trainer.seed=1" and "/" not in folder_name("data.run=a/b")


def test_a_folder_in_use_by_another_process_is_refused(tmp_path):
    d = tmp_path / "run"
    claim_run_dir(d, "crowd-pinn-train", ["result.json"])
    code = ("import sys; from crowd_pinn.core.owned_dir import claim_run_dir\n"
            "from crowd_pinn.core.errors import ConfigError\n"
            f"try:\n    claim_run_dir({str(d)!r}, 'crowd-pinn-train', ['result.json'])\n"
            "except ConfigError as e:\n    print(e); sys.exit(3)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr
    assert "is in use by crowd-pinn-train (pid" in r.stdout and str(os.getpid()) in r.stdout
    claim_run_dir(d, "crowd-pinn-train", ["result.json"])  # this process holds it: a rerun goes on


def test_a_folder_of_another_purpose_is_refused(tmp_path):
    run = tmp_path / "run"
    claim_run_dir(run, "crowd-pinn-train", ["result.json"])
    with pytest.raises(ConfigError, match="is the run directory of crowd-pinn-train"):
        check_writable(run, "+out", "crowd-pinn-simulate")
    with pytest.raises(ConfigError, match="is the folder of crowd-pinn-train"):
        claim_run_dir(run, "crowd-pinn-forecast", ["forecast.json"])
    data = tmp_path / "data"
    from crowd_pinn.core.owned_dir import write_manifest

    data.mkdir()
    write_manifest(data, "crowd-pinn-simulate", ["observations.csv"])
    assert check_writable(data, "+out", "crowd-pinn-convert") == data  # both write data sets
    with pytest.raises(ConfigError, match="a data set written by crowd-pinn-simulate"):
        check_writable(data, "--out", "crowd-pinn-report")
    with pytest.raises(ConfigError, match="is the folder of crowd-pinn-simulate"):
        claim_run_dir(data, "crowd-pinn-train", ["result.json"])


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".crowd_pinn-lock"}


def test_simulate_and_convert_pointed_at_a_training_run_are_refused_and_the_run_is_intact(tmp_path):
    run = tmp_path / "run"
    r = run_cli(["crowd-pinn-train", *TINY, f"hydra.run.dir={run}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    before = _digest(run)
    assert "result.json" in before and "config.yaml" in before
    for command in (["crowd-pinn-simulate", *SMALL_DATA], ["crowd-pinn-convert", "data=hermes_corridor"]):
        r = run_cli([*command, f"+out={run}"], tmp_path, tmp_path / "cache")
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-3000:]
        assert len(r.stderr.strip().splitlines()) == 1 and "is the run directory of crowd-pinn-train" in r.stderr
    r = run_cli(["crowd-pinn-forecast", f"hydra.run.dir={run}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "is the folder of crowd-pinn-train" in r.stderr
    assert _digest(run) == before


def _launch_at_once(tmp_path: Path, seeds) -> list[subprocess.Popen]:
    env = dict(os.environ, CROWD_PINN_CACHE=str(tmp_path / "cache"))
    return [subprocess.Popen([str(BIN / "crowd-pinn-train"), *TINY, f"trainer.seed={s}"], cwd=tmp_path, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for s in seeds]


def _folders_hold_their_own_results(tmp_path: Path, seeds):
    """One folder per launch, and in each the config, the result and the log of that launch: the
    result's MLflow run has the folder's seed and names the folder as its own."""
    import yaml
    from mlflow.tracking import MlflowClient

    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    results = sorted((tmp_path / "outputs").glob("*/*/result.json"))
    assert len(results) == len(seeds)
    found = []
    for result in results:
        folder = result.parent
        seed = yaml.safe_load((folder / "config.yaml").read_text())["trainer"]["seed"]
        run = client.get_run(json.loads(result.read_text())["mlflow_run_id"])
        assert run.data.params["trainer.seed"] == str(seed) and run.info.status == "FINISHED"
        assert run.data.tags["crowd_pinn.run_dir"] == str(folder.resolve())
        assert f"result: {folder.resolve() / 'result.json'}" in (folder / "train.log").read_text()
        found.append(seed)
    assert sorted(found) == sorted(seeds)


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
@pytest.mark.parametrize("attempt", [0, 1, 2])
def test_two_launches_in_the_same_second_get_separate_folders(tmp_path, attempt):
    procs = _launch_at_once(tmp_path, [0, 1])
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
    _folders_hold_their_own_results(tmp_path, [0, 1])


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_eight_launches_at_once_get_eight_folders(tmp_path):
    procs = _launch_at_once(tmp_path, range(8))
    for p in procs:
        _, err = p.communicate(timeout=900)
        assert p.returncode == 0, err[-3000:]
    _folders_hold_their_own_results(tmp_path, list(range(8)))


def test_a_refused_folder_gets_no_lock_file(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="already holds files that crowd_pinn did not write"):
        claim_run_dir(mine, "crowd-pinn-train", ["result.json"])
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
