"""Where a run's data set comes from, keyed by ``data.kind``: one registry entry per source.

Each source reads its config group (``data``) and returns (the data set, a name for it, notes for
the log). A new source is one ``@DATA_SOURCES.register("name")`` function plus its test. What a
source can serve beyond training is declared beside it with :func:`serves`: ``simulate`` (a
scenario the solver runs, crowd-pinn-simulate), ``convert`` (raw data that crowd-pinn-convert turns
into a data-set directory) and ``several_runs`` (``data.runs``: other runs of the same folder,
calibrated together by crowd-pinn-forecast). The commands ask :func:`check_serves`, never a kind's
name.
"""
from __future__ import annotations

from pathlib import Path

from crowd_pinn.core.config_checks import positive_int
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry
from crowd_pinn.data.dataset import Dataset, read_dataset
from crowd_pinn.data.synthetic import load_or_generate

__all__ = ["DATA_SOURCES", "ROLES", "check_serves", "data_set", "measured_trajectories", "open_source", "serves",
           "synthetic_scenario"]

DATA_SOURCES = Registry("data.kind")
ROLES = {"simulate": "a scenario to simulate", "convert": "raw data to convert",
         "several_runs": "several runs (data.runs)"}
EXAMPLES = {"synthetic": "data=synthetic or data=illustration", "trajectories": "data=hermes_corridor"}


def serves(*roles: str):
    """Declare what a data source serves beyond training (see the module docstring)."""
    unknown = [r for r in roles if r not in ROLES]
    if unknown:
        raise TypeError(f"unknown data-source role {unknown[0]}; roles: {', '.join(ROLES)}")

    def deco(fn):
        fn.roles = frozenset(roles)
        return fn
    return deco


def check_serves(d: dict, role: str, command: str, key: str = "data"):
    """Refuse in one sentence a ``data`` config whose source does not serve ``role``, naming the
    data configs' kinds that do."""
    kind = d.get("kind")
    source = DATA_SOURCES.get(kind)
    if role not in getattr(source, "roles", frozenset()):
        able = [k for k in DATA_SOURCES if role in getattr(DATA_SOURCES[k], "roles", frozenset())]
        raise ConfigError(f"{command} needs {ROLES[role]}, and {key}.kind={kind} is not one; use a data config of "
                          f"kind {' or '.join(able)} (e.g. {EXAMPLES.get(able[0], 'data=...') if able else 'none'})")



@DATA_SOURCES.register("synthetic")
@serves("simulate")
def synthetic_scenario(d: dict) -> tuple[Dataset, str, list[str]]:
    """A scenario simulated by the solver (cached by its config's hash)."""
    positive_int(d.get("n_observations"), "data.n_observations")
    ds, where, generated = load_or_generate(d, d.get("cache_dir"))
    notes = [("generated" if generated else "loaded cached") + f" synthetic data set {where}"]
    ref = ds.scenario.extra.get("refinement")
    if ref and not ref.get("passed", True):
        notes.append(f"WARNING: the data set fails its refinement check ({ref})")
    return ds, str(where), notes


@DATA_SOURCES.register("trajectories")
@serves("convert", "several_runs")
def measured_trajectories(d: dict) -> tuple[Dataset, str, list[str]]:
    """Measured pedestrian trajectories, converted to fields (data/trajectories.py)."""
    from crowd_pinn.data.trajectories import to_dataset  # PedPy loads only for measured data

    ds = to_dataset(d)
    return ds, str(Path(d["root"]) / d["run"]), list(ds.notes)


@DATA_SOURCES.register("dataset")
def data_set(d: dict) -> tuple[Dataset, str, list[str]]:
    """A data-set directory (scenario.yaml + observations.csv, ...) at data.path."""
    if not d.get("path"):
        raise ConfigError("data=dataset needs data.path: add data.path=DIR pointing at a data-set directory")
    return read_dataset(d["path"]), str(d["path"]), []


def open_source(d: dict) -> tuple[Dataset, str, list[str]]:
    """The data set that ``data.kind`` names (an unknown kind fails with the valid ones)."""
    return DATA_SOURCES.get(d.get("kind"))(d)
