"""Data-set reader: every malformed input gets a DataError naming the file, the field and the fix."""
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crowd_pinn.data.dataset import COLUMNS, Dataset, parse_scenario, read_dataset, read_table, write_dataset
from crowd_pinn.core.errors import DataError

SCENARIO = {"name": "s", "domain": {"x": [0.0, 10.0], "y": [0.0, 5.0], "t": [0.0, 2.0]}, "v_max": 1.4,
            "v0": [1.0, 0.0], "boundaries": {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}}
GOOD = "t,x,y,rho,vx,vy\n0,1,1,0.2,1.0,0.0\n1,2,2,0.3,0.9,0.1\n"


def _write(tmp_path, obs=GOOD, scenario=None):
    (tmp_path / "observations.csv").write_text(obs)
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(scenario or SCENARIO))
    return tmp_path


def test_round_trip(tmp_path):
    obs = np.array([[0, 1, 1, 0.2, 1.0, 0.0], [1, 2, 2, 0.3, 0.9, 0.1]])
    sc = parse_scenario(dict(SCENARIO, truth={"alpha": 2.0, "c": 1.5}, rho_max=5.4))
    write_dataset(tmp_path / "d", Dataset(sc, obs))
    ds = read_dataset(tmp_path / "d")
    assert np.allclose(ds.observations, obs) and ds.scenario.truth == {"alpha": 2.0, "c": 1.5}
    assert ds.scenario.rho_max == 5.4 and ds.scenario.boundaries == SCENARIO["boundaries"]


@pytest.mark.parametrize("obs,match", [
    ("t,x,y,rho,vx\n0,1,1,0.2,1\n", r"missing column\(s\) vy"),
    ("t,x,y,rho,vx,vy,z\n0,1,1,0.2,1,0,3\n", r"unexpected column\(s\) z"),
    ("0,1,1,0.2,1,0\n1,1,1,0.2,1,0\n", "no header; add the header line t,x,y,rho,vx,vy"),
    ("t,x,y,rho,vx,vy\n0,1,1,abc,1,0\n", "line 2, column 'rho' is not a number"),
    ("t,x,y,rho,vx,vy\n0,1,1,nan,1,0\n", "line 2, column 'rho' is NaN or infinite"),
    ("t,x,y,rho,vx,vy\n0,1,1,0.2,inf,0\n", "column 'vx' is NaN or infinite"),
    ("t,x,y,rho,vx,vy\n0,1,1,-0.1,1,0\n", "column 'rho' is negative"),
    ("t,x,y,rho,vx,vy\n0,1,1,3.2,1,0\n", "divide persons/m\\^2 by rho_max"),
    ("", "the file is empty"),
    ("t,x,y,rho,vx,vy\n", r"0 data row\(s\)"),
    ("t,x,y,rho,vx,vy\n0,1,1,0.2,1,0\n0,1,1,0.3,1,0\n", "line 3 repeats the \\(t, x, y\\)"),
    ("t,x,y,rho,vx,vy\n0,11,1,0.2,1,0\n1,1,1,0.2,1,0\n", "column 'x' = 11 lies outside domain.x"),
    ("t,x,y,rho,vx,vy\n0,1,1,0.2,1,0\n0,2,1,0.2,1,0\n", "single time"),
    ("t,x,y,rho,vx,vy\n0,1,1,0.2,1\n", "line 2 has 5 fields"),
])
def test_bad_observations(tmp_path, obs, match):
    with pytest.raises(DataError, match=match) as e:
        read_dataset(_write(tmp_path, obs))
    assert "observations.csv" in str(e.value)


@pytest.mark.parametrize("change,match", [
    ({"domain": {"x": [0.0, 0.0], "y": [0, 5], "t": [0, 2]}}, "domain.x' = \\[0.0, 0.0\\] has zero or negative extent"),
    ({"v0": [1.0, 1.0]}, "'v0' = \\[1.0, 1.0\\] has length 1.414, not 1"),
    ({"v0": [0.0, 0.0]}, "'v0' is the zero vector"),
    ({"boundaries": {"x_min": "open", "x_max": "periodic", "y_min": "wall", "y_max": "wall"}},
     "'boundaries.x_max' = 'periodic' is not a boundary type; use one of inflow, open, wall"),
    ({"v_max": -1}, "'v_max' must be positive"),
    ({"obstacles": 3}, "'obstacles' must be a list"),
])
def test_bad_scenarios(tmp_path, change, match):
    with pytest.raises(DataError, match=match) as e:
        read_dataset(_write(tmp_path, scenario=dict(SCENARIO, **change)))
    assert "scenario.yaml" in str(e.value)


def test_missing_key_and_bad_yaml(tmp_path):
    sc = dict(SCENARIO)
    del sc["v_max"]
    with pytest.raises(DataError, match="the key 'v_max' is missing"):
        read_dataset(_write(tmp_path, scenario=sc))
    (tmp_path / "scenario.yaml").write_text("name: [unclosed\n")
    with pytest.raises(DataError, match="not valid YAML"):
        read_dataset(tmp_path)
    with pytest.raises(DataError, match="is not a directory"):
        read_dataset(tmp_path / "nope")


cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=6),
                 st.sampled_from(["", "nan", "1e400", "-0", "0.5"]))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=st.lists(st.sampled_from(list(COLUMNS) + ["z", "", "rho "]), min_size=0, max_size=8),
       rows=st.lists(st.lists(cell, min_size=0, max_size=8), max_size=5))
def test_random_csv_never_crashes(tmp_path, header, rows):
    text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows)
    p = tmp_path / "observations.csv"
    p.write_text(text)
    sc = parse_scenario(SCENARIO)
    try:
        a = read_table(p, sc)
    except DataError:
        return
    assert a.shape[1] == 6 and np.isfinite(a).all() and (a[:, 3] >= 0).all() and (a[:, 3] <= 1).all()


yaml_values = st.recursive(st.one_of(st.none(), st.booleans(), st.floats(), st.integers(), st.text(max_size=5)),
                           lambda ch: st.one_of(st.lists(ch, max_size=3), st.dictionaries(st.text(max_size=5), ch, max_size=3)),
                           max_leaves=10)


@settings(max_examples=200, deadline=None)
@given(st.one_of(yaml_values, st.fixed_dictionaries({k: yaml_values for k in SCENARIO}),
                 st.builds(lambda k, v: {**SCENARIO, k: v}, st.sampled_from(list(SCENARIO) + ["obstacles", "truth", "rho_max"]), yaml_values)))
def test_random_scenarios_never_crash(raw):
    try:
        parse_scenario(raw)
    except DataError:
        pass
