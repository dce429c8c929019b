"""Every option of every config group composes and builds; unknown names list the valid ones."""
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from conftest import SMALL_DATA
from crowd_pinn.training.build import build_problem, build_stages, load_data
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.pinn.networks import NETWORKS
from crowd_pinn.cli.entry import config_dir
CONF_DIR = config_dir()

GROUPS = ["model", "optimizer", "sampler", "noise", "observe", "loss", "trainer", "tracking", "data", "diagnosis"]


def _options(group):
    return sorted(p.stem for p in (Path(CONF_DIR) / group).glob("*.yaml"))


def _compose(overrides, command="train"):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(command, overrides=overrides)


def test_the_diagnosis_fits_with_natgrad_and_diagnosis_stepwise_and_adam_are_the_earlier_configurations():
    fast = OmegaConf.to_container(_compose([], "diagnose"), resolve=True)
    assert fast["optimizer"]["name"] == "natgrad" and fast["diagnosis"]["fit"]["optimizer"] == "natgrad"
    # the twins are fitted as the data were (fresh networks), four of them for the score test
    assert fast["diagnosis"]["twin"]["warm_start"] is False and fast["diagnosis"]["twins"] == 4
    assert fast["diagnosis"]["selector"]["name"] == "score" and fast["diagnosis"]["detection"]["inject"]
    earlier = OmegaConf.to_container(_compose(["diagnosis=stepwise"], "diagnose"), resolve=True)
    assert earlier["diagnosis"]["selector"] == {"name": "stepwise", "significance": 0.1, "min_explained": 0.1,
                                                "null_factor": 5.0, "max_effects": 2, "per_round": 2}
    assert earlier["diagnosis"]["twin"]["warm_start"] is True and earlier["diagnosis"]["twins"] == 1
    assert earlier["diagnosis"]["fit"]["twin"] == 100 and earlier["diagnosis"]["detection"] is None
    old = OmegaConf.to_container(_compose(["diagnosis=adam"], "diagnose"), resolve=True)
    assert old["optimizer"]["name"] == "adam" and old["trainer"]["iterations"] == 15000
    assert old["diagnosis"]["fit"] is None and old["diagnosis"]["twin"]["warm_start"] is False
    assert old["diagnosis"]["candidates"] == fast["diagnosis"]["candidates"]
    chosen = OmegaConf.to_container(_compose(["optimizer=lm"], "diagnose"), resolve=True)
    assert chosen["optimizer"]["name"] == "lm"  # the command line wins over the group's choice
    train = OmegaConf.to_container(_compose([]), resolve=True)
    assert train["optimizer"]["name"] == "adam"  # crowd-pinn-train's default is unchanged


CASES = [(g, o) for g in GROUPS for o in _options(g) if g != "data"]


@pytest.mark.parametrize("group,option", CASES, ids=[f"{g}={o}" for g, o in CASES])
def test_every_option_composes_builds_and_steps(group, option):
    command = "diagnose" if group == "diagnosis" else "train"  # the diagnosis group is diagnose.yaml's own
    cfg = _compose([f"{group}={option}", *SMALL_DATA, "trainer.iterations=3"], command)
    c = OmegaConf.to_container(cfg, resolve=True)
    assert c[group]  # the group is present
    data = load_data(c, 0)
    problem = build_problem(c, data, 0)
    stages = build_stages(c, problem, 3)
    assert sum(n for _, n in stages) == 3
    opt = stages[0][0]
    loss, terms = opt.step(problem.residuals)
    assert set(terms) == {"data", "pde", "ic", "bc"} and loss > 0


def test_each_command_has_its_own_config():
    train, diagnose = _compose([]), _compose([], "diagnose")
    assert "diagnosis" not in train and diagnose.diagnosis.selector.name == "score"
    assert OmegaConf.to_container(diagnose.identify) == OmegaConf.to_container(train.identify)  # diagnose = train + diagnosis
    for command in ("simulate", "convert"):
        cfg = _compose([], command)
        assert "data" in cfg and "optimizer" not in cfg and "diagnosis" not in cfg


def test_data_options_compose(tmp_path):
    assert set(_options("data")) >= {"synthetic", "dataset", "illustration", "hermes_corridor"}
    for o in _options("data"):
        cfg = _compose([f"data={o}"])
        assert cfg.data.kind in ("synthetic", "dataset", "trajectories")


def test_trajectory_data_option_builds_and_steps():
    slice_dir = Path(__file__).parent / "data" / "hermes"
    cfg = _compose(["data=hermes_corridor", f"data.root={slice_dir}", "data.run=uo-180-180-070-frames-800-831.txt",
                    "data.frames=[800,831]", "data.frame_step=2", "trainer.iterations=2"])
    c = OmegaConf.to_container(cfg, resolve=True)
    data = load_data(c, 0)
    assert data.dataset.scenario.truth is None and data.dataset.scenario.boundaries["y_max"] == "wall"
    problem = build_problem(c, data, 0)
    (opt, n), = build_stages(c, problem, 2)
    loss, terms = opt.step(problem.residuals)
    assert loss > 0 and set(terms) == {"data", "pde", "ic", "bc"}


def test_the_documented_keys_exist():
    cfg = _compose([])
    for key in ("model.depth", "model.width", "sampler.n_collocation", "noise.level", "data.n_observations",
                "trainer.iterations", "trainer.seed"):
        assert OmegaConf.select(cfg, key) is not None, key
    assert OmegaConf.select(cfg, "data.path", default="missing") is None or "path" in _compose(["data=dataset"]).data
    assert cfg.model.depth == 3 and cfg.model.width == 64 and cfg.sampler.n_collocation == 1024
    assert cfg.data.n_observations == 10000 and cfg.trainer.iterations == 15000
    assert cfg.identify.init.alpha == 0.5 and cfg.identify.init.c == 0.5


def test_unknown_registry_name_lists_valid_names():
    with pytest.raises(ConfigError, match="valid names: fourier, mlp, rbf, resmlp"):
        NETWORKS.build({"name": "transformer"}, lo=[0, 0, 0], hi=[1, 1, 1])


@pytest.mark.parametrize("override,match", [
    ("sampler.n_collocation=0", "n_collocation must be a positive integer"),
    ("model.depth=0", "model.depth and model.width must be positive"),
    ("identify.init.alpha=-1", "identify.init.alpha must be positive"),
])
def test_bad_values_get_config_errors(override, match):
    c = OmegaConf.to_container(_compose([override, *SMALL_DATA]), resolve=True)
    with pytest.raises(ConfigError, match=match):
        build_problem(c, load_data(c, 0), 0)


@pytest.mark.parametrize("key", ["progress", "figures"])
def test_the_trainer_switches_must_be_true_or_false(key):
    from crowd_pinn.training.build import check_trainer

    assert check_trainer({key: False})[key] is False
    with pytest.raises(ConfigError, match=f"trainer.{key} must be true or false, got 'no'"):
        check_trainer({key: "no"})
