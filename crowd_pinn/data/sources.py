"""Where a run's data set comes from, keyed by ``data.kind``: one registry entry per source.

Each source reads its config group (``data``) and returns (the data set, a name for it, notes for
the log). A new source is one ``@DATA_SOURCES.register("name")`` function plus its test.
"""
from __future__ import annotations

from pathlib import Path

from crowd_pinn.core.config_checks import positive_int
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry
from crowd_pinn.data.dataset import Dataset, read_dataset
from crowd_pinn.data.synthetic import load_or_generate

__all__ = ["DATA_SOURCES", "data_set", "measured_trajectories", "open_source", "synthetic_scenario"]

DATA_SOURCES = Registry("data.kind")


@DATA_SOURCES.register("synthetic")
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
