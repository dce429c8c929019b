"""The PINN identification problem: network + unknown parameters + the per-term residual vectors.

    L = sum_k w_k / N_k ||r_k||^2,   k in {data, pde, ic, bc}
    r_data = m * (u(X_obs) - u_obs)                (m = 1 where a field is observed, observe.py)
    r_pde  = (f1, f2x, f2y) at the collocation points
    r_ic   = u(x, y, t0) - u0(x, y)
    r_bc   = boundary operator of each side (model/boundaries.py)

The unknown parameters are kept positive by theta = exp(s); s is trained.
``residuals()`` is the closure every optimizer consumes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.model import SIDES, CrowdModel, get_boundary, side_axis
from crowd_pinn.pinn.losses import TERMS, FixedWeights, Residuals, stack_blocks
from crowd_pinn.pinn.networks import is_taped, supports_jet

__all__ = ["PinnProblem", "Points", "jet", "laplacian_v", "pde_jet", "reverse_jet"]



def jet(net: nn.Module, X: torch.Tensor, mode: str = "auto"):
    """Values (N, 3) and input Jacobian (N, 3 outputs, 3 inputs), graph kept for training.

    mode "forward": the network's own forward-mode tangent pass (``forward_jet``): one pass for
    values and the three tangents, first-order graph. mode "reverse": nested reverse mode
    (autograd.grad with create_graph), for any network. "auto" picks forward where available.
    """
    if mode == "forward" or (mode == "auto" and supports_jet(net)):
        return net.forward_jet(X)
    return reverse_jet(net, X)


def laplacian_v(X: torch.Tensor, du: torch.Tensor) -> torch.Tensor:
    """(lap vx, lap vy) (N, 2) by differentiating the jet's first derivatives once more (reverse
    mode, graph kept); X must have required grad before the jet was taken."""
    out = []
    for i in (1, 2):
        lap = 0.0
        for j in (0, 1):
            g = torch.autograd.grad(du[:, i, j].sum(), X, create_graph=True)[0]
            lap = lap + g[:, j]
        out.append(lap)
    return torch.stack(out, dim=1)


def pde_jet(net: nn.Module, X: torch.Tensor, second: bool):
    """(u, du, lap) at X; lap is None unless ``second`` (an effect reads lap v). lap v comes from
    the network's forward Laplacian stream where it has one (one pass, and a first-order graph
    the curvature tape records), else from nested reverse mode."""
    if not second:
        u, du = jet(net, X)
        return u, du, None
    if supports_jet(net, laplacian=True):
        u, du, lap = net.forward_jet(X, laplacian=True)
        return u, du, lap[:, 1:]
    X = X.detach().requires_grad_(True)
    u, du = jet(net, X)
    return u, du, laplacian_v(X, du)


def reverse_jet(net, X):
    if not X.requires_grad:
        X = X.detach().requires_grad_(True)
    u = net(X)
    rows = [torch.autograd.grad(u[:, i].sum(), X, create_graph=True)[0] for i in range(3)]
    return u, torch.stack(rows, dim=1)


@dataclass
class Points:
    """The points of a problem's residual terms and what each is compared with."""

    X_obs: torch.Tensor
    u_obs: torch.Tensor
    obs_mask: torch.Tensor | None
    X_col: torch.Tensor
    X_bc: dict
    given_bc: dict
    X_ic: torch.Tensor
    u_ic: torch.Tensor


class PinnProblem(nn.Module):
    def __init__(self, net: nn.Module, model: CrowdModel, obs: np.ndarray, initial: np.ndarray,
                 sampler, domain: dict, boundaries: dict, weights: dict, param_init: dict,
                 obstacles=(), dtype=torch.float32, obs_mask=None, device="cpu", weighting=None,
                 observed_share: float = 1.0, series: dict | None = None):
        super().__init__()
        self.net, self.model, self.sampler = net, model, sampler
        self.boundaries, self.obstacles = dict(boundaries), list(obstacles)
        self.series = dict(series or {})  # {side: BoundarySeries} of the sides fed by measurements
        missing = [s for s in SIDES if get_boundary(self.boundaries[s]).needs_series and s not in self.series]
        if missing:
            raise ConfigError(f"boundary '{missing[0]}' is '{self.boundaries[missing[0]]}', which needs a measured "
                             "series for that side (series={side: BoundarySeries})")
        self.weights = {k: float(weights.get(k, 1.0)) for k in TERMS}
        # how the weights change during training (optim/weighting.py; the paper: fixed)
        self.weighting = weighting if weighting is not None else FixedWeights(self.weights)
        self.observed_share = float(observed_share)  # of the full data's field values (data/observe.py)
        self.lo = np.array([domain["x"][0], domain["y"][0], domain["t"][0]])
        self.hi = np.array([domain["x"][1], domain["y"][1], domain["t"][1]])
        self.dtype, self.device = dtype, torch.device(device)  # every tensor of the problem lives there
        self.raw = nn.ParameterDict({k: nn.Parameter(torch.tensor(math.log(float(param_init[k])), dtype=dtype,
                                                                  device=self.device))
                                     for k in model.parameter_names})
        t = lambda a: torch.as_tensor(a, dtype=dtype, device=self.device)
        self.register_buffer("X_obs", t(obs[:, [1, 2, 0]]))
        self.register_buffer("u_obs", t(obs[:, 3:6]))
        # 1 where a field is observed (data/observe.py); None: everything is
        full = obs_mask is None or bool(np.all(np.asarray(obs_mask) == 1))
        self.register_buffer("obs_mask", None if full else t(obs_mask))
        self.register_buffer("X_ic", t(initial[:, [1, 2, 0]]))
        self.register_buffer("u_ic", t(initial[:, 3:6]))
        self.resample()

    # ----------------------------------------------------------------- parameters
    def physical(self) -> dict[str, torch.Tensor]:
        return {k: torch.exp(v) for k, v in self.raw.items()}

    def values(self) -> dict[str, float]:
        return {k: float(torch.exp(v.detach())) for k, v in self.raw.items()}

    # ----------------------------------------------------------------- points
    def resample(self):
        t = lambda a: torch.as_tensor(a, dtype=self.dtype, device=self.device)
        first = not hasattr(self, "X_col")
        self.X_col = t(self.sampler.interior(self.lo, self.hi, self.obstacles,
                                             residual=None if first else self.residual_energy))
        self.X_bc = {s: t(self.sampler.boundary(self.lo, self.hi, s)) for s in SIDES}
        self.given_bc = {s: t(self.given_at(s, self.X_bc[s].double().cpu().numpy())) for s in self.series}

    def given_at(self, side: str, X: np.ndarray) -> np.ndarray:
        """The measured state of ``side`` at its boundary points X (x, y, t): (N, 3)."""
        along = X[:, 1] if side_axis(side) == 0 else X[:, 0]
        return self.series[side].at_points(X[:, 2], along)

    # ----------------------------------------------------------------- residuals
    def points(self, keep: dict | None = None) -> "Points":
        """The points behind the residual blocks; with ``keep`` {block index: point indices}, only
        those points of each block (a block not named keeps none). Block order: data, pde, one bc
        block per side in ``X_bc``'s order, ic (that of :meth:`residual_blocks`)."""
        sides = list(self.X_bc)
        if keep is None:
            return Points(self.X_obs, self.u_obs, self.obs_mask, self.X_col, dict(self.X_bc), dict(self.given_bc),
                          self.X_ic, self.u_ic)
        empty = torch.zeros(0, dtype=torch.long)
        at = lambda b: keep.get(b, empty)
        obs, col, ic = at(0), at(1), at(2 + len(sides))
        bc = {s: at(2 + i) for i, s in enumerate(sides)}
        return Points(self.X_obs[obs], self.u_obs[obs], None if self.obs_mask is None else self.obs_mask[obs],
                      self.X_col[col], {s: self.X_bc[s][bc[s]] for s in sides},
                      {s: g[bc[s]] for s, g in self.given_bc.items() if s in bc}, self.X_ic[ic], self.u_ic[ic])

    def residual_blocks(self, keep: dict | None = None) -> list[tuple[str, torch.Tensor, int, int]]:
        """The residuals as blocks (term, R, call, offset): R is (n, C) and row i of R depends only
        on point ``offset + i`` of the ``call``-th network evaluation (0: observations, 1: collocation
        and boundary points with their input derivatives, 2: initial points). Curvature methods use
        this per-point structure; everyone else uses :meth:`residuals`. ``keep`` evaluates only
        some points of each block (:meth:`points`): since a row depends on its own point alone, the
        rows are those of the whole evaluation, at a fraction of its cost (a Gramian sketch)."""
        p = self.physical()
        pts = self.points(keep)
        sides = list(pts.X_bc)
        n_col = len(pts.X_col)
        second = self.model.needs("lap_v")
        if not is_taped(self.net) and not second:
            return self.blocks_fast(p, pts, sides, n_col)
        r = self.net(pts.X_obs) - pts.u_obs
        blocks = [("data", r if pts.obs_mask is None else r * pts.obs_mask, 0, 0)]
        X = torch.cat([pts.X_col] + [pts.X_bc[s] for s in sides])
        u, du, lap = pde_jet(self.net, X, second)
        f = self.model.residuals(u[:n_col], du[:n_col], pts.X_col[:, 0], pts.X_col[:, 1], p,
                                 None if lap is None else lap[:n_col])
        blocks.append(("pde", torch.stack([f["f1"], f["f2x"], f["f2y"]], dim=1), 1, 0))
        start = n_col
        for s in sides:
            n = len(pts.X_bc[s])
            kind = get_boundary(self.boundaries[s])
            blocks.append(("bc", kind.residual(side_axis(s), u[start:start + n], du[start:start + n],
                                               pts.given_bc.get(s)), 1, start))
            start += n
        blocks.append(("ic", self.net(pts.X_ic) - pts.u_ic, 2, 0))
        return blocks

    def blocks_fast(self, p, pts: "Points", sides, n_col):
        """The same blocks with the least work (no curvature tape recording, first derivatives
        only): one values-only pass over observations, initial points and the sides whose residual
        reads values only (a wall: v_n), one tangent pass over collocation and the other sides.
        The block order, and so the residual vectors, are those of the general path (tested)."""
        kinds = {s: get_boundary(self.boundaries[s]) for s in sides}
        walls = [s for s in sides if not kinds[s].uses_derivatives]
        opens = [s for s in sides if kinds[s].uses_derivatives]
        n_obs, n_ic = len(pts.X_obs), len(pts.X_ic)
        uv = self.net(torch.cat([pts.X_obs, pts.X_ic] + [pts.X_bc[s] for s in walls]))
        u, du = jet(self.net, torch.cat([pts.X_col] + [pts.X_bc[s] for s in opens]))
        r = uv[:n_obs] - pts.u_obs
        blocks = [("data", r if pts.obs_mask is None else r * pts.obs_mask, 0, 0)]
        f = self.model.residuals(u[:n_col], du[:n_col], pts.X_col[:, 0], pts.X_col[:, 1], p, None)
        blocks.append(("pde", torch.stack([f["f1"], f["f2x"], f["f2y"]], dim=1), 1, 0))
        at = {False: n_obs + n_ic, True: n_col}  # next row of the values-only / the tangent pass
        for s in sides:
            n, kind = len(pts.X_bc[s]), kinds[s]
            i = at[kind.uses_derivatives]
            src_u, src_du = (u, du) if kind.uses_derivatives else (uv, None)
            blocks.append(("bc", kind.residual(side_axis(s), src_u[i:i + n],
                                               None if src_du is None else src_du[i:i + n], pts.given_bc.get(s)), 1, i))
            at[kind.uses_derivatives] += n
        blocks.append(("ic", uv[n_obs:n_obs + n_ic] - pts.u_ic, 2, 0))
        return blocks

    def residuals(self, keep: dict | None = None) -> "Residuals":
        """Per-term residual vectors {data, pde, ic, bc} (the closure every optimizer uses), with
        their per-point blocks attached as ``.blocks``; ``keep``: of some points only."""
        return stack_blocks(self.residual_blocks(keep))

    def forward(self) -> torch.Tensor:
        """All residual rows as one vector, in block order (for torch.func transforms in tests)."""
        return torch.cat([R.reshape(-1) for _, R, _, _ in self.residual_blocks()])

    def residual_energy(self, P: np.ndarray) -> np.ndarray:
        """f1^2 + f2x^2 + f2y^2 at points P (n, 3 = x, y, t) (for adaptive samplers)."""
        f = self.pde_at(torch.as_tensor(P, dtype=self.dtype, device=self.device))
        return sum(v.double().pow(2) for v in f.values()).cpu().numpy()

    def pde_components(self) -> dict[str, float]:
        """RMS of f1, f2x, f2y at the current collocation points (for logging)."""
        return {k: float(v.detach().pow(2).mean().sqrt()) for k, v in self.pde_at(self.X_col).items()}

    def pde_at(self, X: torch.Tensor, model=None, params=None) -> dict[str, torch.Tensor]:
        """f1, f2x, f2y of ``model`` (default: the declared one) with ``params`` (default: the
        current values) on the fitted state at the points X (N, 3 = x, y, t)."""
        model = model or self.model
        p = params if params is not None else {**self.physical()}
        u, du, lap = pde_jet(self.net, X, model.needs("lap_v"))
        f = model.residuals(u, du, X[:, 0], X[:, 1], p, lap)
        return {k: v.detach() for k, v in f.items()}

    def predict(self, txy: np.ndarray) -> np.ndarray:
        """u at points given as (t, x, y) rows."""
        with torch.no_grad():
            X = torch.as_tensor(np.asarray(txy)[:, [1, 2, 0]], dtype=self.dtype, device=self.device)
            return self.net(X).double().cpu().numpy()
