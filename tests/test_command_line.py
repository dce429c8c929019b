"""The command line before a command runs: per-command help, unknown keys refused with the valid
ones named, fast refusals; and the small guarantees around a run: the interrupt line, the
time-limit signal, the tracking server, MLflow's limits, the iteration budget, the progress bar."""
import ast
import importlib.metadata
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from conftest import SMALL_DATA
from helpers import small_problem
from crowd_pinn.cli.commands import COMMANDS, config_problem, help_text, unknown_key_problem
from crowd_pinn.cli.entry import run_command
from crowd_pinn.core.errors import Interrupted

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]


def _timed(args, cwd):
    t0 = time.perf_counter()
    r = subprocess.run([str(BIN / args[0]), *args[1:]], cwd=cwd, capture_output=True, text=True, timeout=120)
    return r, time.perf_counter() - t0


def test_each_command_has_its_own_help_fast(tmp_path):
    texts = {}
    for module, command in COMMANDS.items():
        r, seconds = _timed([command.name, "--help"], tmp_path)
        assert r.returncode == 0 and seconds < 1.5, (module, seconds, r.stderr[-2000:])
        assert r.stdout.startswith(f"{command.name}: ") and command.example in r.stdout
        texts[module] = r.stdout
    assert len(set(texts.values())) == len(texts)
    assert "+out=DIR" in texts["simulate"] and "+out=DIR" in texts["convert"] and "+out" not in texts["train"]
    assert "diagnosis." in texts["diagnose"] and "forecast." in texts["forecast"]
    assert "  diagnosis: " in texts["diagnose"] and "  diagnosis: " not in texts["train"]
    assert not list(tmp_path.iterdir())  # help writes nothing


def test_a_misspelt_key_is_refused_fast_naming_the_groups_keys(tmp_path):
    r, seconds = _timed(["crowd-pinn-train", "+trainer.n_collocatoin=abc"], tmp_path)
    assert r.returncode == 2 and seconds < 3.0, (seconds, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "no key trainer.n_collocatoin (did you mean sampler.n_collocation?)" in lines[0]
    assert "the keys of trainer are allocator, checkpoint_every, device, dtype, figures, iterations," in lines[0]
    assert not list(tmp_path.iterdir())  # no run folder, no store


@pytest.mark.parametrize("module,args,problem", [
    ("train", ["trainer.iteratons=5"], "no key trainer.iteratons (did you mean trainer.iterations?)"),
    ("train", ["++model.widht=3"], "no key model.widht"),
    ("train", ["+out=x"], "no key out"),
    ("simulate", ["+out=x", "+snapshot_every=0.5", "+plot_times=[0,1]"], None),
    ("simulate", ["+snapshot_evry=0.5"], "crowd-pinn-simulate also takes +out, +snapshot_every, +plot_times"),
    ("train", ["+identify.init.kappa=0.1", "+identify.constants.gamma=2", "identify.effects=[pressure]"], None),
    ("simulate", ["data.effects=[pressure]", "+data.truth.kappa=0.3"], None),
    ("diagnose", ["++diagnosis.fit.settings.max_log_step=1e9", "diagnosis.workers=1"], None),
    ("train", ["data=dataset", "data.path=/x"], None),          # data.path exists in that group's option only
    ("train", ["data.path=/x"], "no key data.path"),
    ("train", ["-m", "optimizer=adam,lbfgs", "optimizer.lrr=1"], "no key optimizer.lrr (did you mean optimizer.lr?)"),
    ("train", ["-m", "trainer.seed=0,1,2", "model.depth=2"], None),
    ("forecast", ["forecast.calibration.max_evals=3"], "the keys of forecast.calibration are"),
    ("diagnose", ["diagnosis.selector.max_efects=1"], "did you mean diagnosis.selector.max_effects?"),
    ("diagnose", ["diagnosis/selector=stepwse"], "diagnosis/selector has no option stepwse (did you mean stepwise?)"),
    ("diagnose", ["diagnosis/selector=stepwise", "diagnosis.selector.null_factor=0"], None),  # a key of that option
    ("diagnose", ["diagnosis.selector.null_factor=0"], "no key diagnosis.selector.null_factor"),  # not of score's
    ("train", ["optimizer=adamw"], "optimizer has no option adamw (did you mean adam?); the options of optimizer are adam,"),
    ("train", ["-m", "optimizer=adam,natgard"], "optimizer has no option natgard (did you mean natgrad?)"),
    ("train", ["experiment=null", "hparams_search=null"], None),
])
def test_unknown_keys_are_refused_and_known_ones_pass(module, args, problem):
    found = unknown_key_problem(COMMANDS[module], args)
    if problem is None:
        assert found is None
    else:
        assert found is not None and problem in found and found.endswith("Nothing was run")


@pytest.mark.parametrize("module,args,problem", [
    ("diagnose", ["diagnosis.twin.initial=measured"], "diagnosis.twin.initial must be one of observed, fitted"),
    ("diagnose", ["trainer.figures=maybe"], "trainer.figures must be true or false, got 'maybe'"),
    ("diagnose", ["diagnosis.twins=1"], "the score selector needs at least 2 null twins"),
    ("diagnose", ["-m", "diagnosis.twins=1,4"], None),  # a sweep: each job checks its own values
    ("diagnose", ["diagnosis.twins=1,4"], None),        # a sweep without -m: Hydra says what is wrong
    ("diagnose", ["diagnosis.twins=4", "hydra.run.dir=/x"], None),
    ("train", ["trainer.progress=no"], "trainer.progress must be true or false, got 'no'"),
    ("train", ["trainer.seed=1"], None),
    ("simulate", ["+out=x"], None),  # no check of its own
])
def test_the_commands_own_checks_run_before_the_run_folder(module, args, problem):
    found = config_problem(COMMANDS[module], args)
    if problem is None:
        assert found is None, found
    else:
        assert found is not None and problem in found and found.endswith("(nothing was written)")


def test_a_refused_value_leaves_no_run_folder(tmp_path):
    r = subprocess.run([str(BIN / "crowd-pinn-train"), "trainer.figures=maybe", f"hydra.run.dir={tmp_path / 'run'}"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == ("crowd-pinn: error: trainer.figures must be true or false, got 'maybe' "
                                "(nothing was written)")
    assert not list(tmp_path.iterdir())  # no run folder, no store


def test_the_help_lists_the_groups_of_the_commands_own_config():
    text = help_text(COMMANDS["simulate"])
    assert "  data: " in text and "  optimizer: " not in text


def test_an_interrupt_before_any_run_says_so(capsys):
    def stopped(cfg):
        raise KeyboardInterrupt()
    with pytest.raises(SystemExit) as e:
        run_command(stopped, {})
    err = capsys.readouterr().err
    assert e.value.code == 130 and "interrupted (Ctrl-C); no MLflow run had started" in err and "()" not in err


def test_the_time_limit_signal_goes_to_the_launchers_handler_after_the_run_is_closed(capsys):
    seen = []
    old = signal.signal(signal.SIGUSR2, lambda signum, frame: seen.append(signum))
    try:
        def warned(cfg):
            raise Interrupted(signal.SIGUSR2, "SIGUSR2 at iteration 7; checkpoint run/checkpoint.pt")
        with pytest.raises(SystemExit) as e:
            run_command(warned, {})
    finally:
        signal.signal(signal.SIGUSR2, old)
    err = capsys.readouterr().err
    assert e.value.code == 130 and seen == [signal.SIGUSR2]
    assert "SIGUSR2 at iteration 7; checkpoint" in err and "requeue" in err


def test_the_loop_checkpoints_and_stops_on_the_time_limit_signal(tmp_path):
    from crowd_pinn.training.loop import fit

    problem, stages = small_problem("cpu", iterations=50)
    sent = []

    def on_log(row):
        if not sent:
            os.kill(os.getpid(), signal.SIGUSR2)
            sent.append(row["iteration"])
    with pytest.raises(Interrupted) as e:
        fit(problem, stages, 50, log_every=5, progress=False, on_log=on_log, checkpoint=tmp_path / "checkpoint.pt")
    assert e.value.signum == signal.SIGUSR2 and "SIGUSR2 at iteration 1" in str(e.value)
    assert (tmp_path / "checkpoint.pt").is_file()


def test_a_requeued_job_finds_its_checkpoint(tmp_path, monkeypatch):
    from crowd_pinn.training.checkpoint import requeued_checkpoint

    (tmp_path / "checkpoint.pt").write_bytes(b"x")
    monkeypatch.delenv("SLURM_RESTART_COUNT", raising=False)
    assert requeued_checkpoint(tmp_path) is None  # a first try starts afresh, whatever is there
    monkeypatch.setenv("SLURM_RESTART_COUNT", "0")
    assert requeued_checkpoint(tmp_path) is None
    monkeypatch.setenv("SLURM_RESTART_COUNT", "1")
    assert requeued_checkpoint(tmp_path) == tmp_path / "checkpoint.pt"
    assert requeued_checkpoint(tmp_path / "elsewhere") is None


def _run(run_id, start, status, folder=None):
    tags = {"crowd_pinn.run_dir": folder} if folder else {}
    return SimpleNamespace(info=SimpleNamespace(run_id=run_id, start_time=start, status=status),
                           data=SimpleNamespace(tags=tags))


def test_a_sweep_counts_each_jobs_last_try():
    from crowd_pinn.tracking.store import last_tries

    runs = [_run("b2", 30, "FINISHED", "/j/1"), _run("a", 10, "FINISHED", "/j/0"), _run("b1", 20, "KILLED", "/j/1"),
            _run("c", 5, "FAILED")]
    assert sorted(r.info.run_id for r in last_tries(runs)) == ["a", "b2", "c"]


def test_names_and_tags_fit_the_sql_stores():
    from crowd_pinn.tracking.store import MAX_RUN_NAME, MAX_TAG_VALUE, clip, safe_tags

    assert clip("x" * 300, MAX_RUN_NAME) == "x" * 247 + "..." and clip("short", 250) == "short"
    tags = safe_tags({"k" * 300: "v" * 9000, "ok": 3})
    assert all(len(k) <= 250 and len(v) <= MAX_TAG_VALUE for k, v in tags.items()) and tags["ok"] == "3"


def test_an_unreachable_server_is_one_sentence_at_once():
    from cluster import free_port
    from crowd_pinn.tracking.store import uri_problem

    t0 = time.perf_counter()
    problem = uri_problem(f"http://127.0.0.1:{free_port()}")
    assert time.perf_counter() - t0 < 30 and problem.startswith("tracking.uri=http://127.0.0.1:")
    assert "no MLflow tracking server answers there" in problem


def test_a_server_that_takes_the_connection_and_never_answers_is_one_sentence_within_30_s():
    """A listening socket that never accepts: the kernel completes the handshake, the request is
    sent, and no answer comes (a hung server, a dropped route). MLflow's own client would retry
    for minutes; the check gives up after SERVER_TIMEOUT_S."""
    import socket

    from crowd_pinn.tracking.store import SERVER_TIMEOUT_S, uri_problem

    with socket.socket() as hung:
        hung.bind(("127.0.0.1", 0))
        hung.listen(1)
        t0 = time.perf_counter()
        problem = uri_problem(f"http://127.0.0.1:{hung.getsockname()[1]}")
        seconds = time.perf_counter() - t0
    assert SERVER_TIMEOUT_S - 1 <= seconds < 30 and "no MLflow tracking server answers there (timed out)" in problem


def test_a_database_without_its_driver_is_one_sentence(monkeypatch):
    import importlib.util

    from crowd_pinn.tracking.store import uri_problem

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name.startswith("psycopg") else real(name, *a))
    assert "pip install 'crowd_pinn[server]'" in uri_problem("postgresql://u@127.0.0.1:5432/mlflow")


def test_trainer_iterations_on_the_command_line_win_over_the_optimizers_own():
    from crowd_pinn.cli.train import prefer_command_line

    config = {"trainer": {"iterations": 5, "log_every": 100}, "optimizer": {"iterations": 3000, "log_every": None}}
    notes = prefer_command_line(config, {"trainer.iterations"})
    assert config["optimizer"]["iterations"] is None and notes == [
        "trainer.iterations=5 from the command line replaces optimizer.iterations=3000"]
    config = {"trainer": {"iterations": 5, "log_every": 100}, "optimizer": {"iterations": 3000}}
    assert prefer_command_line(config, {"trainer.iterations", "optimizer.iterations"}) == []
    assert config["optimizer"]["iterations"] == 3000


def test_the_progress_bar_shows_the_latest_values(monkeypatch):
    from crowd_pinn.training import loop

    shown = []

    class Bar:
        def __init__(self, *a, **k):
            pass

        def set_postfix(self, refresh=False, **values):
            shown.append(values)

        def update(self, n):
            pass

        def close(self):
            pass
    monkeypatch.setattr(loop, "tqdm", Bar)
    monkeypatch.setattr(loop, "BAR_REFRESH_S", 0.0)
    problem, stages = small_problem("cpu", iterations=6)
    loop.fit(problem, stages, 6, log_every=1000, progress=True)
    assert len(shown) == 6 and len({v["loss"] for v in shown}) == 6  # every refresh, fresh values
    assert shown[-1]["alpha"] == f"{problem.values()['alpha']:.4f}"


def test_the_density_maps_have_labelled_axes(tmp_path, monkeypatch):
    import numpy as np

    from crowd_pinn.reporting import plots

    figures = []
    monkeypatch.setattr(plots.plt, "close", lambda fig: figures.append(fig))
    rng = np.random.default_rng(0)
    initial = np.c_[np.zeros(50), rng.uniform(0, 10, 50), rng.uniform(0, 5, 50), rng.uniform(0, 1, 50)]
    plots.initial_density(initial, rng.uniform(0, 1, (50, 3)), tmp_path / "initial_density.png")
    axes = figures[0].axes
    maps = [a for a in axes if a.get_title()]
    assert len(maps) == 3 and all(a.get_xlabel() == "x (m)" and a.get_ylabel() == "y (m)" for a in maps)
    assert all(a.get_ylabel() == plots.DENSITY_LABEL for a in axes if not a.get_title())  # the colour bars


def test_every_package_the_code_imports_is_declared():
    import tomllib

    declared = {d.split(">")[0].split("<")[0].split("[")[0].split("=")[0].strip().lower().replace("_", "-")
                for d in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]}
    owners = importlib.metadata.packages_distributions()
    missing = set()
    for path in (ROOT / "crowd_pinn").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module and not node.level else []
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top == "crowd_pinn":
                    continue
                dists = {d.lower().replace("_", "-") for d in owners.get(top, [top])}
                if not dists & declared:
                    missing.add(f"{top} ({path.relative_to(ROOT)})")
    assert not missing, f"imported but not declared in pyproject.toml: {sorted(missing)}"


def test_a_tracking_uri_stays_out_of_run_names():
    from hydra import compose, initialize_config_dir

    from crowd_pinn.cli.entry import config_dir

    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        cfg = compose("train", overrides=[*SMALL_DATA], return_hydra_config=True)
    assert {"tracking.uri", "tracking.experiment"} <= set(cfg.hydra.job.config.override_dirname.exclude_keys)
