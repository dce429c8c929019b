"""The MLflow store: where a run's files go."""
from pathlib import Path
from urllib.parse import unquote, urlparse

from mlflow.tracking import MlflowClient

from crowd_pinn.tracking.store import ensure_experiment


def test_a_store_given_elsewhere_keeps_its_runs_files_beside_it(tmp_path, monkeypatch):
    """With the store in one folder and the command launched from another, a run's artifacts land
    beside the store (mlruns/<experiment>/<run>/artifacts) and the launch folder gets nothing;
    a second call finds the same experiment."""
    launch, store = tmp_path / "launch dir", tmp_path / "store"
    launch.mkdir()
    monkeypatch.chdir(launch)
    uri = f"sqlite:///{store / 'mlflow.db'}"
    exp_id = ensure_experiment(uri, "crowd/pinn")
    assert ensure_experiment(uri, "crowd/pinn") == exp_id
    client = MlflowClient(uri)
    run = client.create_run(exp_id)
    note = tmp_path / "note.txt"
    note.write_text("a file to keep")
    client.log_artifact(run.info.run_id, str(note))
    client.set_terminated(run.info.run_id, "FINISHED")
    root = Path(unquote(urlparse(client.get_run(run.info.run_id).info.artifact_uri).path))
    assert root == store / "mlruns" / "crowd_pinn" / run.info.run_id / "artifacts"
    assert (root / "note.txt").read_text() == "a file to keep"
    assert list(launch.iterdir()) == []


def test_an_experiment_folder_stays_inside_the_stores_mlruns(tmp_path):
    from crowd_pinn.tracking.store import artifact_root

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    for name, folder in (("..", "experiment"), ("../../etc", "_.._etc"), ("a b", "a_b")):
        assert Path(unquote(urlparse(artifact_root(uri, name)).path)) == tmp_path / "mlruns" / folder
    assert artifact_root("http://localhost:5000", "crowd_pinn") is None
