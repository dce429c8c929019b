"""Minimizing the PINN loss: one ``step(closure)`` interface and its registry, first-order and
quasi-Newton methods, curvature methods built on exact per-row Jacobians (optim/curvature.py), and the
loss weightings that adapt w_k during training."""
from crowd_pinn.optim.base import OPTIMIZERS, as_floats, build_optimizer
from crowd_pinn.optim.curvature import (GROUPS, Evaluation, KroneckerSumInverse, Record, Tape, check_network,
                                        ekfac_diagonal, evaluate, input_streams, jacobian_rows, kfac_factors,
                                        layer_slices, output_grads, param_block, param_columns, per_point,
                                        row_scales)
from crowd_pinn.optim.first_order import LBFGS, Adam
from crowd_pinn.optim.second_order import NaturalGradient, LevenbergMarquardt, KFAC, EKFAC
from crowd_pinn.optim.weighting import WEIGHTINGS, Annealing, Fixed, NTK

__all__ = ["Adam", "Annealing", "EKFAC", "Evaluation", "Fixed", "GROUPS", "KFAC", "KroneckerSumInverse",
           "LBFGS", "LevenbergMarquardt", "NTK", "NaturalGradient", "OPTIMIZERS", "Record", "Tape",
           "WEIGHTINGS", "as_floats", "build_optimizer", "check_network", "ekfac_diagonal", "evaluate",
           "input_streams", "jacobian_rows", "kfac_factors", "layer_slices", "output_grads", "param_block",
           "param_columns", "per_point", "row_scales"]
