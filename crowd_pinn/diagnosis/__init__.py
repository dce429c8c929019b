"""The closed loop, as library x state x selector: the candidate library is the effects registry
(model/effects.py); the state is the fitted PINN's or the solver's (attribution.State); the
selector (selection.py, ``diagnosis.selector``) picks effects against the noise floor of a
null-effect twin (diagnosis/twin.py). pipeline.py runs the loop, fits.py its fits; plots.py draws it."""
from crowd_pinn.diagnosis.attribution import (COMPONENTS, State, chi2, effect_init, energy, evaluate_state,
                                              fit_parameters, magnitude, rank, region, residual, rms, score,
                                              state_from_solution, with_effects)
from crowd_pinn.diagnosis.selection import SELECTORS, ForwardStepwise, ScoreTest, Selector, score_tests
from crowd_pinn.diagnosis.twin import MAX_CELLS, MAX_SNAPSHOTS, scatter_noise, twin_dataset, twin_datasets
from crowd_pinn.diagnosis.plots import ranking, residual_maps, trajectories
from crowd_pinn.diagnosis.fits import ChildFits, ThreadSplit, fit_key, split_threads
from crowd_pinn.diagnosis.pipeline import Fitted, Prepared, diagnose, eval_points, prepare, problem_train

__all__ = ["COMPONENTS", "ChildFits", "Fitted", "ForwardStepwise", "MAX_CELLS", "MAX_SNAPSHOTS", "Prepared",
           "SELECTORS", "ScoreTest", "Selector", "State", "ThreadSplit", "chi2", "diagnose", "effect_init", "energy", "eval_points", "evaluate_state",
           "fit_key", "fit_parameters", "magnitude", "prepare", "problem_train", "rank", "ranking", "region", "residual",
           "residual_maps", "rms", "score", "score_tests", "scatter_noise", "split_threads", "state_from_solution", "trajectories", "twin_dataset", "twin_datasets",
           "with_effects"]
