"""Networks mapping (x, y, t) to (rho, vx, vy), from a name-keyed registry.

Every network normalizes its input to [-1, 1]^3 over the domain box first, so derivatives taken
with respect to the physical input are the physical derivatives.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry

__all__ = ["ACTIVATIONS", "MLP", "NETWORKS", "FourierMLP", "Normalize", "RBFNet", "ResMLP", "SiLU", "Sin", "Softplus", "Tanh", "act_jet", "is_taped", "linear_jet", "supports_jet"]

NETWORKS = Registry("model")
# elementwise activations; those with ``value_and_slope`` (s(a), s'(a) in closed form) take
# forward-mode jets and the curvature optimizers
ACTIVATIONS = Registry("activation")


@ACTIVATIONS.register("tanh")
class Tanh(nn.Module):
    def forward(self, a):
        return torch.tanh(a)

    def value_and_slope(self, a):
        h = torch.tanh(a)
        return h, 1 - h * h

    def value_slope_curvature(self, a):
        h = torch.tanh(a)
        slope = 1 - h * h
        return h, slope, -2 * h * slope


@ACTIVATIONS.register("sin")
class Sin(nn.Module):
    def forward(self, a):
        return torch.sin(a)

    def value_and_slope(self, a):
        return torch.sin(a), torch.cos(a)

    def value_slope_curvature(self, a):
        value = torch.sin(a)
        return value, torch.cos(a), -value


@ACTIVATIONS.register("silu")
class SiLU(nn.Module):
    def forward(self, a):
        return nn.functional.silu(a)

    def value_and_slope(self, a):
        s = torch.sigmoid(a)
        return a * s, s * (1 + a * (1 - s))

    def value_slope_curvature(self, a):
        s = torch.sigmoid(a)  # (a s)'' = s (1 - s) (2 + a (1 - 2 s))
        return a * s, s * (1 + a * (1 - s)), s * (1 - s) * (2 + a * (1 - 2 * s))


@ACTIVATIONS.register("softplus")
class Softplus(nn.Module):
    def forward(self, a):
        return nn.functional.softplus(a)

    def value_and_slope(self, a):
        return nn.functional.softplus(a), torch.sigmoid(a)

    def value_slope_curvature(self, a):
        s = torch.sigmoid(a)
        return nn.functional.softplus(a), s, s * (1 - s)


ACTIVATIONS.register("gelu")(nn.GELU)  # no closed-form jet: reverse-mode derivatives only


def linear_jet(layer: nn.Linear, h, T, L=None):
    """Values, tangents and (optionally) the Laplacian stream through y = W h + b:
    (W h + b, W T, W L). A layer being recorded by a curvature tape (optim/curvature.py) carries
    ``tangent_hook``, called with (layer, T, W T, L, W L)."""
    z, Tz = layer(h), T @ layer.weight.T
    Lz = None if L is None else L @ layer.weight.T
    hook = getattr(layer, "tangent_hook", None)
    if hook is not None:
        hook(layer, T, Tz, L, Lz)
    return z, Tz, Lz


def is_taped(net: nn.Module) -> bool:
    """True while a curvature tape records ``net``'s linear layers."""
    return any(getattr(m, "tangent_hook", None) is not None for m in net.modules() if isinstance(m, nn.Linear))


# the tangents whose second derivatives the Laplacian stream sums: d/dx and d/dy (not d/dt)
SPATIAL = slice(0, 2)


def act_jet(act: nn.Module, a, T, L=None):
    """Values, tangents and (optionally) the Laplacian stream through an elementwise activation:
    (s(a), s'(a) T, s''(a) sum_j T_j^2 + s'(a) L), j over the spatial tangents (the chain rule
    for d^2 s(a) / dx_j^2 = s'' (da/dx_j)^2 + s' d^2 a / dx_j^2, summed: forward Laplacian)."""
    if L is None:
        if not hasattr(act, "value_and_slope"):
            raise NotImplementedError
        value, slope = act.value_and_slope(a)
        return value, slope.unsqueeze(1) * T, None
    value, slope, curvature = act.value_slope_curvature(a)
    return value, slope.unsqueeze(1) * T, curvature * T[:, SPATIAL].pow(2).sum(1) + slope * L


def _activation(name: str) -> nn.Module:
    return ACTIVATIONS.get(name)()


def _check_size(depth, width):
    if int(depth) < 1 or int(width) < 1:
        raise ConfigError(f"model.depth and model.width must be positive integers, got {depth} and {width}")


class Normalize(nn.Module):
    """z = 2 (X - lo) / (hi - lo) - 1 for X = (x, y, t)."""

    def __init__(self, lo, hi):
        super().__init__()
        lo, hi = torch.as_tensor(lo, dtype=torch.get_default_dtype()), torch.as_tensor(hi, dtype=torch.get_default_dtype())
        self.register_buffer("scale", 2.0 / (hi - lo))
        self.register_buffer("shift", -1.0 - 2.0 * lo / (hi - lo))

    def forward(self, X):
        return X * self.scale + self.shift


def _init_linear(layer: nn.Linear):
    nn.init.xavier_normal_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def _body(n_in: int, depth, width, activation) -> nn.Sequential:
    """depth x (Linear, activation) of width units, then a Linear layer to the 3 outputs."""
    _check_size(depth, width)
    layers = []
    for _ in range(int(depth)):
        layers += [_init_linear(nn.Linear(n_in, int(width))), _activation(activation)]
        n_in = int(width)
    layers.append(_init_linear(nn.Linear(n_in, 3)))
    return nn.Sequential(*layers)


class MLP(nn.Module):
    """Fully connected: depth hidden layers of width units, then a linear layer to 3 outputs."""

    laplacian_jet = True  # forward_jet(X, laplacian=True) carries the Laplacian stream

    def __init__(self, lo, hi, depth=3, width=64, activation="tanh"):
        super().__init__()
        self.normalize = Normalize(lo, hi)
        self.body = _body(3, depth, width, activation)

    def forward(self, X):
        return self.body(self.normalize(X))

    def forward_jet(self, X, laplacian: bool = False):
        """u (N, 3) and du/dX (N, 3, 3) in one forward pass, propagating the three input tangents
        through each layer (forward mode); the graph for the parameter gradient is first order.
        With ``laplacian``, also (N, 3) d^2u/dx^2 + d^2u/dy^2 from a fourth stream (Taylor
        mode: the input normalization is linear, so that stream starts at zero)."""
        h = self.normalize(X)
        T = torch.diag_embed(self.normalize.scale.expand_as(X))  # (N, 3 tangents, 3)
        return _sequential_jet(self.body, h, T, torch.zeros_like(h) if laplacian else None)


def _sequential_jet(body, h, T, L=None):
    """(u, du) through a Sequential of linear layers and activations; (u, du, lap) when the
    Laplacian stream L is given."""
    for layer in body:
        step = linear_jet if isinstance(layer, nn.Linear) else act_jet
        h, T, L = step(layer, h, T, L)
    du = T.transpose(1, 2)  # du[:, i, j] = d u_i / d X_j
    return (h, du) if L is None else (h, du, L)


def supports_jet(net, laplacian: bool = False) -> bool:
    """True when every activation of ``net`` has a closed-form slope (forward-mode jets apply);
    with ``laplacian``, also a closed-form second derivative and a network whose jet carries
    the Laplacian stream (MLP, Fourier, ResMLP: the curvature optimizers' networks)."""
    if not hasattr(net, "forward_jet"):
        return False
    if laplacian and not getattr(net, "laplacian_jet", False):
        return False
    acts = [m for m in net.modules() if not isinstance(m, (nn.Linear, nn.Sequential, nn.ModuleList, Normalize))
            and m is not net]
    need = "value_slope_curvature" if laplacian else "value_and_slope"
    return all(hasattr(a, need) for a in acts)


class FourierMLP(nn.Module):
    """Random Fourier features [sin(2 pi B z), cos(2 pi B z)], B ~ N(0, sigma^2), then an MLP
    (Tancik et al. 2020): counters the spectral bias of plain MLPs towards low frequencies. z is
    normalized to [-1, 1], so sigma = 1 already puts about 1.6 periods of a typical feature across
    the domain along each axis; a smooth crowd field is fitted far better with sigma = 0.25."""

    def __init__(self, lo, hi, depth=3, width=64, activation="tanh", n_features=32, sigma=0.25, seed=0):
        super().__init__()
        self.normalize = Normalize(lo, hi)
        g = torch.Generator().manual_seed(int(seed))
        self.register_buffer("B", torch.randn(3, int(n_features), generator=g) * float(sigma))
        self.body = _body(2 * int(n_features), depth, width, activation)

    def forward(self, X):
        p = 2 * math.pi * self.normalize(X) @ self.B
        return self.body(torch.cat([torch.sin(p), torch.cos(p)], dim=-1))

    laplacian_jet = True

    def forward_jet(self, X, laplacian: bool = False):
        z = self.normalize(X)
        T = torch.diag_embed(self.normalize.scale.expand_as(X))
        p, Tp = 2 * math.pi * z @ self.B, 2 * math.pi * T @ self.B
        sp, cp = torch.sin(p), torch.cos(p)
        h = torch.cat([sp, cp], dim=-1)
        Th = torch.cat([cp.unsqueeze(1) * Tp, -sp.unsqueeze(1) * Tp], dim=-1)
        L = None
        if laplacian:  # p is linear in X: lap sin p = -sin p |grad p|^2, lap cos p = -cos p |grad p|^2
            square = Tp[:, SPATIAL].pow(2).sum(1)
            L = torch.cat([-sp * square, -cp * square], dim=-1)
        return _sequential_jet(self.body, h, Th, L)


class ResMLP(nn.Module):
    """Residual MLP: h_{k+1} = h_k + act(W_k h_k + b_k), after a lifting layer to width units."""

    def __init__(self, lo, hi, depth=3, width=64, activation="tanh"):
        super().__init__()
        _check_size(depth, width)
        self.normalize = Normalize(lo, hi)
        self.lift = _init_linear(nn.Linear(3, int(width)))
        self.blocks = nn.ModuleList(_init_linear(nn.Linear(int(width), int(width))) for _ in range(int(depth) - 1))
        self.act = _activation(activation)
        self.head = _init_linear(nn.Linear(int(width), 3))

    def forward(self, X):
        h = self.act(self.lift(self.normalize(X)))
        for blk in self.blocks:
            h = h + self.act(blk(h))
        return self.head(h)

    laplacian_jet = True

    def forward_jet(self, X, laplacian: bool = False):
        T = torch.diag_embed(self.normalize.scale.expand_as(X))
        h = self.normalize(X)
        h, T, L = act_jet(self.act, *linear_jet(self.lift, h, T, torch.zeros_like(h) if laplacian else None))
        for blk in self.blocks:
            a, Ta, La = act_jet(self.act, *linear_jet(blk, h, T, L))
            h, T, L = h + a, T + Ta, None if L is None else L + La
        u, Tu, Lu = linear_jet(self.head, h, T, L)
        return (u, Tu.transpose(1, 2)) if Lu is None else (u, Tu.transpose(1, 2), Lu)


class RBFNet(nn.Module):
    """A first layer of Gaussian radial basis units, then an MLP:
        phi_j(z) = exp(-|z - c_j|^2 / (2 s_j^2)),  z the input normalized to [-1, 1]^3,
    with trainable centres c_j and widths s_j (kept positive as exp(log s_j)). The centres start on
    a scrambled Sobol' set over the normalized domain (even cover of space and time), every width
    at the mean distance from a centre to its nearest neighbour (neighbouring units overlap).
    """

    def __init__(self, lo, hi, depth=2, width=64, activation="tanh", n_centres=128, seed=0):
        super().__init__()
        from scipy.stats import qmc

        self.normalize = Normalize(lo, hi)
        m = int(n_centres)
        if m < 2:
            raise ConfigError(f"model.n_centres must be at least 2, got {n_centres}")
        c = 2 * qmc.Sobol(3, scramble=True, seed=int(seed)).random(m) - 1
        d = ((c[:, None] - c[None]) ** 2).sum(-1) ** 0.5
        d[range(m), range(m)] = float("inf")
        s = float(d.min(1).mean())
        self.centres = nn.Parameter(torch.as_tensor(c, dtype=torch.get_default_dtype()))
        self.log_width = nn.Parameter(torch.full((m,), math.log(s), dtype=torch.get_default_dtype()))
        self.body = _body(m, depth, width, activation)

    def features(self, z):
        diff = z[:, None, :] - self.centres[None]  # (N, m, 3)
        s2 = torch.exp(2 * self.log_width)
        return torch.exp(-0.5 * (diff ** 2).sum(-1) / s2), diff, s2

    def forward(self, X):
        return self.body(self.features(self.normalize(X))[0])

    def forward_jet(self, X):
        z = self.normalize(X)
        T = torch.diag_embed(self.normalize.scale.expand_as(X))  # (N, 3 tangents, 3)
        phi, diff, s2 = self.features(z)
        # d phi_j / d z = -phi_j (z - c_j) / s_j^2  ->  tangent k: sum_i T[k, i] d phi_j / d z_i
        grad = -(phi / s2)[:, :, None] * diff  # (N, m, 3)
        Tphi = torch.einsum("nki,nmi->nkm", T, grad)
        return _sequential_jet(self.body, phi, Tphi)  # first order only (laplacian_jet is not set)


NETWORKS.register("mlp")(MLP)
NETWORKS.register("rbf")(RBFNet)
NETWORKS.register("fourier")(FourierMLP)
NETWORKS.register("resmlp")(ResMLP)
