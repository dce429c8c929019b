"""The study runners' bookkeeping (benchmarks/): the Table II runner's table, figure and docs block
from a study folder, without training anything."""
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load(script: str):
    spec = importlib.util.spec_from_file_location(script, ROOT / "benchmarks" / f"{script}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def study():
    return load("architecture_study")


def write_segment(d: Path, iterations_done: int, target: int, errors: tuple[float, float], wall_s: float):
    seg = d / f"seg{len(list(d.glob('seg*'))) + 1}"
    seg.mkdir(parents=True)
    (seg / "config.yaml").write_text(f"trainer:\n  iterations: {target}\noptimizer:\n  name: adam\n")
    (seg / "history.csv").write_text("iteration,rel_error_alpha,rel_error_c,wall_s\n"
                                     f"100,0.02,0.02,1.0\n{iterations_done},{errors[0]},{errors[1]},{wall_s}\n")
    (seg / "result.json").write_text(json.dumps({
        "iterations": iterations_done, "params": {"alpha": 2 * (1 - errors[0]), "c": 1.5 * (1 + errors[1])},
        "rel_error": {"alpha": errors[0], "c": errors[1]},
        "heldout_rmse": {"rho": 1e-3, "vx": 2e-3, "vy": 3e-4}}))


def test_table_marks_finished_unfinished_and_missing_networks(study, tmp_path):
    write_segment(tmp_path / "d2_w32", 15000, 15000, (0.01516, 0.00309), 540.0)
    write_segment(tmp_path / "d3_w32", 4000, 15000, (0.03, 0.004), 200.0)
    write_segment(tmp_path / "d3_w32", 9000, 15000, (0.008, 0.002), 450.0)  # a resumed second segment
    rows = {line.split("|")[1].strip(): line for line in study.table(tmp_path).splitlines()[2:]}
    assert len(rows) == 16
    assert "| 1.516 |" in rows["2 x 32"] and "| 15,000 | 540 |" in rows["2 x 32"]
    assert "9,000 of 15,000 (unfinished)" in rows["3 x 32"] and "| 450 |" in rows["3 x 32"]
    assert "| 9,000 |" in rows["3 x 32"]  # the first logged iteration with both errors under 1 %
    assert "not run" in rows["5 x 128"]


def test_figure_plots_the_scores_and_refuses_an_empty_study(study, tmp_path):
    assert study.figure(study.score_points(tmp_path), tmp_path / "empty.png", "t") is False and not (tmp_path / "empty.png").exists()
    write_segment(tmp_path / "d2_w32", 15000, 15000, (0.01, 0.002), 500.0)
    write_segment(tmp_path / "d2_w64", 7000, 15000, (0.02, 0.003), 300.0)
    points = study.score_points(tmp_path)
    assert points == {2: [(32, pytest.approx(1.2), True), (64, pytest.approx(2.3), False)]}
    assert study.figure(points, tmp_path / "fig" / "t2.png", "t") is True
    assert (tmp_path / "fig" / "t2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_docs_block_is_replaced_in_place_and_a_page_without_it_is_left_alone(tmp_path):
    blocks = load("docs_blocks")
    page = tmp_path / "results.md"
    page.write_text("intro\n<!-- TABLE2 -->\nold\n<!-- /TABLE2 -->\nafter\n<!-- B -->\n<!-- /B -->\n")
    assert blocks.block_text(page, "TABLE2") == "old\n"
    assert blocks.replace_block(page, "TABLE2", "new table\n") is True
    assert page.read_text() == "intro\n<!-- TABLE2 -->\nnew table\n<!-- /TABLE2 -->\nafter\n<!-- B -->\n<!-- /B -->\n"
    assert blocks.replace_blocks(page, {"B": "b\n", "MISSING": "m\n"}) == ["B"]
    assert page.read_text().endswith("<!-- B -->\nb\n<!-- /B -->\n")
    other = tmp_path / "other.md"
    other.write_text("no markers here\n<!-- TABLE2 -->\nonly the start\n")
    before = other.read_text()
    assert blocks.replace_block(other, "TABLE2", "x\n") is False and other.read_text() == before
    assert blocks.block_text(other, "TABLE2") is None
    assert blocks.replace_block(tmp_path / "missing.md", "TABLE2", "x\n") is False


def test_rows_of_an_earlier_sitting_stay_until_the_network_runs_again(study, tmp_path):
    """A fresh checkout has no study folder: the docs block's measured rows are kept, a network
    run now replaces its row, and a rerun under way does not replace a finished earlier row."""
    out = tmp_path / "study"
    write_segment(out / "d2_w32", 15000, 15000, (0.01, 0.002), 500.0)
    write_segment(out / "d3_w64", 3000, 15000, (0.05, 0.01), 120.0)
    page = tmp_path / "results.md"
    earlier_table = study.table(tmp_path / "nothing_here").splitlines()
    earlier_table[2] = "| 2 x 32 | 1.9 | 5.000 | 1.5 | 0.100 | 5.100 | 15,000 | 999 | – | x |"
    earlier_table[7] = "| 3 x 64 | 1.98584 | 0.708 | 1.49824 | 0.118 | 0.826 | 15,000 | 983 | 11,400 | x |"
    earlier_table[8] = "| 3 x 96 | 1.99 | 0.400 | 1.50 | 0.030 | 0.430 | 9,000 of 15,000 (unfinished) | 800 | | |"
    page.write_text("text\n<!-- T -->\n" + "\n".join(earlier_table) + "\n<!-- /T -->\n")
    earlier = study.earlier_rows(page, "T")
    assert sorted(earlier) == [(2, 32), (3, 64), (3, 96)]  # "not run" rows are not kept
    rows = study.table_rows(out, earlier)
    assert "| 1.200 |" in rows[2, 32]  # run in this study: its own row (scores 1.0 + 0.2)
    assert rows[3, 64] == earlier[3, 64]  # finished earlier, only 3,000 iterations now
    assert rows[3, 96] == earlier[3, 96] and "not run" in rows[5, 128]
    points = study.score_points(out, earlier)
    assert points[3] == [(64, pytest.approx(0.826), True), (96, pytest.approx(0.43), False)]


def test_a_column_per_accuracy_threshold(study, tmp_path):
    write_segment(tmp_path / "d3_w64", 400, 400, (0.0005, 0.0002), 90.0)
    write_segment(tmp_path / "d2_w32", 400, 400, (0.004, 0.0002), 60.0)
    lines = study.table(tmp_path, thresholds=(1.0, 0.1, 0.01)).splitlines()
    assert "| to 1 % (it.) | to 0.1 % (it.) | to 0.01 % (it.) |" in lines[0]
    assert all(line.count("|") == lines[0].count("|") for line in lines)  # every row, "not run" included
    rows = {line.split("|")[1].strip(): line for line in lines[2:]}
    assert "| 90 | 400 | 400 | – |" in rows["3 x 64"]  # 0.05 % and 0.02 %: under 0.1 %, not 0.01 %
    assert "| 60 | 400 | – | – |" in rows["2 x 32"]


def write_diagnosis(d: Path, effect: str, explained: float, selected: bool, kept: bool):
    d.mkdir(parents=True)
    (d / "diagnosis.json").write_text(json.dumps({
        "candidates": [{"effect": effect, "explained_fraction": explained, "null_explained_fraction": 0.001},
                       {"effect": "anticipation", "explained_fraction": 0.01, "null_explained_fraction": 0.0}],
        "selected": [effect] if selected else [], "kept": [effect] if kept else []}))


def test_detection_points_tell_kept_from_rejected_and_not_selected(tmp_path):
    diag = load("diagnosis_study")
    write_diagnosis(tmp_path / "viscosity", "viscosity", 0.9, True, True)
    write_diagnosis(tmp_path / "viscosity@0.333", "viscosity", 0.4, True, True)
    write_diagnosis(tmp_path / "viscosity@0.111", "viscosity", 0.11, True, False)  # the refit test said no
    write_diagnosis(tmp_path / "pressure@0.111", "pressure", 0.05, False, False)
    write_diagnosis(tmp_path / "noisy_pressure", "pressure", 0.8, True, True)  # not a detection point
    points = diag.detection_points(tmp_path)
    assert points == {"viscosity": [(0.111, 0.11, 0.001, "rejected"), (0.333, 0.4, 0.001, "kept"),
                                    (1.0, 0.9, 0.001, "kept")],
                      "pressure": [(0.111, 0.05, 0.001, "not selected")]}
    assert diag.detection_plot(tmp_path) == tmp_path / "detection.png" and (tmp_path / "detection.png").stat().st_size > 0
    assert diag.detection_plot(tmp_path / "empty") is None


def test_recorded_sets_are_reused_and_a_set_run_here_is_kept(tmp_path):
    """--reuse: a set recorded in --results is copied where the study reads it (so it is not run
    again); a set already diagnosed in --out keeps its own diagnosis; a set without a record is left
    to run."""
    diag = load("diagnosis_study")
    results, out = tmp_path / "results", tmp_path / "out"
    results.mkdir()
    (results / "a.json").write_text('{"selected": ["pressure"]}')
    (results / "b.json").write_text('{"selected": []}')
    write_diagnosis(out / "b", "viscosity", 0.2, False, False)  # diagnosed here: stays
    assert diag.reuse_records(results, out, ["a", "b", "c"]) == ["a"]
    assert json.loads((out / "a" / "diagnosis.json").read_text()) == {"selected": ["pressure"]}
    assert json.loads((out / "b" / "diagnosis.json").read_text())["candidates"][0]["effect"] == "viscosity"
    assert not (out / "c").exists()


SMALL_HALL = ["domain.t=[0.0,0.5]", "domain.x=[0.0,12.0]", "domain.y=[0.0,6.0]",
              "initial.ridges=[{amplitude: 0.45, y: 2.0, sigma_y: 1.2, x_front: 4.0, width: 1.5}]"]


@pytest.mark.parametrize("data, key", [("hidden_viscosity", "mu"), ("hidden_density_relaxation", "eta")])
def test_the_data_floor_fits_the_declared_effect_from_the_solver_fields(data, key):
    """The solver's own fields (central differences, 0.2 m cells) give back the truth of an effect
    the oracle did not start from: the data floor is a fit, not the truth read back."""
    from crowd_pinn.data.synthetic import simulate
    from crowd_pinn.model import CrowdModel
    dc = load("data_consistency")
    cfg = dc.data_config(data, [*SMALL_HALL, f"truth.{key}=0.4"])
    sc, sol = simulate(cfg, 60, 30)
    model = CrowdModel(sc.v_max, tuple(sc.v0), effects=cfg["effects"])
    states, (X, Y) = sol.states, sol.grid.centres()
    start = {"alpha": 1.0, "c": 1.0, key: 0.1}
    fitted, _, residual = dc.fit_source(model, states, X, Y, sol.times[1] - sol.times[0], sol.grid.dx, sol.grid.dy, start)
    assert list(fitted) == ["alpha", "c", key]
    for name, value in fitted.items():
        assert value == pytest.approx(sc.truth[name], rel=5e-3), name  # measured: under 0.1 % each
    wrong = [fitted["alpha"], fitted["c"], 0.5 * fitted[key]]
    assert (residual(wrong) ** 2).mean() > 4 * (residual(list(fitted.values())) ** 2).mean()


def test_the_data_floor_names_an_unknown_data_config():
    dc = load("data_consistency")
    with pytest.raises(SystemExit, match="no data config .*nosuch.yaml; valid: .*hidden_viscosity"):
        dc.data_config("nosuch", [])


def test_lap_fidelity_takes_the_laplacian_to_second_order_and_the_slope_of_a_scaled_field():
    """The check of a network's lap v (benchmarks/lap_fidelity.py) against an exact Laplacian:
    lap(sin x cos 2y) = -5 sin x cos 2y, with the error falling 4x per halving of the cell; and
    the regression slope of 0.97 times a field on it is 0.97."""
    import numpy as np

    lap_fidelity = load("lap_fidelity")
    errors = []
    for n in (40, 80):
        h = np.pi / n
        x = h * (np.arange(2 * n) + 0.5)
        X, Y = np.meshgrid(x, x)
        field = np.sin(X) * np.cos(2 * Y)
        exact = (-5 * field)[1:-1, 1:-1]
        lap = lap_fidelity.central_laplacian(field, h, h)
        errors.append(np.abs(lap - exact).max())
        assert lap_fidelity.slope(0.97 * lap, lap) == pytest.approx(0.97, rel=1e-12)
        assert errors[-1] <= h ** 2 / 12 * (1 + 16)  # the truncation term: h^2/12 (f_xxxx + f_yyyy)
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.05)


def _pages():
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_every_docs_block_has_a_committed_source():
    """Each generated block of README.md and docs/ is listed in benchmarks/docs_sources.py with a
    result file committed under benchmarks/results/: a block added by hand, or a source whose block
    was dropped from its page, fails here."""
    sources = load("docs_sources")
    found = {(str(page.relative_to(ROOT)), block) for page in _pages() for block in sources.blocks_on(page)}
    assert found == set(sources.SOURCES)
    for source in sources.SOURCES.values():
        assert source.result.startswith("benchmarks/results/") and (ROOT / source.result).is_file(), source
        assert source.command.startswith(("python benchmarks/", "crowd-pinn-")), source


@pytest.mark.parametrize("page,block", sorted(load("docs_sources").SOURCES))
def test_a_docs_block_shows_what_its_committed_result_file_gives(page, block):
    """A docs block shows its result file: the file itself, each of its tables, or what the study's
    renderer makes of it. A number changed by hand, or a rerun committed without the page, fails."""
    sources, blocks = load("docs_sources"), load("docs_blocks")
    shown = blocks.block_text(ROOT / page, block)
    assert shown is not None and sources.shows_source(shown, sources.SOURCES[page, block])


def test_a_changed_number_in_a_block_is_caught(tmp_path):
    """The check above can fail: one digit changed in a shown table is no longer its source."""
    sources = load("docs_sources")
    source = sources.SOURCES["docs/diagnosis.md", "TODAY"]
    shown = (ROOT / source.result).read_text()
    assert sources.shows_source(shown, source)
    digit = next(i for i, ch in enumerate(shown) if ch.isdigit())
    changed = shown[:digit] + str((int(shown[digit]) + 1) % 10) + shown[digit + 1:]
    assert not sources.shows_source(changed, source)


def test_the_readme_links_its_result_files():
    script = load("readme_results")
    shown = load("docs_blocks").block_text(ROOT / "README.md", "RESULTS")
    for name, *_ in [*script.TRAINING, script.DIAGNOSIS, script.FORECAST]:
        assert (ROOT / "benchmarks" / "results" / name).is_file() and f"(benchmarks/results/{name})" in shown
