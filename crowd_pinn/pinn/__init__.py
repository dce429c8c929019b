"""The PINN: networks (registry), collocation samplers (registry), the identification problem with
its per-term residual blocks, and the loss it defines."""
from crowd_pinn.pinn.losses import TERMS, FixedWeights, Residuals, stack_blocks, weighted_loss
from crowd_pinn.pinn.networks import (ACTIVATIONS, MLP, NETWORKS, FourierMLP, Normalize, RBFNet, ResMLP, SiLU,
                                      Sin, Softplus, Tanh, act_jet, is_taped, linear_jet, supports_jet)
from crowd_pinn.pinn.problem import PinnProblem, jet, laplacian_v, pde_jet, reverse_jet
from crowd_pinn.pinn.samplers import SAMPLERS, SIDE_INDEX, BoxSampler, RadSampler

__all__ = ["ACTIVATIONS", "BoxSampler", "FixedWeights", "FourierMLP", "MLP", "NETWORKS", "Normalize",
           "PinnProblem", "RBFNet", "RadSampler", "ResMLP", "Residuals", "SAMPLERS", "SIDE_INDEX", "SiLU",
           "Sin", "Softplus", "TERMS", "Tanh", "act_jet", "is_taped", "jet", "laplacian_v", "linear_jet",
           "pde_jet", "reverse_jet", "stack_blocks", "supports_jet", "weighted_loss"]
