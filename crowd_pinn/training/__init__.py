"""The fit loop (stages, resampling, logging rows, time budget, interrupts) and checkpoints that
resume a fit exactly."""
from crowd_pinn.training.metrics import FIELDS, field_rmse, rel_errors, relative_errors
from crowd_pinn.training.checkpoint import FORMAT, CheckpointError, capture, load, restore, save
from crowd_pinn.training.loop import History, NonFiniteLoss, fit
from crowd_pinn.training.build import (MIN_HELDOUT_ROWS, MIN_TRAINING_ROWS, RunData, build_problem,
                                       build_stages, check_trainer, declared_model, iteration_budget,
                                       load_data, thin_data_warnings)
from crowd_pinn.training.tracked_fit import FitPlan, tracked_fit

__all__ = ["CheckpointError", "FIELDS", "FORMAT", "FitPlan", "History", "MIN_HELDOUT_ROWS",
           "MIN_TRAINING_ROWS", "NonFiniteLoss", "RunData", "build_problem", "build_stages", "capture",
           "check_trainer", "declared_model", "field_rmse", "fit", "iteration_budget", "load", "load_data",
           "rel_errors", "relative_errors", "restore", "save", "thin_data_warnings", "tracked_fit"]
