"""What users' tools produce: byte-order marks, semicolons, non-numeric and non-integral values,
out-of-range noise, paths that need quoting, tiny data sets, unknown report keys. Each gets one
sentence naming the key or file and the fix, never a traceback or a silent change."""
import numpy as np
import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import crowd_pinn.tracking.store  # noqa: F401  (registers the ${cwd:} resolver)
from conftest import SMALL_DATA, run_cli
from crowd_pinn.training.build import check_trainer, load_data
from crowd_pinn.cli.entry import config_dir, override_problem
from crowd_pinn.core.config_checks import integer
from crowd_pinn.data.dataset import read_dataset, read_table
from crowd_pinn.core.errors import ConfigError, DataError
from crowd_pinn.pinn.networks import NETWORKS
from crowd_pinn.data.noise import NOISE
from crowd_pinn.optim import OPTIMIZERS
from crowd_pinn.core.registry import Registry
from crowd_pinn.pinn.samplers import SAMPLERS
from crowd_pinn.training import rel_errors

SCENARIO = {"name": "s", "domain": {"x": [0.0, 10.0], "y": [0.0, 5.0], "t": [0.0, 2.0]}, "v_max": 1.4,
            "v0": [1.0, 0.0], "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}}
GOOD = "t,x,y,rho,vx,vy\n0,1,1,0.2,1.0,0.0\n1,2,2,0.3,0.9,0.1\n2,3,2,0.3,0.9,0.1\n"


def _compose(overrides):
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=overrides), resolve=True)


def test_a_byte_order_mark_is_read(tmp_path):
    p = tmp_path / "observations.csv"
    p.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    assert read_table(p).shape == (3, 6)


def test_semicolons_are_named_in_the_error(tmp_path):
    p = tmp_path / "observations.csv"
    p.write_text(GOOD.replace(",", ";"))
    with pytest.raises(DataError, match="the file uses ';'.*columns must be separated by ','"):
        read_table(p)


@pytest.mark.parametrize("registry,cfg,key", [
    (SAMPLERS, {"name": "uniform", "n_collocation": "abc"}, "sampler.n_collocation"),
    (SAMPLERS, {"name": "uniform", "n_collocation": 100.7}, "sampler.n_collocation"),
    (SAMPLERS, {"name": "rad", "n_collocation": 100.7}, "sampler.n_collocation"),
    (NETWORKS, {"name": "mlp", "width": "abc"}, "model.width"),
    (NETWORKS, {"name": "mlp", "depth": 2.5}, "model.depth"),
    (NOISE, {"name": "gaussian", "level": "abc"}, "noise.level"),
])
def test_non_numeric_or_non_integral_values_are_one_sentence(registry, cfg, key):
    extra = {"lo": [0, 0, 0], "hi": [1, 1, 1]} if registry is NETWORKS else {}
    with pytest.raises(ConfigError, match=f"{key} must be an? (integer|finite number), got"):
        registry.build(cfg, **extra)


def test_an_integral_float_is_taken_as_the_integer():
    assert SAMPLERS.build({"name": "sobol", "n_collocation": 1e3}).n == 1000
    assert integer(4.0, "k") == 4 and isinstance(integer(4.0, "k"), int)


def test_optimizer_lr_abc_is_one_sentence():
    import torch

    p = torch.nn.Parameter(torch.zeros(2))
    with pytest.raises(ConfigError, match="optimizer.lr must be a finite number, got 'abc'"):
        OPTIMIZERS.build({"name": "adam", "lr": "abc"}, params=[p], weights={}, iterations=1)


@pytest.mark.parametrize("trainer,match", [
    ({"seed": 1.5}, "trainer.seed must be an integer, got 1.5"),
    ({"seed": -1}, "trainer.seed must be an integer >= 0"),
    ({"seed": "abc"}, "trainer.seed must be an integer"),
    ({"checkpoint_every": 2.5}, "trainer.checkpoint_every must be an integer"),
    ({"max_wall_s": "abc"}, "trainer.max_wall_s must be a finite number"),
    ({"threads": 0}, "trainer.threads must be a positive integer"),
])
def test_trainer_values_are_checked_not_cast(trainer, match):
    with pytest.raises(ConfigError, match=match):
        check_trainer({"seed": 0, **trainer})


@pytest.mark.parametrize("cfg,match", [
    ({"name": "gaussian", "level": 2}, r"noise.level must lie in \[0, 1\], got 2"),
    ({"name": "gaussian", "level": -1}, r"noise.level must lie in \[0, 1\], got -1"),
    ({"name": "correlated", "level": 1.5}, r"noise.level must lie in \[0, 1\]"),
    ({"name": "outliers", "level": 0.1, "fraction": 3}, r"noise.fraction must lie in \[0, 1\]"),
    ({"name": "none", "level": 0.2}, "noise=none adds no noise, so noise.level=0.2 would be ignored"),
])
def test_noise_level_is_range_checked(cfg, match):
    with pytest.raises(ConfigError, match=match):
        NOISE.build(cfg)


def test_composed_noise_none_with_a_level_is_refused():
    c = _compose(["noise=none", "noise.level=0.2"])
    with pytest.raises(ConfigError, match="would be ignored"):
        NOISE.build(c["noise"])


@pytest.mark.parametrize("value", ["/tmp/my data (copy)/set", "/tmp/anaïs/set", "/tmp/daten für/set"])
def test_paths_that_need_quoting_get_the_quoting_in_the_error(value):
    msg = override_problem([f"data.path={value}"])
    assert msg is not None and f"\"data.path='{value}'\"" in msg
    assert override_problem([f"data.path='{value}'"]) is None  # quoted, Hydra reads it


def test_overrides_hydra_reads_as_they_are_pass():
    assert override_problem(["data.path=/tmp/plain/set", "model.width=32", "-m", "--config-dir", "/x"]) is None


def test_a_quoted_non_ascii_path_with_spaces_reads(tmp_path):
    d = tmp_path / "anaïs data"
    d.mkdir()
    (d / "observations.csv").write_text(GOOD)
    (d / "scenario.yaml").write_text(yaml.safe_dump(SCENARIO))
    c = _compose(["data=dataset", f"data.path='{d}'"])
    assert c["data"]["path"] == str(d) and len(read_dataset(c["data"]["path"]).observations) == 3


def test_the_command_says_how_to_quote(tmp_path):
    r = run_cli(["crowd-pinn-train", "data=dataset", "data.path=/tmp/anaïs data"], tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "\"data.path='/tmp/anaïs data'\"" in r.stderr and "Traceback" not in r.stderr


def test_a_three_row_data_set_holds_one_row_out_and_warns(tmp_path):
    (tmp_path / "observations.csv").write_text(GOOD)
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(SCENARIO))
    c = _compose(["data=dataset", f"data.path={tmp_path}"])
    data = load_data(c, 0)
    assert len(data.heldout) == 1 and len(data.train) == 2
    assert any("only 2 training observation(s)" in w for w in data.warnings)
    assert any("only 1 held-out observation(s)" in w for w in data.warnings)
    c["data"]["heldout_fraction"] = 0.0
    assert any("no observations are held out" in w for w in load_data(c, 0).warnings)


def test_rel_errors_with_a_zero_truth_is_the_absolute_error():
    assert rel_errors({"a": 0.5, "b": 3.0}, {"a": 0.0, "b": 2.0}) == {"rel_error_a": 0.5, "rel_error_b": 0.5}


def test_registry_build_keeps_a_bug_inside_a_constructor_a_bug():
    reg = Registry("thing")

    @reg.register("buggy")
    def buggy(size: int = 1):
        return len(size)  # a TypeError of the constructor's own

    with pytest.raises(TypeError, match="has no len"):
        reg.build({"name": "buggy", "size": 3})
    with pytest.raises(ConfigError, match="thing 'buggy' has no setting 'colour'; its settings are size "):
        reg.build({"name": "buggy", "colour": "red"})


def test_registry_build_refuses_a_key_that_only_a_base_class_would_refuse():
    """A class that hands **kw on to its base (the optimizers do) takes the base's keys as its own;
    any other key is one sentence with the valid ones, not a TypeError from inside the build. The
    keys the builder passes itself (params) are not listed as settings."""
    reg = Registry("thing")

    class Base:
        def __init__(self, params, damping: float = 1.0):
            self.params, self.damping = params, damping

    @reg.register("child")
    class Child(Base):
        def __init__(self, params, rows: int = 8, **kw):
            super().__init__(params, **kw)
            self.rows = rows

    built = reg.build({"name": "child", "rows": 4.0, "damping": 2}, params=[1])
    assert (built.rows, built.damping) == (4, 2) and isinstance(built.rows, int)
    with pytest.raises(ConfigError, match=r"thing 'child' has no setting 'scale'; its settings are damping, rows \(remove"):
        reg.build({"name": "child", "scale": True}, params=[1])

    @reg.register("open")
    def open_ended(**kwargs):  # nothing to check a key against: passed as it is
        return kwargs

    assert reg.build({"name": "open", "anything": 1}) == {"anything": 1}


def test_report_refuses_a_key_no_run_has(tmp_path, capsys):
    from mlflow.tracking import MlflowClient

    from crowd_pinn.cli import report
    from crowd_pinn.tracking.store import ensure_experiment

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    run = client.create_run(ensure_experiment(uri, "crowd_pinn"))
    client.log_param(run.info.run_id, "model.depth", "3")
    client.log_metric(run.info.run_id, "alpha", 1.9)
    client.set_terminated(run.info.run_id, "FINISHED")
    with pytest.raises(SystemExit) as e:
        report.main(["--uri", uri, "--by", "nonexistent.key", "--out", str(tmp_path / "rep")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--by nonexistent.key: no selected run has a param or tag" in err
    assert "model.depth" in err and not (tmp_path / "rep").exists()
    report.main(["--uri", uri, "--by", "model.depth", "--out", str(tmp_path / "rep")])
    assert "model.depth=3" in (tmp_path / "rep" / "table.md").read_text()


def test_non_numeric_override_on_the_command_line_is_one_sentence(tmp_path):
    r = run_cli(["crowd-pinn-train", *SMALL_DATA, "sampler.n_collocation=abc", f"hydra.run.dir={tmp_path / 'r'}"],
                tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "sampler.n_collocation must be an integer, got 'abc'" in r.stderr


def test_commands_ask_the_data_source_registry_what_a_source_serves():
    from crowd_pinn.data.sources import DATA_SOURCES, check_serves, serves

    with pytest.raises(ConfigError, match="crowd-pinn-convert needs raw data to convert, and data.kind=synthetic is "
                                          "not one; use a data config of kind trajectories"):
        check_serves({"kind": "synthetic"}, "convert", "crowd-pinn-convert")
    with pytest.raises(ConfigError, match="needs a scenario to simulate, and data.kind=trajectories is not one; use "
                                          "a data config of kind synthetic"):
        check_serves({"kind": "trajectories"}, "simulate", "crowd-pinn-simulate")

    @DATA_SOURCES.register("camera_counts")
    @serves("convert")
    def camera_counts(d):
        return None, "", []
    try:  # a new source that declares the role is taken without touching the commands
        check_serves({"kind": "camera_counts"}, "convert", "crowd-pinn-convert")
        with pytest.raises(ConfigError, match="kind trajectories or camera_counts|kind camera_counts or trajectories"):
            check_serves({"kind": "dataset"}, "convert", "crowd-pinn-convert")
    finally:
        DATA_SOURCES.unregister("camera_counts")
    with pytest.raises(TypeError, match="unknown data-source role"):
        serves("stream")
