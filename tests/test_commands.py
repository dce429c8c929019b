"""The commands as a user meets them: configs shipped in the package, a user's config directory on
the search path, launches that start together on a fresh store, the sweep objective, presets that
need -m, the help text, run names that say which data set."""
import json
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from conftest import SMALL_DATA, run_cli, BIN
from crowd_pinn.training.build import RunData
from crowd_pinn.cli.entry import config_dir
from crowd_pinn.data.dataset import Dataset, parse_scenario
from crowd_pinn.diagnosis import fit_key
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.cli.train import check_objective, data_label, objective

ROOT = Path(__file__).resolve().parents[1]


def test_every_config_file_is_shipped_as_package_data():
    """pyproject.toml lists every folder under conf/ as a package of crowd_pinn.conf with its YAML
    files as package data (what a wheel holds): a new group folder left out fails here."""
    import fnmatch

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert meta["package-dir"]["crowd_pinn.conf"] == "conf"
    folders = [ROOT / "conf"] + sorted(p for p in (ROOT / "conf").rglob("*") if p.is_dir() and p.name != "__pycache__")
    for folder in folders:
        package = ".".join(["crowd_pinn.conf", *folder.relative_to(ROOT / "conf").parts])
        assert package in meta["packages"], f"{package} is missing from [tool.setuptools] packages"
        globs = meta["package-data"].get(package, [])
        files = [p.name for p in folder.glob("*.yaml")]
        assert all(any(fnmatch.fnmatch(f, g) for g in globs) for f in files), (package, files, globs)
    for command in ("train", "diagnose", "simulate", "convert"):  # one config per command
        assert Path(config_dir(), f"{command}.yaml").is_file()


def test_a_users_config_directory_joins_the_search_path(tmp_path):
    mine = tmp_path / "myconf" / "model"
    mine.mkdir(parents=True)
    (mine / "tiny.yaml").write_text("name: mlp\ndepth: 1\nwidth: 7\nactivation: tanh\n")
    r = run_cli(["crowd-pinn-train", "--config-dir", str(tmp_path / "myconf"), "model=tiny", "--cfg", "job"],
                tmp_path, tmp_path / "cache")  # the composed config, without training
    assert r.returncode == 0, r.stderr[-2000:]
    import yaml

    composed = yaml.safe_load(r.stdout)
    assert composed["model"] == {"name": "mlp", "depth": 1, "width": 7, "activation": "tanh"}
    assert composed["optimizer"]["name"] == "adam"  # the shipped groups are still there


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_four_launches_at_once_on_a_fresh_store_all_finish(tmp_path):
    env_cache = tmp_path / "cache"
    r = run_cli(["crowd-pinn-simulate", *SMALL_DATA, f"+out={tmp_path / 'warm'}", f"hydra.run.dir={tmp_path / 'h'}"],
                tmp_path, env_cache)  # fills nothing in the store: the store stays fresh
    assert r.returncode == 0 and not (tmp_path / "mlflow.db").exists(), r.stderr[-2000:]
    import os

    env = dict(os.environ, CROWD_PINN_CACHE=str(env_cache))
    procs = [subprocess.Popen([str(BIN / "crowd-pinn-train"), *SMALL_DATA, "trainer.iterations=3", "trainer.threads=1",
                               "trainer.progress=false", "trainer.checkpoint_every=0", f"hydra.run.dir={tmp_path / f'r{i}'}"],
                              cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(4)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0 and "Traceback" not in err, err[-3000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("crowd_pinn").experiment_id])
    ids = {json.loads((tmp_path / f"r{i}" / "result.json").read_text())["mlflow_run_id"] for i in range(4)}
    assert {r.info.run_id for r in runs} == ids and all(r.info.status == "FINISHED" for r in runs)
    assert all(len(client.get_metric_history(i, "alpha")) == 2 for i in ids)  # iterations 1 and 3: nothing lost


def _data(truth=True, heldout=3):
    sc = parse_scenario({"name": "s", "domain": {"x": [0, 1], "y": [0, 1], "t": [0, 1]}, "v_max": 1.0, "v0": [1, 0],
                         "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"},
                         **({"truth": {"alpha": 2.0, "c": 1.5}} if truth else {})})
    rows = np.random.default_rng(0).random((10, 6))
    return RunData(Dataset(sc, rows), rows[3:], rows[:heldout], rows[:2], "s", [])


def test_the_sweep_objective_is_what_optimized_metric_names():
    result = {"rel_error": {"alpha": 0.1, "c": 0.2}, "heldout_rmse": {"rho": 0.01, "vx": 0.02, "vy": 0.03}}
    assert check_objective(None, {"alpha": 2}, 5) == "rel_error_sum"
    assert check_objective(None, None, 5) == "heldout_rmse_sum"
    assert check_objective(None, None, 0) is None  # nothing to return: never a perfect 0.0
    assert objective("rel_error_sum", result) == pytest.approx(0.3)
    assert objective("heldout_rmse_vx", result) == pytest.approx(0.02)
    assert objective("rel_error_c", result) == pytest.approx(0.2)
    with pytest.raises(ConfigError, match="needs the true parameters"):
        check_objective("rel_error_sum", None, 5)
    with pytest.raises(ConfigError, match="needs held-out observations"):
        check_objective("heldout_rmse_sum", {"alpha": 2}, 0)
    with pytest.raises(ConfigError, match="optimized_metric=speed is unknown; valid: rel_error_sum"):
        check_objective("speed", {"alpha": 2}, 5)


def test_an_objective_the_run_cannot_compute_is_refused_before_training(tmp_path):
    r = run_cli(["crowd-pinn-train", *SMALL_DATA, "optimized_metric=heldout_rmse_sum", "data.n_heldout=0",
                 "data.heldout_fraction=0", f"hydra.run.dir={tmp_path / 'r'}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "needs held-out observations" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "r" / "result.json").exists()


def test_a_sweep_preset_without_multirun_is_refused(tmp_path):
    r = run_cli(["crowd-pinn-train", "experiment=architecture", f"hydra.run.dir={tmp_path / 'r'}"], tmp_path,
                tmp_path / "cache")
    assert r.returncode == 2 and "experiment=architecture defines a sweep over model.depth, model.width" in r.stderr
    assert "add -m" in r.stderr and not (tmp_path / "mlflow.db").exists()


def test_diagnosis_reuse_is_keyed_on_the_data_and_the_config():
    c = {"trainer": {"seed": 0, "progress": True, "threads": 1}, "diagnosis": {"reuse": True, "pde_weight": 0.1},
         "model": {"width": 64}, "tracking": {"uri": "a"}}
    base = fit_key(c, _data(), "base")
    assert fit_key({**c, "tracking": {"uri": "b"}, "trainer": {**c["trainer"], "progress": False}}, _data(), "base") == base
    assert fit_key({**c, "diagnosis": {"reuse": False, "pde_weight": 0.1}}, _data(), "base") == base
    verdict_only = {"refit_z": 3.0, "refit_seeds": 2, "refit_max_unexplained": 0.5, "map_times": 5}
    assert fit_key({**c, "diagnosis": {**c["diagnosis"], **verdict_only}}, _data(), "base") == base
    assert fit_key({**c, "diagnosis": {**c["diagnosis"], "pde_weight": 1.0}}, _data(), "base") != base
    assert fit_key({**c, "diagnosis": {**c["diagnosis"], "fit": {"base": 200}}}, _data(), "base") != base
    # the bias twin runs after every other fit: switching it on or changing its budget reuses them,
    # but its own budget is part of its own key
    fit = {"base": 150, "bias_twin": 150}
    with_twin = lambda extra: {**c, "diagnosis": {**c["diagnosis"], "fit": {**fit, **extra}, "bias_correction": True}}
    assert fit_key(with_twin({}), _data(), "base") == fit_key(with_twin({"bias_twin": 50}), _data(), "base")
    assert fit_key(with_twin({}), _data(), "base") == fit_key({**c, "diagnosis": {**c["diagnosis"], "fit": {"base": 150}}},
                                                             _data(), "base")
    assert fit_key(with_twin({}), _data(), "bias_twin") != fit_key(with_twin({"bias_twin": 50}), _data(), "bias_twin")
    other = _data()
    other.train = other.train + 1e-9  # other data, however slightly
    assert fit_key(c, other, "base") != base
    assert fit_key({**c, "model": {"width": 32}}, _data(), "base") != base
    assert fit_key(c, _data(), "twin") != base


def test_run_names_say_which_data_set():
    assert data_label({"path": "/data/sets/exp-7/"}) == "data.path=exp-7"
    assert data_label({"run": "uo-180-180-070.txt", "root": "/x"}) == "data.run=uo-180-180-070.txt"
    assert data_label({"kind": "synthetic"}) is None


def test_help_names_the_groups_and_the_readme(tmp_path):
    r = run_cli(["crowd-pinn-train", "--help"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0
    for word in ("crowd-pinn-train", "model", "optimizer", "sampler", "noise", "data", "README", "trainer.iterations",
                 "--config-dir"):
        assert word in r.stdout, word
