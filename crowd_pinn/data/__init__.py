"""Data in and out: the data-set format (scenario.yaml + CSV tables), synthetic scenarios simulated
by the solver, measured trajectories converted to fields (PedPy), their geometry, the noise
models, the observation masks and the simulator-only effects outside the library (each a registry)."""
from crowd_pinn.data.dataset import (COLUMNS, Dataset, Scenario, parse_scenario, read_dataset, read_table,
                                     write_dataset, write_table)
from crowd_pinn.data.geometry import box_layout, read_jupedsim_geometry, rotate_layout, walkable_area
from crowd_pinn.data.noise import FIELDS, NOISE, correlated, gaussian, no_noise, outliers
from crowd_pinn.data.observe import (OBSERVATIONS, density_only, full, gap, observed_share, sensors,
                                     velocity_only)
from crowd_pinn.data.synthetic import (cache_key, default_cache_dir, generate, generate_with_solution,
                                       initial_state, load_or_generate, scenario_model, simulate, slow_zones)
from crowd_pinn.data.sources import (DATA_SOURCES, data_set, measured_trajectories, open_source,
                                     synthetic_scenario)
from crowd_pinn.data.unmodelled import UNMODELLED, unmodelled_forcing
from crowd_pinn.data.trajectories import (DIRECTIONS, UNITS, Trajectories, fields, load, rotation,
                                          steady_window, to_dataset)

__all__ = ["COLUMNS", "DATA_SOURCES", "DIRECTIONS", "Dataset", "FIELDS", "NOISE", "OBSERVATIONS", "Scenario",
           "Trajectories", "UNITS", "UNMODELLED", "box_layout", "cache_key", "correlated", "data_set", "default_cache_dir",
           "density_only", "fields", "full", "gap", "gaussian", "generate", "generate_with_solution",
           "initial_state", "load", "load_or_generate", "measured_trajectories", "no_noise", "observed_share",
           "open_source", "outliers", "parse_scenario", "read_dataset", "read_jupedsim_geometry",
           "read_table", "rotate_layout", "rotation", "scenario_model", "sensors", "simulate", "slow_zones",
           "steady_window", "synthetic_scenario", "to_dataset", "unmodelled_forcing", "velocity_only", "walkable_area",
           "write_dataset", "write_table"]
