"""How the diagnosis runs its fits: in a second process beside the first or one after another
(the same values either way), threads split between them, later rounds, a fit run ahead and not
needed, and a stop that reaches the second process. The fits are tiny and write no figures
(trainer.figures=false): what is checked is which fits ran, where, and what they gave."""
import json
import sqlite3
from pathlib import Path

import pytest

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.diagnosis import attribution as A

from conftest import SMALL_DATA, run_cli, seed_store


# a tiny diagnosis that always selects one effect and keeps its refit (every selection test and the
# held-out rule switched off), so that every fit of the loop runs
EVERY_FIT = ["data=hidden_pressure", *SMALL_DATA, "data.refinement_check=false", "diagnosis.fit.base=12",
             "diagnosis.fit.twin=6", "diagnosis.fit.augmented=6", "diagnosis.fit.bias_twin=4",
             "diagnosis.fit.settings.rows=256", "trainer.progress=false", "trainer.figures=false",
             "diagnosis.n_eval=512", "diagnosis.twin.cell=0.5", "sampler.n_collocation=256", "diagnosis.twins=1", "diagnosis.detection=null",
             "diagnosis/selector=stepwise", "diagnosis.selector.significance=0", "diagnosis.selector.min_explained=0",
             "diagnosis.selector.null_factor=0", "diagnosis.selector.max_effects=1",
             "diagnosis.refit_max_unexplained=1"]


def fit_values(out: Path) -> dict:
    return {p.name: json.loads((p / "result.json").read_text())["params"]
            for p in sorted(out.iterdir()) if (p / "result.json").exists()}


def test_split_threads_never_gives_a_diagnosis_more_threads_than_it_has():
    from crowd_pinn.diagnosis.fits import split_threads

    assert split_threads(2, 2) == (2, 1, 2) and split_threads(1, 2) == (1, 1, 1) and split_threads(2, 1) == (1, 2, 2)
    assert split_threads(8, 3) == (3, 2, 8) and split_threads(3, 8) == (3, 1, 3)
    split = split_threads(2, 2)
    assert (split.processes, split.per_process, split.threads) == (2, 1, 2)
    for threads in range(1, 9):  # never more threads at once than given
        for workers in range(1, 5):
            s = split_threads(threads, workers)
            assert s.processes * s.per_process <= threads and s.threads == threads
    with pytest.raises(ConfigError, match="diagnosis.workers must be a whole number"):
        split_threads(2, True)


@pytest.mark.slow  # a system test (two diagnoses, one with spawned processes): CI runs it (pytest -m slow)
def test_fits_in_a_second_process_come_out_as_one_after_another(tmp_path, store_template):
    """At 2 threads with diagnosis.workers=2, the seed fit runs beside the base fit and the control
    beside the refit, each in a spawned process, every fit at one thread until the control and the
    seed fit are in, then the bias twin at two; at one thread the same fits run one after another.
    Every fit run at one thread either way, and the refit test, come out the same to the last
    digit, every child run is FINISHED under its parent, and the log says which fits ran in their
    own process."""
    uri = seed_store(store_template, tmp_path)
    runs = {}
    for label, extra in (("parallel", ["trainer.threads=2", "diagnosis.workers=2"]),
                         ("serial", ["trainer.threads=1", "diagnosis.workers=2"])):
        out = tmp_path / label
        r = run_cli(["crowd-pinn-diagnose", *EVERY_FIT, "diagnosis.refit_z=-100", *extra, f"hydra.run.dir={out}",
                     f"tracking.uri={uri}"], tmp_path, tmp_path / "cache")
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
        runs[label] = (out, json.loads((out / "diagnosis.json").read_text()), r.stdout + r.stderr)
    (par, rep_par, err_par), (ser, rep_ser, err_ser) = runs["parallel"], runs["serial"]
    assert rep_par["kept"] and rep_par["bias_correction"]["applied"]
    assert set(fit_values(par)) == {"base", "twin", "augmented", "control", "base_seed1", "bias_twin"}
    one_thread = lambda out: {k: v for k, v in fit_values(out).items() if k != "bias_twin"}  # noqa: E731
    assert one_thread(par) == one_thread(ser)
    for key in ("refit_test", "kept", "selected", "unexplained_fraction"):
        assert rep_par[key] == rep_ser[key], key
    assert rep_ser["bias_correction"]["applied"]
    assert "unused_fits" not in rep_par and "unused_fits" not in rep_ser
    log_par = (par / "diagnose.log").read_text()  # the fits' processes append to the command's log
    for name in ("base_seed1", "control"):
        assert f"[{name}] started in a second process" in err_par and f"[{name}] fitting alpha, c" in log_par
        assert f"[{name}] done in its own process" in log_par
    assert "second process" not in err_ser
    for out in (par, ser):  # trainer.figures=false: the fits' numbers and histories, no figures
        assert all((out / name / "history.csv").exists() for name in fit_values(out))
        assert not list(out.glob("*/*.png"))
    db = sqlite3.connect(f"{tmp_path}/mlflow.db")
    for out in (par, ser):
        parent = json.loads((out / "diagnosis.json").read_text())["mlflow_run_id"]
        kids = db.execute("select r.name, r.status from runs r join tags t on t.run_uuid = r.run_uuid "
                          "where t.key = 'mlflow.parentRunId' and t.value = ?", (parent,)).fetchall()
        assert sorted(kids) == sorted((n, "FINISHED") for n in fit_values(out))
    parent = rep_par["mlflow_run_id"]
    threads = dict(db.execute("select r.name, t.value from runs r join tags t on t.run_uuid = r.run_uuid "
                              "join tags p on p.run_uuid = r.run_uuid where t.key = 'torch.threads' "
                              "and p.key = 'mlflow.parentRunId' and p.value = ?", (parent,)).fetchall())
    assert threads == {**{n: "1" for n in one_thread(par)}, "bias_twin": "2"}


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_after_a_kept_refit_the_loop_tests_the_next_effect_on_the_refits_own_residual(tmp_path, store_template):
    """One effect a round (per_round 1), the tests forced open: round 1 keeps one effect, round 2
    fits the twin of the augmented model, selects a second effect against it, refits with both
    and keeps that; the bias twin is the final model's, and every round's folder is in the manifest."""
    out = tmp_path / "run"
    uri = seed_store(store_template, tmp_path)
    forced = [o for o in EVERY_FIT if "selector" not in o]
    # two candidates whose refits start inside their plausible ranges (a 6-iteration refit barely moves them)
    r = run_cli(["crowd-pinn-diagnose", *forced, "diagnosis.refit_z=-100", "diagnosis.refit_seeds=0",
                 "diagnosis.candidates=[pressure,viscosity]",
                 "diagnosis/selector=stepwise", "diagnosis.selector.significance=0",
                 "diagnosis.selector.min_explained=0", "diagnosis.selector.null_factor=0",
                 "diagnosis.selector.max_effects=2", "diagnosis.selector.per_round=1", f"hydra.run.dir={out}", f"tracking.uri={uri}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    rep = json.loads((out / "diagnosis.json").read_text())
    first, (second,) = rep["selected"], rep["rounds"]
    assert len(first) == 1 and second["round"] == 2 and second["model"] == first
    assert second["selected"] and second["selected"][0] not in first and second["kept"] == second["selected"]
    assert rep["kept"] == first + second["selected"]
    fits = fit_values(out)
    assert {"twin_r2", "augmented_r2", "control_r2", "bias_twin"} <= set(fits)
    magnitudes = {e: A.magnitude(e) for e in rep["kept"]}
    assert set(magnitudes.values()) <= set(rep["augmented"]["params"]) <= set(fits["bias_twin"])
    assert set(magnitudes.values()) <= set(fits["twin_r2"]) | {A.magnitude(second["selected"][0])}
    assert A.magnitude(first[0]) in fits["twin_r2"] and A.magnitude(first[0]) in fits["control_r2"]
    manifest = json.loads((out / ".crowd_pinn-manifest.json").read_text())["files"]
    assert {"twin_r2", "augmented_r2", "control_r2"} <= set(manifest)


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_a_fit_run_ahead_and_not_needed_is_on_record_and_not_in_the_result(tmp_path, store_template):
    """A refit the held-out test rejects: with a second process the seed fit, run beside the base
    fit, was run for nothing. Its run is FINISHED and the report lists it under unused_fits, with
    why; no bias twin runs, and the "after" stays the base model."""
    uri = seed_store(store_template, tmp_path)
    out = tmp_path / "run"
    r = run_cli(["crowd-pinn-diagnose", *EVERY_FIT, "diagnosis.refit_z=100", "trainer.threads=2",
                 "diagnosis.workers=2", f"hydra.run.dir={out}", f"tracking.uri={uri}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    rep = json.loads((out / "diagnosis.json").read_text())
    assert rep["selected"] and not rep["kept"] and rep["augmented"] is None and "bias_correction" not in rep
    assert set(rep["unused_fits"]) == {"base_seed1"} and "no refit needed" in rep["unused_fits"]["base_seed1"]
    assert "unused fits   base_seed1" in r.stdout
    assert set(fit_values(out)) == {"base", "twin", "augmented", "control", "base_seed1"}
    db = sqlite3.connect(f"{tmp_path}/mlflow.db")
    assert set(db.execute("select status from runs").fetchall()) == {("FINISHED",)}


@pytest.mark.slow  # a system test: CI runs it (pytest -m slow)
def test_a_stopped_diagnosis_stops_the_fit_in_its_second_process(tmp_path, store_template):
    """SIGTERM to the command while the seed fit runs in its own process: the command says one
    line (exit 130), and every run it opened, the second process's included, ends KILLED, none
    left RUNNING; the second process is gone."""
    from conftest import sigterm_once_started

    uri = seed_store(store_template, tmp_path)
    out = tmp_path / "run"
    code, err = sigterm_once_started(["crowd-pinn-diagnose", *EVERY_FIT, "diagnosis.fit.base=2000",
                                      "trainer.threads=2", "diagnosis.workers=2", f"hydra.run.dir={out}",
                                      f"tracking.uri={uri}"], tmp_path, tmp_path / "cache", out / "base_seed1")
    assert code == 130 and "Traceback" not in err, err[-3000:]
    db = sqlite3.connect(f"{tmp_path}/mlflow.db")
    status = dict(db.execute("select name, status from runs").fetchall())
    assert status == {"diagnose": "KILLED", "base": "KILLED", "base_seed1": "KILLED"}
    assert not spawned_with(str(tmp_path / "cache"))


def spawned_with(marker: str) -> list[int]:
    """The pids of live multiprocessing-spawned processes whose environment holds ``marker``."""
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if b"spawn_main" in (proc / "cmdline").read_bytes() and marker.encode() in (proc / "environ").read_bytes():
                found.append(int(proc.name))
        except OSError:
            continue
    return found
