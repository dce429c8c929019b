"""crowd-pinn-diagnose end to end: the report, its figures and tables, the detection limits, the
MLflow runs under one parent, the manifest; and a fit that diverges ending it in one sentence."""
import json
import math
import sqlite3

import pytest

from conftest import DIAGNOSIS_CANDIDATES as CANDIDATES, SMALL_DATA, run_cli, seed_store


def test_a_diverged_fit_ends_the_diagnosis_with_one_sentence_and_a_failed_run(tmp_path, store_template):
    """With the physical parameters' damping scaled and the bound on their step lifted, the
    12-iteration base fit of a tiny problem sends c to infinity (docs/optimizers.md); the diagnosis
    says so in one sentence, exit 2, and its parent run is FAILED, instead of scipy's traceback from
    the regression's start. (The same command with the bound, the default, is the next test.)"""
    from mlflow.tracking import MlflowClient

    uri = seed_store(store_template, tmp_path)
    r = run_cli(["crowd-pinn-diagnose", "data=hidden_pressure", *SMALL_DATA, "data.refinement_check=false",
                 "diagnosis.fit.base=12", "diagnosis.fit.twin=6", "diagnosis.fit.augmented=6",
                 "diagnosis.fit.settings.rows=256", "diagnosis.fit.settings.scale_physical=true",
                 "++diagnosis.fit.settings.max_log_step=1e9", "trainer.progress=false",
                 "diagnosis.n_eval=512", "diagnosis.twin.cell=0.5", "sampler.n_collocation=256",
                 f"hydra.run.dir={tmp_path / 'run'}", f"tracking.uri={uri}"], tmp_path, tmp_path / "cache")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-3000:]
    assert "the base fit diverged (c = inf); give it more iterations (diagnosis.fit.base)" in r.stderr
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("crowd_pinn").experiment_id])
    assert {x.info.run_name: x.info.status for x in runs}["diagnose"] == "FAILED"
    assert not (tmp_path / "run" / "diagnosis.json").exists()


INJECT = {"pressure": 0.3, "viscosity": 0.17}  # two injected twins: the detection limits of two effects, the note for the rest


@pytest.mark.slow  # a system test (eleven fits that must see the effect, about 3 minutes): CI runs it (pytest -m slow)
def test_diagnose_command_writes_the_report_and_the_runs(tmp_path, store_template):
    out = tmp_path / "run"
    uri = seed_store(store_template, tmp_path)
    # the pressure set at a larger kappa (0.8) and 2,000 observations: fits of 40 iterations see it
    r = run_cli(["crowd-pinn-diagnose", "data=hidden_pressure", *SMALL_DATA, "data.refinement_check=false",
                 "data.n_observations=2000", "data.n_heldout=400", "data.n_initial=400", "data.truth.kappa=0.8",
                 "diagnosis.fit.base=40", "diagnosis.fit.twin=40", "diagnosis.fit.augmented=40",
                 "diagnosis.fit.settings.rows=256", "trainer.progress=false", "diagnosis.n_eval=512",
                 "diagnosis.twin.cell=0.5", "sampler.n_collocation=256", "~diagnosis.detection.inject",
                 f"+diagnosis.detection.inject={{{','.join(f'{k}:{v}' for k, v in INJECT.items())}}}",
                 f"hydra.run.dir={out}", f"tracking.uri={uri}"],
                tmp_path, tmp_path / "cache")
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((out / "diagnosis.json").read_text())
    # the loop finds the undeclared effect: pressure explains the most, far beyond its share on the
    # twin, and is the one selected (whether the short refit then passes its test is not asked here)
    top = rep["candidates"][0] if rep["candidates"][0]["effect"] == "pressure" else None
    assert rep["selected"] == ["pressure"] and top is not None, rep["candidates"]
    assert top["explained_fraction"] > 5 * top["null_explained_fraction"] and top["significant"]
    for key in ("dataset", "base", "noise_floor", "candidates", "selected", "augmented", "unexplained_fraction",
                "unexplained_region"):
        assert key in rep
    assert set(rep["base"]) >= {"params", "data_rmse", "heldout_rmse", "residual_rms"}
    assert sorted(c["effect"] for c in rep["candidates"]) == sorted(CANDIDATES)
    assert set(rep["unexplained_region"]) >= {"x", "y", "t"}
    for f in ("residual_base.png", "candidates.png", "parameters.png"):
        assert (out / f).stat().st_size > 1000
    for f in ("convergence.png", "fundamental_diagram.png", "initial_density.png"):  # each fit's own (trainer.figures)
        assert (out / "base" / f).stat().st_size > 1000 and (out / "twin" / f).exists()
    assert "candidates    explained" in r.stdout
    db = sqlite3.connect(f"{tmp_path}/mlflow.db")
    runs = dict(db.execute("select name, status from runs").fetchall())
    assert runs["diagnose"] == "FINISHED" and runs["base"] == "FINISHED" and runs["twin"] == "FINISHED"
    parent = db.execute("select run_uuid from runs where name='diagnose'").fetchone()[0]
    kids = db.execute("select count(*) from tags where key='mlflow.parentRunId' and value=?", (parent,)).fetchone()[0]
    # base and twin; with a selection also the refit and its control, and the seed fit when the
    # refit passed the held-out test against the control
    seeded = bool(rep["selected"]) and rep["refit_test"]["seed_spread"] is not None
    # and the bias twin when the refit was kept (diagnosis.bias_correction)
    corrected = rep.get("bias_correction") is not None
    assert corrected == bool(rep.get("kept")) and corrected == (runs.get("bias_twin") == "FINISHED")
    # and, where the command had two threads (diagnosis.workers), the seed fit run ahead beside the
    # base fit that no refit needed, listed as unused
    unused = set(rep.get("unused_fits", {}))
    assert unused <= {"base_seed1"} and not (unused and seeded)
    # the base fit, the null twins and one injected twin per candidate (the detection limits)
    fits_before = 1 + rep["twins"]["count"] + len(rep["detection"]["limits"])
    assert rep["twins"]["count"] == 4 and [lim["effect"] for lim in rep["detection"]["limits"]] == list(INJECT)
    assert rep["detection"]["note"] == ("no injection magnitude in diagnosis.detection.inject for "
                                        + ", ".join(k for k in CANDIDATES if k not in INJECT))
    assert kids == fits_before + 2 * bool(rep["selected"]) + seeded + corrected + len(unused)
    if rep["selected"]:  # the refit ran; it is the "after" only if it passed its test
        assert (rep["augmented"] is not None) == rep["refit_test"]["kept"] == bool(rep["kept"])
        assert runs["control"] == "FINISHED" and (out / "control" / "result.json").exists()
    assert (seeded or bool(unused)) == (runs.get("base_seed1") == "FINISHED")
    # the manifest lists every folder the diagnosis wrote, the seed fit's and the bias twin's too
    manifest = json.loads((out / ".crowd_pinn-manifest.json").read_text())["files"]
    assert {p.name for p in out.iterdir() if p.is_dir() and p.name != ".hydra"} <= set(manifest)
    assert "base_seed1" in manifest and "bias_twin" in manifest
    assert {"twin2", "twin3", "twin4"} | {f"inject_{k}" for k in INJECT} <= set(manifest)
    # the score test on record, the detection limits in the report, the table, a figure and MLflow
    assert top["score"][0]["p_family"] <= 0.05 and len(top["score"][0]["null_z"]) == 4
    for lim in rep["detection"]["limits"]:
        assert lim["limit"] > 0 and 0 <= lim["power_at_injected"] <= 1
        assert lim["limit_range"][0] <= lim["limit"] <= lim["limit_range"][1]
    assert r.stdout.count("  detect      ") == len(INJECT) + 1 and (out / "detection.png").stat().st_size > 1000
    limits = dict(db.execute("select key, value from metrics where run_uuid=? and key like 'detection_limit_%'",
                             (parent,)).fetchall())
    assert {f"detection_limit_{lim['effect']}" for lim in rep["detection"]["limits"] if math.isfinite(lim["limit"])} \
        == set(limits)
