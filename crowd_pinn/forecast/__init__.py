"""Forecasts of measured crowds by simulation, with the baselines they are held against.

fields     measured fields back on their (t, y, x) grid, the calibration / held-out split
simulate   the solver from a measured start state, fed with measured boundary data
calibrate  parameters by multiple shooting on the calibration window (plausible ranges)
least_squares  the bounded structured Gauss–Newton fit, one solver pass per iterate
workers    independent fits side by side in worker processes
scoring    RMSE on the scored cells, error over forecast time
"""
from crowd_pinn.forecast.calibrate import (PLAUSIBLE, Calibration, Interval, ModelSpec, bootstrap, calibrate,
                                          convergence_phrase, shooting_windows)
from crowd_pinn.forecast.fields import GridFields
from crowd_pinn.forecast.least_squares import LsqResult, solve_bounded
from crowd_pinn.forecast.scoring import FIELD_NAMES, error_over_time, rmse
from crowd_pinn.forecast.simulate import EXITS, Window, forecast_boundaries, simulate_windows
from crowd_pinn.forecast.workers import Workers

__all__ = ["EXITS", "FIELD_NAMES", "PLAUSIBLE", "Calibration", "GridFields", "Interval", "LsqResult", "ModelSpec", "Window",
           "Workers", "bootstrap", "calibrate", "convergence_phrase", "error_over_time", "forecast_boundaries", "rmse",
           "shooting_windows", "simulate_windows", "solve_bounded"]
