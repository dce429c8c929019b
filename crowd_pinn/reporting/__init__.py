"""Figures beside the run and in MLflow (convergence, fundamental diagram, snapshots)."""
from crowd_pinn.reporting.plots import (WEIDMANN, collocation_snapshots, convergence, density_snapshots,
                                        fundamental_diagram, initial_density, weidmann)
from crowd_pinn.reporting.outputs import fit_figures, write_history, write_json

__all__ = ["WEIDMANN", "collocation_snapshots", "convergence", "density_snapshots", "fit_figures",
           "fundamental_diagram", "initial_density", "weidmann", "write_history", "write_json"]
