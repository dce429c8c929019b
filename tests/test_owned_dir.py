"""No command deletes or overwrites a file it did not write: +out and the cache replace only what a
crowd_pinn manifest lists, and a directory holding anything else is refused before any write."""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from conftest import SMALL_DATA, run_cli
from crowd_pinn.data.dataset import Dataset, parse_scenario, read_dataset, write_dataset
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.owned_dir import MANIFEST, owned_files

SCENARIO = {"name": "s", "domain": {"x": [0.0, 10.0], "y": [0.0, 5.0], "t": [0.0, 2.0]}, "v_max": 1.4,
            "v0": [1.0, 0.0], "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}}
SLICE = Path(__file__).parent / "data" / "hermes" / "uo-180-180-070-frames-800-831.txt"


def _dataset(heldout=True):
    obs = np.array([[0, 1, 1, 0.2, 1.0, 0.0], [1, 2, 2, 0.3, 0.9, 0.1]])
    return Dataset(parse_scenario(dict(SCENARIO)), obs, obs[:1] if heldout else None)


def _sandbox(root: Path) -> dict:
    """A user's folder: a file and a subfolder with a file. Returns {relative path: bytes}."""
    (root / "sub").mkdir(parents=True)
    (root / "my_notes.txt").write_text("notes")
    (root / "sub" / "thesis.tex").write_text("\\documentclass{article}")
    return _snapshot(root)


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_folder_with_the_users_files_is_refused_and_left_as_it_was(tmp_path):
    before = _sandbox(tmp_path / "box")
    with pytest.raises(ConfigError, match="already holds files that crowd_pinn did not write.*nothing was written"):
        write_dataset(tmp_path / "box", _dataset())
    assert _snapshot(tmp_path / "box") == before
    assert sorted(os.listdir(tmp_path)) == ["box"]  # no temporary sibling left behind


def test_the_current_directory_is_refused(tmp_path, monkeypatch):
    before = _sandbox(tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="did not write"):
        write_dataset(".", _dataset())
    assert _snapshot(tmp_path) == before


def test_a_parent_of_a_run_directory_is_refused(tmp_path):
    run_dir = tmp_path / "outputs" / "2026-12-16" / "10-00-00"
    run_dir.mkdir(parents=True)
    (run_dir / "result.json").write_text("{}")
    before = _snapshot(tmp_path)
    with pytest.raises(ConfigError, match="did not write"):
        write_dataset(tmp_path / "outputs", _dataset())
    assert _snapshot(tmp_path) == before


def test_a_file_as_target_is_refused(tmp_path):
    (tmp_path / "f").write_text("mine")
    with pytest.raises(ConfigError, match="is a file, not a directory"):
        write_dataset(tmp_path / "f", _dataset())
    assert (tmp_path / "f").read_text() == "mine"


def test_an_empty_directory_and_a_new_one_are_written_with_a_manifest(tmp_path):
    (tmp_path / "empty").mkdir()
    for d in (tmp_path / "empty", tmp_path / "new" / "deeper"):
        write_dataset(d, _dataset(), command="test")
        assert set(owned_files(d)) == {"observations.csv", "heldout.csv", "scenario.yaml"}
        assert json.loads((d / MANIFEST).read_text())["written_by"] == "test"
        assert len(read_dataset(d).observations) == 2


def test_rewriting_an_owned_directory_replaces_only_its_own_files(tmp_path):
    d = tmp_path / "ds"
    write_dataset(d, _dataset(heldout=True))
    (d / "my_comment.txt").write_text("the user added this")
    write_dataset(d, _dataset(heldout=False))
    # the stale heldout.csv of the first write is gone (it would be read as part of the new set);
    # the user's own file stays
    assert not (d / "heldout.csv").exists() and (d / "my_comment.txt").read_text() == "the user added this"
    assert set(owned_files(d)) == {"observations.csv", "scenario.yaml"}
    assert read_dataset(d).heldout is None


def test_a_manifest_cannot_name_files_outside_its_directory(tmp_path):
    d = tmp_path / "ds"
    write_dataset(d, _dataset())
    (tmp_path / "precious.txt").write_text("keep")
    (d / MANIFEST).write_text(json.dumps({"files": ["../precious.txt", "observations.csv"]}))
    write_dataset(d, _dataset(heldout=False))
    assert (tmp_path / "precious.txt").read_text() == "keep"


def test_simulate_refuses_a_users_folder_and_the_launch_directory(tmp_path):
    before = _sandbox(tmp_path / "box")
    r = run_cli(["crowd-pinn-simulate", *SMALL_DATA, "+out=box", f"hydra.run.dir={tmp_path / 'h1'}"], tmp_path,
                tmp_path / "cache")
    assert r.returncode == 2 and "already holds files that crowd_pinn did not write" in r.stderr, r.stderr[-2000:]
    assert "Traceback" not in r.stderr and _snapshot(tmp_path / "box") == before
    assert not (tmp_path / "h1").exists()  # refused before Hydra makes its run directory: nothing left behind
    r = run_cli(["crowd-pinn-simulate", *SMALL_DATA, "+out=."], tmp_path / "box", tmp_path / "cache")
    assert r.returncode == 2 and "did not write" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert _snapshot(tmp_path / "box") == before  # no outputs/DATE/TIME/, and no MLflow store: simulate logs nothing


def test_convert_refuses_a_users_folder(tmp_path):
    before = _sandbox(tmp_path / "box")
    r = run_cli(["crowd-pinn-convert", "data=hermes_corridor", f"data.root={SLICE.parent}", f"data.run={SLICE.name}",
                 "data.frames=[800,831]", f"+out={tmp_path / 'box'}", f"hydra.run.dir={tmp_path / 'h'}"],
                tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "did not write" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert _snapshot(tmp_path / "box") == before and not (tmp_path / "h").exists()


def test_simulate_writes_what_the_readme_says_and_can_rewrite_its_own_output(tmp_path):
    out = tmp_path / "sim"
    for _ in range(2):  # the second run replaces the first one's files (they are in its manifest)
        r = run_cli(["crowd-pinn-simulate", *SMALL_DATA, f"+out={out}", "+snapshot_every=0.25",
                     f"hydra.run.dir={tmp_path / 'h'}"], tmp_path, tmp_path / "cache")
        assert r.returncode == 0, r.stderr[-2000:]
    assert set(owned_files(out)) == {"observations.csv", "heldout.csv", "initial.csv", "scenario.yaml",
                                     "snapshots.npz", "density_snapshots.png"}
    snaps = np.load(out / "snapshots.npz")
    assert np.allclose(snaps["t"], [0.0, 0.25, 0.5, 0.75, 1.0]) and snaps["rho"].dtype == np.float32
    assert snaps["rho"].shape == (5, 20, 40)


def test_a_run_directory_with_the_users_files_is_refused(tmp_path):
    box = tmp_path / "box"
    box.mkdir()
    (box / "config.yaml").write_text("my own config")  # a name a run writes
    before = _snapshot(box)
    r = run_cli(["crowd-pinn-train", *SMALL_DATA, "trainer.iterations=2", f"hydra.run.dir={box}"], tmp_path,
                tmp_path / "cache")
    assert r.returncode == 2 and "hydra.run.dir=" in r.stderr and "config.yaml" in r.stderr, r.stderr[-2000:]
    assert _snapshot(box) == before and not (box / ".hydra").exists()  # refused before Hydra writes there


def test_claim_run_dir_allows_hydras_own_files_and_a_rerun(tmp_path):
    from crowd_pinn.core.owned_dir import claim_run_dir

    d = tmp_path / "run"
    (d / ".hydra").mkdir(parents=True)
    (d / "train.log").write_text("log")
    claim_run_dir(d, "crowd-pinn-train", ["result.json"], "train.log")
    (d / "result.json").write_text("{}")
    claim_run_dir(d, "crowd-pinn-train", ["history.csv"], "train.log")  # a rerun into its own directory
    assert set(owned_files(d)) == {"result.json", "history.csv"}
    (d / "notes.txt").write_text("mine")
    claim_run_dir(d, "crowd-pinn-train", ["result.json"], "train.log")  # owned: the user's extra file stays
    assert (d / "notes.txt").read_text() == "mine"
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="did not write \\(notes.txt\\)"):
        claim_run_dir(tmp_path / "other", "crowd-pinn-train", ["result.json"], "train.log")


def test_report_refuses_an_out_folder_with_the_users_files(tmp_path, capsys):
    from crowd_pinn.cli import report

    before = _sandbox(tmp_path / "box")
    (tmp_path / "box" / "table.md").write_text("my table")
    before = _snapshot(tmp_path / "box")
    (tmp_path / "mlflow.db").write_bytes(b"")
    with pytest.raises(SystemExit):
        report.main(["--uri", f"sqlite:///{tmp_path / 'mlflow.db'}", "--by", "model.depth", "--out", str(tmp_path / "box")])
    assert "did not write" in capsys.readouterr().err and _snapshot(tmp_path / "box") == before
