"""Determinism and resume: the same seed gives the same (alpha, c); a run continued from a
checkpoint ends where the uninterrupted run ends, for every kind of optimizer state."""
import json

import pytest
import torch
from hydra import compose, initialize_config_dir
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

import crowd_pinn.tracking.store  # noqa: F401  (registers the ${cwd:} resolver)
from conftest import SMALL_DATA, run_cli, sigterm_once_started
from crowd_pinn.training import checkpoint as ckpt
from crowd_pinn.training.build import build_problem, build_stages, load_data
from crowd_pinn.cli.entry import config_dir
CONF_DIR = config_dir()
from crowd_pinn.training.loop import fit



def _build(overrides, iterations):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        c = OmegaConf.to_container(compose("train", overrides=[*SMALL_DATA, "sampler.resample_every=7",
                                                                 *overrides]), resolve=True)
    data = load_data(c, 0)
    pb = build_problem(c, data, 0)
    return pb, build_stages(c, pb, iterations)


OPTS = {"adam": ["optimizer=adam"],
        "adam_lbfgs": ["optimizer=adam_lbfgs", "optimizer.stages.0.iterations=12"],
        "lm": ["optimizer=lm", "optimizer.rows=64"],
        "natgrad": ["optimizer=natgrad", "optimizer.rows=64"],
        "kfac": ["optimizer=kfac", "optimizer.update_every=4"],
        "ekfac": ["optimizer=ekfac", "optimizer.update_every=4"],
        # loss=ntk draws random rows for its kernel traces: its generator is in the checkpoint
        "adam+ntk": ["optimizer=adam", "loss=ntk", "loss.every=3", "loss.rows=8"]}


@pytest.mark.parametrize("name", sorted(OPTS))
def test_resume_reaches_the_uninterrupted_result(name, tmp_path):
    n, cut = 24, 10
    pb, stages = _build(OPTS[name], n)
    fit(pb, stages, n, log_every=5, progress=False)
    full = pb.values()

    pb1, st1 = _build(OPTS[name], n)
    path = tmp_path / "checkpoint.pt"
    fit(pb1, st1, n, log_every=5, progress=False, checkpoint=path, stop_after=cut)
    assert path.exists()
    pb2, st2 = _build(OPTS[name], n)
    start = ckpt.restore(pb2, st2, ckpt.load(path))
    assert start[0] == cut and [r["iteration"] for r in start[1]] == [1, 5, 10]
    hist, _ = fit(pb2, st2, n, log_every=5, progress=False, start=start)
    assert [r["iteration"] for r in hist.rows] == [1, 5, 10, 15, 20, 24]
    for k in full:
        assert pb2.values()[k] == pytest.approx(full[k], rel=1e-10), (name, k)


def test_same_seed_same_result():
    out = []
    for _ in range(2):
        pb, stages = _build(["optimizer=adam"], 30)
        fit(pb, stages, 30, log_every=10, progress=False)
        out.append(pb.values())
    for k in out[0]:
        assert out[1][k] == pytest.approx(out[0][k], rel=1e-6)


def test_checkpoint_loads_safely_and_bad_files_get_one_sentence(tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ckpt.CheckpointError, match="not a crowd_pinn checkpoint"):
        ckpt.load(bad)
    with pytest.raises(ckpt.CheckpointError, match="no such checkpoint file"):
        ckpt.load(tmp_path / "missing.pt")

    from fractions import Fraction  # any object that needs unpickling is refused (weights_only)
    torch.save({"format": 1, "x": Fraction(1, 3)}, tmp_path / "evil.pt")
    with pytest.raises(ckpt.CheckpointError, match="not a crowd_pinn checkpoint"):
        ckpt.load(tmp_path / "evil.pt")


def _train(args, cwd):
    return run_cli(["crowd-pinn-train", *args], cwd, cwd / "cache")


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_sigterm_checkpoint_then_resume_matches_an_uninterrupted_run(tmp_path):
    common = ["trainer.iterations=400", "trainer.log_every=50", "trainer.threads=1", "trainer.checkpoint_every=0",
              *SMALL_DATA]
    r = _train([*common, f"hydra.run.dir={tmp_path / 'full'}"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    full = json.loads((tmp_path / "full" / "result.json").read_text())["params"]

    code, err = sigterm_once_started(["crowd-pinn-train", *common, f"hydra.run.dir={tmp_path / 'cut'}"], tmp_path,
                                     tmp_path / "cache", tmp_path / "cut", delay=1.5)
    assert code == 130 and "marked KILLED" in err and "checkpoint" in err, err[-2000:]
    assert (tmp_path / "cut" / "checkpoint.pt").exists() and not (tmp_path / "cut" / "result.json").exists()
    stopped = ckpt.load(tmp_path / "cut" / "checkpoint.pt")["iteration"]
    assert 0 < stopped < 400

    r = _train([*common, f"trainer.resume={tmp_path / 'cut' / 'checkpoint.pt'}", f"hydra.run.dir={tmp_path / 'resumed'}"],
               tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((tmp_path / "resumed" / "result.json").read_text())
    for k in full:
        assert res["params"][k] == pytest.approx(full[k], rel=1e-6)
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("crowd_pinn").experiment_id])
    status = sorted((x.info.status, "resumed_from" in x.data.tags) for x in runs)
    assert status == [("FINISHED", False), ("FINISHED", True), ("KILLED", False)]

    r = _train([*common, f"trainer.resume={tmp_path / 'nope.pt'}", f"hydra.run.dir={tmp_path / 'bad'}"], tmp_path)
    assert r.returncode == 2 and "no such checkpoint file" in r.stderr and "Traceback" not in r.stderr
