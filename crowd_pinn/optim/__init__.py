"""Minimizing the PINN loss: one ``step(closure)`` interface and its registry, first-order and
quasi-Newton methods, curvature methods built on exact per-row Jacobians (optim/curvature.py), and the
loss weightings that adapt w_k during training."""
from crowd_pinn.optim.base import OPTIMIZERS, BaseOptimizer, as_floats, build_optimizer
from crowd_pinn.optim.first_order import LBFGS, Adam
from crowd_pinn.optim.second_order import NaturalGradient, LevenbergMarquardt, KFAC, EKFAC
from crowd_pinn.optim.weighting import WEIGHTINGS, Annealing, Fixed, NTK

# the curvature machinery (per-row Jacobians, Kronecker factors) is the second-order methods' own:
# import it from crowd_pinn.optim.curvature where a test or a benchmark needs it
__all__ = ["Adam", "Annealing", "BaseOptimizer", "EKFAC", "Fixed", "KFAC", "LBFGS", "LevenbergMarquardt", "NTK",
           "NaturalGradient", "OPTIMIZERS", "WEIGHTINGS", "as_floats", "build_optimizer"]
