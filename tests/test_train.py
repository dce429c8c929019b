"""End to end: crowd-pinn-train writes an MLflow run with histories, figures and result.json."""
import json

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from conftest import SMALL_DATA, run_cli, seed_store, sigterm_once_started



def _run(args, cwd, env_cache):
    return run_cli(args, cwd, env_cache)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory, store_template):
    work = tmp_path_factory.mktemp("work")
    seed_store(store_template, work)
    return work


@pytest.fixture(scope="module")
def fifty(workdir):
    out = workdir / "run50"
    r = _run(["crowd-pinn-train", "trainer.iterations=50", "trainer.log_every=10", *SMALL_DATA,
              f"hydra.run.dir={out}"], workdir, workdir / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r


def test_fifty_iterations_write_an_mlflow_run_and_result_json(fifty, workdir):
    out, r = fifty
    res = json.loads((out / "result.json").read_text())
    assert set(res["params"]) == {"alpha", "c"} and res["iterations"] == 50
    assert set(res["rel_error"]) == {"alpha", "c"} and set(res["heldout_rmse"]) == {"rho", "vx", "vy"}
    assert set(res["loss_terms"]) == {"data", "pde", "ic", "bc"} and res["wall_s"] > 0
    db = workdir / "mlflow.db"
    assert db.exists() and f"sqlite:///{db}" in r.stderr + r.stdout
    client = MlflowClient(f"sqlite:///{db}")
    exp = client.get_experiment_by_name("crowd_pinn")
    runs = client.search_runs([exp.experiment_id])
    run = next(x for x in runs if x.info.run_id == res["mlflow_run_id"])
    assert run.info.status == "FINISHED"
    assert run.data.tags["optimizer"] == "adam" and run.data.tags["model"] == "mlp"
    assert run.data.params["model.width"] == "64"
    alpha = client.get_metric_history(run.info.run_id, "alpha")
    assert [m.step for m in alpha] == [1, 10, 20, 30, 40, 50]
    assert abs(alpha[-1].value - res["params"]["alpha"]) < 1e-6
    for key in ("loss", "loss_data", "loss_pde", "loss_ic", "loss_bc", "c", "rel_error_alpha", "rel_error_c"):
        assert len(client.get_metric_history(run.info.run_id, key)) == 6, key
    arts = {a.path for a in client.list_artifacts(run.info.run_id)}
    figs = {a.path for a in client.list_artifacts(run.info.run_id, "figures")}
    assert {"config.yaml", "result.json", "history.csv"} <= arts
    assert {"figures/convergence.png", "figures/fundamental_diagram.png", "figures/initial_density.png"} <= figs


def test_train_on_a_simulator_data_set_with_run_dir(workdir):
    ds = workdir / "simdata"
    r = _run(["crowd-pinn-simulate", *SMALL_DATA, f"+out={ds}", f"hydra.run.dir={workdir / 'sim_hydra'}"],
             workdir, workdir / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    assert (ds / "observations.csv").exists() and (ds / "density_snapshots.png").exists()
    snaps = np.load(ds / "snapshots.npz")
    assert snaps["rho"].shape == (len(snaps["t"]), 20, 40) and snaps["t"][-1] == 1.0
    out = workdir / "on_dataset"
    r = _run(["crowd-pinn-train", "data=dataset", f"data.path={ds}", "trainer.iterations=20",
              "trainer.log_every=10", f"hydra.run.dir={out}"], workdir, workdir / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((out / "result.json").read_text())
    assert res["data"] == str(ds) and res["iterations"] == 20
    assert "rel_error" in res and set(res["rel_error"]) == {"alpha", "c"}  # truth recorded by the simulator


def test_bad_data_set_gets_one_sentence_and_no_running_run(workdir):
    ds = workdir / "bad"
    ds.mkdir()
    (ds / "scenario.yaml").write_text(
        "name: x\ndomain: {x: [0, 1], y: [0, 1], t: [0, 1]}\nv_max: 1.4\nv0: [1, 0]\n"
        "boundaries: {x_min: open, x_max: open, y_min: wall, y_max: wall}\n")
    (ds / "observations.csv").write_text("t,x,y,rho,vx\n0,0.5,0.5,0.2,1.0\n")
    r = _run(["crowd-pinn-train", "data=dataset", f"data.path={ds}", "trainer.iterations=5",
              f"hydra.run.dir={workdir / 'bad_run'}"], workdir, workdir / "cache")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "observations.csv: missing column(s) vy" in r.stderr
    db = workdir / "mlflow.db"
    if db.exists():
        client = MlflowClient(f"sqlite:///{db}")
        for exp in client.search_experiments():
            assert not [x for x in client.search_runs([exp.experiment_id]) if x.info.status == "RUNNING"]


def test_non_positive_iterations_are_refused(workdir):
    r = _run(["crowd-pinn-train", "trainer.iterations=0", f"hydra.run.dir={workdir / 'zero'}"], workdir,
             workdir / "cache")
    assert r.returncode == 2 and "trainer.iterations must be a positive integer" in r.stderr
    assert "Traceback" not in r.stderr


def test_diverging_run_is_marked_failed(workdir):
    r = _run(["crowd-pinn-train", "trainer.iterations=200", "optimizer.lr=1e6", "optimizer.lr_final=1e6", "optimizer.param_lr=1e6",
              "trainer.checkpoint_every=1", *SMALL_DATA, f"hydra.run.dir={workdir / 'diverge'}"], workdir, workdir / "cache")
    assert r.returncode == 2 and "became non-finite at iteration" in r.stderr and "Traceback" not in r.stderr
    # the last checkpoint, from finite weights, is kept and named
    assert f"the last checkpoint is kept at {workdir / 'diverge' / 'checkpoint.pt'}" in r.stderr
    import torch
    state = torch.load(workdir / "diverge" / "checkpoint.pt", weights_only=True)
    assert all(torch.isfinite(v).all() for v in state["net"].values()) and all(torch.isfinite(v) for v in state["raw"].values())
    assert not (workdir / "diverge" / "result.json").exists()
    client = MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}")
    exp = client.get_experiment_by_name("crowd_pinn")
    latest = client.search_runs([exp.experiment_id], order_by=["attributes.start_time DESC"], max_results=1)[0]
    assert latest.info.status == "FAILED"


def test_sigterm_marks_the_run_killed(workdir):
    code, err = sigterm_once_started(["crowd-pinn-train", "trainer.iterations=100000", *SMALL_DATA,
                                      f"hydra.run.dir={workdir / 'killed'}"], workdir, workdir / "cache",
                                     workdir / "killed")
    assert code == 130 and "marked KILLED" in err and "Traceback" not in err
    client = MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}")
    exp = client.get_experiment_by_name("crowd_pinn")
    latest = client.search_runs([exp.experiment_id], order_by=["attributes.start_time DESC"], max_results=1)[0]
    assert latest.info.status == "KILLED"


def test_multirun_sweep_logs_one_run_per_job_into_one_experiment(tmp_path, store_template):
    seed_store(store_template, tmp_path)
    r = _run(["crowd-pinn-train", "-m", "trainer.seed=0,1", "trainer.iterations=5", "trainer.log_every=5",
              *SMALL_DATA, f"hydra.sweep.dir={tmp_path / 'sweep'}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    exp = client.get_experiment_by_name("crowd_pinn")
    runs = client.search_runs([exp.experiment_id])
    parent = [x for x in runs if x.data.tags.get("crowd_pinn.role") == "sweep"]
    jobs = [x for x in runs if x.data.tags.get("crowd_pinn.role") != "sweep"]
    names = sorted(x.info.run_name for x in jobs)
    assert len(parent) == 1 and len(jobs) == 2 and all(x.info.status == "FINISHED" for x in runs)
    assert all(x.data.tags["mlflow.parentRunId"] == parent[0].info.run_id for x in jobs)
    assert names[0].startswith("data.domain.t") and names[0].endswith("trainer.seed=0")
    assert len(list((tmp_path / "sweep").glob("*/result.json"))) == 2


@pytest.mark.parametrize("case", ["relative_store", "store_is_a_directory"])
def test_paths_are_checked_before_anything_is_written(workdir, case):
    target = workdir / f"paths_{case}"
    args = {"run_dir_is_a_file": [f"hydra.run.dir={target}"],
            "relative_store": [f"hydra.run.dir={target}", "tracking.uri=sqlite:///relative.db"],
            "store_is_a_directory": [f"hydra.run.dir={target}", f"tracking.uri=sqlite:///{workdir}"]}[case]
    if case == "run_dir_is_a_file":
        target.write_text("not a directory")
    before = sorted(p.name for p in workdir.iterdir())
    r = _run(["crowd-pinn-train", "trainer.iterations=5", *SMALL_DATA, *args], workdir, workdir / "cache")
    expected = {"run_dir_is_a_file": "is a file; set hydra.run.dir to a directory",
                "relative_store": "is relative; use sqlite:///ABSOLUTE/PATH/mlflow.db",
                "store_is_a_directory": "names a directory"}[case]
    assert r.returncode == 2 and expected in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in workdir.iterdir() if p != target) == before
    assert not target.exists()  # a tracking.uri on the command line is refused before Hydra makes the run directory


def test_effects_switch_on_in_training_and_in_the_simulator(workdir):
    out = workdir / "effects"
    r = _run(["crowd-pinn-train", "data=hidden_pressure", "identify.effects=[pressure,viscosity]",
              "+identify.init.kappa=0.2", "trainer.iterations=20", "trainer.log_every=10", *SMALL_DATA,
              f"hydra.run.dir={out}"], workdir, workdir / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((out / "result.json").read_text())
    assert set(res["params"]) == {"alpha", "c", "kappa", "mu"} and "kappa" in res["rel_error"]
    r = _run(["crowd-pinn-train", "identify.effects=[telepathy]", "trainer.iterations=5", *SMALL_DATA,
              f"hydra.run.dir={workdir / 'bad_effect'}"], workdir, workdir / "cache")
    assert r.returncode == 2 and "unknown effect 'telepathy'; valid names: anticipation" in r.stderr
    assert "Traceback" not in r.stderr
    sim = workdir / "sim"
    r = _run(["crowd-pinn-simulate", "data.effects=[anticipation]", "+data.truth.ell=0.5", *SMALL_DATA,
              "data.refinement_check=false", f"+out={sim}", f"hydra.run.dir={workdir / 'simrun'}"],
             workdir, workdir / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    import yaml
    sc = yaml.safe_load((sim / "scenario.yaml").read_text())
    assert sc["truth"]["ell"] == 0.5 and sc["provenance"]["effects"] == ["anticipation"]
