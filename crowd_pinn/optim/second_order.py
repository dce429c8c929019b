"""Second-order optimizers for L = sum_k w_k/N_k ||r_k||^2, all on the Gauss–Newton Gramian
G = sum_k w_k/N_k J_k^T J_k (see :mod:`crowd_pinn.curvature`), with g = grad L / 2:

natgrad: energy natural gradient (Müller & Zeinhofer 2023): d = -(G_S + lam I)^-1 g, a step size
         from a backtracking (Armijo) line search, lam on a decaying schedule.
lm:      Levenberg–Marquardt: the same linear system, lam adapted by the gain ratio of the actual
         to the predicted decrease (Nielsen's rule), steps accepted only when the loss decreases.
kfac:    d = -(K + lam)^-1 g with K block-diagonal: per linear layer the K-FAC Kronecker sum of the
         value and derivative groups, exactly inverted; the physical parameters' exact block.
ekfac:   K-FAC's eigenbasis with the exact second moments of the per-row Jacobians on the diagonal.

G_S is the Gramian of a random subsample of ``rows`` residual rows (split evenly over the terms,
each row weighted w_k/m_k so that G_S is an unbiased estimate of G), fresh every step; the gradient
is always the full one, so fixed points are the true stationary points. The system is solved in
the kernel (Woodbury) form (G_S + lam I)^-1 g = (g - B^T (B B^T + lam I)^-1 B g) / lam with
B = diag(sqrt(w_k/m_k)) J_S, one m x m eigendecomposition per step: O(m^2 P) for P weights, versus
O(N P^2) for the full Gramian of all N rows. ``rows: 0`` takes every row (exact; small problems).

With lam -> infinity every method tends to the scaled gradient step -g / lam.
"""
from __future__ import annotations

import math

import torch

from crowd_pinn.optim.curvature import (KroneckerSumInverse, check_network, ekfac_diagonal, evaluate, jacobian_rows, kfac_factors,
                        param_block, param_columns)
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.optim.base import OPTIMIZERS, BaseOptimizer, as_floats
from crowd_pinn.pinn.networks import supports_jet
from crowd_pinn.pinn.losses import weighted_loss


class _SecondOrder(BaseOptimizer):
    resample_ok = False  # the line search and the curvature estimates need one fixed loss

    def __init__(self, params, weights, iterations, physical_params=(), problem=None, damping=1e-3,
                 damping_min=1e-12, seed=0, armijo=1e-4, max_backtracks=12):
        if problem is None:
            raise ConfigError("this optimizer needs the PINN problem (build it with build_optimizer)")
        check_network(problem.net)
        if problem.model.needs("lap_v") and not supports_jet(problem.net, laplacian=True):
            raise ConfigError("a declared effect needs lap v (viscosity), and this network's jet has no Laplacian "
                              "stream for the curvature optimizers; use model=mlp, fourier or resmlp, or optimizer=adam")
        if not float(damping) > 0:
            raise ConfigError(f"optimizer.damping must be positive, got {damping}")
        self.problem, self.weights = problem, weights
        self.net_params, self.phys = list(params), list(physical_params)
        self.params = self.net_params + self.phys
        self.damping, self.damping_min = float(damping), float(damping_min)
        self.armijo, self.max_backtracks = float(armijo), int(max_backtracks)
        self.gen = torch.Generator().manual_seed(int(seed))
        self.t = 0
        self.eta = 0.5  # the last accepted line-search step
        self.linears = None

    # ------------------------------------------------------------------ helpers
    def evaluate(self, closure):
        ev = evaluate(self.problem.net, closure, self.weights)
        self.linears = ev.linears
        return ev

    def _grad(self, ev) -> torch.Tensor:
        gs = torch.autograd.grad(ev.loss, self.params, retain_graph=True, allow_unused=True)
        return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for p, g in zip(self.params, gs)]) / 2

    def _add(self, d: torch.Tensor, scale: float = 1.0):
        with torch.no_grad():
            s = 0
            for p in self.params:
                p.add_(d[s:s + p.numel()].view_as(p), alpha=scale)
                s += p.numel()

    def _snapshot(self):
        return [p.detach().clone() for p in self.params]

    def _restore(self, saved):
        """Back to the saved point exactly (adding and subtracting a step would leave round-off)."""
        with torch.no_grad():
            for p, v in zip(self.params, saved):
                p.copy_(v)

    def _loss(self, closure):
        with torch.no_grad():
            loss, terms = weighted_loss(closure(), self.weights)
        return float(loss), as_floats(terms)

    def _line_search(self, closure, d, g, L0):
        """Backtracking (halving) until L(theta + eta d) <= L0 + c eta grad L . d, from twice the
        last accepted step (at most 1)."""
        slope = 2 * float(g @ d)
        if not slope < 0:
            return None
        eta = min(1.0, 2 * self.eta)  # start just above the last accepted step: fewer evaluations
        start = self._snapshot()
        for _ in range(self.max_backtracks + 1):
            self._add(d, eta)
            L, terms = self._loss(closure)
            if math.isfinite(L) and L <= L0 + self.armijo * eta * slope:
                self.eta = eta
                return L, terms
            self._restore(start)
            eta /= 2
        return None

    def step(self, closure):
        """A line-searched step along ``direction``, then the damping schedule (natgrad, kfac, ekfac)."""
        ev = self.evaluate(closure)
        d, g = self.direction(ev)
        out = self._damped_step(closure, ev, d, g)
        self.damping = max(self.damping * self.decay, self.damping_min)
        self.t += 1
        return out

    def _damped_step(self, closure, ev, d, g):
        out = self._line_search(closure, d, g, float(ev.loss.detach()))
        if out is None:  # no decrease along d: stay, and damp harder next time
            self.damping *= 10
            return float(ev.loss.detach()), as_floats(ev.terms)
        return out

    def state_dict(self):
        return {"damping": self.damping, "t": self.t, "eta": self.eta, "gen": self.gen.get_state()}

    def load_state_dict(self, s):
        self.damping, self.t, self.eta = s["damping"], s["t"], s["eta"]
        self.gen.set_state(s["gen"])


def to_device(obj, device):
    """Tensors in nested dicts, lists and tuples moved to ``device``; everything else as it is."""
    if isinstance(obj, torch.Tensor):
        return obj.to(device)
    if isinstance(obj, dict):
        return {k: to_device(v, device) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_device(v, device) for v in obj)
    return obj


def sample_rows(ev, rows: int, gen):
    """{(block, component): point indices} and the weight of each selected row (block order)."""
    per_term = {}
    for bi, (term, R, _, _) in enumerate(ev.blocks):
        per_term.setdefault(term, []).append(bi)
    total = sum(R.numel() for _, R, _, _ in ev.blocks)
    select, weight = {}, {}
    m_each = None if rows <= 0 or rows >= total else max(rows // len(per_term), 1)
    for term, bis in per_term.items():
        sizes = [ev.blocks[b][1].numel() for b in bis]
        N = sum(sizes)
        m = N if m_each is None else min(m_each, N)
        flat = torch.arange(N) if m == N else torch.randperm(N, generator=gen)[:m]
        weight[term] = ev.scale[term] * N / m  # = w_k / m_k
        start = 0
        for b, n in zip(bis, sizes):
            C = ev.blocks[b][1].shape[1]
            mine = flat[(flat >= start) & (flat < start + n)] - start
            for c in range(C):
                idx = mine[mine % C == c] // C
                if len(idx):
                    select[(b, c)] = torch.sort(idx).values
            start += n
    return select, weight


def restricted_evaluation(problem, ev, select: dict, weights: dict):
    """The selected rows evaluated on their own points only: (the evaluation of the points that
    hold a selected row, ``select`` re-indexed to it). A residual row depends on its own point
    alone (PinnProblem.residual_blocks), so these rows equal the whole evaluation's, and their
    Jacobian costs m rows of backward passes, not N (the sketch's point: m << N). Where every row
    is selected, ``ev`` itself and ``select``."""
    if sum(len(idx) for idx in select.values()) == sum(R.numel() for _, R, _, _ in ev.blocks):
        return ev, select
    keep = {}
    for (b, _), idx in select.items():
        keep[b] = idx if b not in keep else torch.cat([keep[b], idx])
    keep = {b: torch.unique(idx) for b, idx in keep.items()}  # sorted
    sub = evaluate(problem.net, lambda: problem.residuals(keep), weights)
    if [t for t, _, _, _ in sub.blocks] != [t for t, _, _, _ in ev.blocks]:
        raise RuntimeError("a restricted evaluation must give the blocks of the whole one, in its order")
    return sub, {(b, c): torch.searchsorted(keep[b], idx) for (b, c), idx in select.items()}


def sketched_gramian_factor(ev, problem, phys, rows: int, gen):
    """B = diag(sqrt(w_k / m_k)) [J_net J_phys] on a subsample of rows, so that B^T B estimates G.
    The rows' Jacobian is taken on an evaluation of their own points only (restricted_evaluation);
    ``rows: 0`` (every row) uses ``ev`` itself."""
    select, weight = sample_rows(ev, rows, gen)
    ev, select = restricted_evaluation(problem, ev, select, problem.weights)
    B, index = jacobian_rows(ev, problem.net, ev.linears, select, spare=len(phys))
    if phys:
        B[:, B.shape[1] - len(phys):] = param_columns(ev, phys)[index]
    term_of_row = torch.cat([torch.full((R.numel(),), i) for i, (_, R, _, _) in enumerate(ev.blocks)])[index]
    w = torch.tensor([weight[ev.blocks[int(b)][0]] for b in term_of_row], dtype=B.dtype, device=B.device)
    return B.mul_(torch.sqrt(w)[:, None])


class KernelSolver:
    """Solves (B^T B + lam I) d = -g for many lam from one eigendecomposition of B B^T (or B^T B)."""

    def __init__(self, B, g):
        self.B, self.g = B, g
        self.wide = B.shape[0] < B.shape[1]
        K = B @ B.T if self.wide else B.T @ B
        self.e, self.Q = torch.linalg.eigh(K)
        self.e = self.e.clamp_min(0)
        self.Bg = B @ g

    def solve(self, lam):
        if self.wide:
            y = self.Q @ ((self.Q.T @ self.Bg) / (self.e + lam))
            return -(self.g - self.B.T @ y) / lam
        return -(self.Q @ ((self.Q.T @ self.g) / (self.e + lam)))


def damped_solve(B, g, lam: float) -> torch.Tensor:
    """d = -(B^T B + lam I)^-1 g for one lam, by a Cholesky factorization of the smaller of
    B B^T + lam I and B^T B + lam I (a small fraction of an eigendecomposition's cost); where round-off
    leaves that matrix short of positive definite, by KernelSolver's clamped eigendecomposition."""
    wide = B.shape[0] < B.shape[1]
    K = B @ B.T if wide else B.T @ B
    K.diagonal().add_(lam)
    L, info = torch.linalg.cholesky_ex(K)
    if int(info) != 0:
        return KernelSolver(B, g).solve(lam)
    if wide:
        y = torch.cholesky_solve((B @ g)[:, None], L)[:, 0]
        return -(g - B.T @ y) / lam
    return -torch.cholesky_solve(g[:, None], L)[:, 0]


def physical_column_scales(B: torch.Tensor, n_phys: int) -> torch.Tensor:
    """Column scales D for the damping lam D^2 (Marquardt's scaling, for the physical parameters
    only): 1 for every network weight, and for each of the last ``n_phys`` columns its norm over
    the root-mean-square norm of the network's columns. The network's damping stays lam I; a
    physical parameter's becomes lam times its own curvature in units of a typical weight's. Why:
    an effect of small magnitude trained as log(kappa) has a column kappa dr/dkappa that is small
    with kappa, so under lam I its step is damped far more than the weights' until lam has decayed
    below its own curvature, and the parameter lags the network for much of the fit. A column of
    zero keeps scale 1 (nothing to rescale: no curvature, lam I as before)."""
    net = B[:, :B.shape[1] - n_phys]
    typical = net.pow(2).sum(0).mean().sqrt()
    phys = B[:, B.shape[1] - n_phys:].norm(dim=0) / typical.clamp_min(torch.finfo(B.dtype).tiny)
    phys = torch.where(phys > 0, phys, torch.ones_like(phys))
    return torch.cat([torch.ones(net.shape[1], dtype=B.dtype, device=B.device), phys])


def bounded_physical_step(d: torch.Tensor, n_phys: int, max_log_step: float) -> torch.Tensor:
    """d shrunk as a whole (its direction kept, so it stays a descent direction) until no physical
    parameter's component, the last ``n_phys``, exceeds ``max_log_step``. The physical parameters
    are trained as logarithms, so the bound is a factor exp(max_log_step) per full step. Why: under
    Marquardt's scaling a parameter whose column is nearly zero (c early in a fit from scratch,
    where v_e barely depends on it) gets nearly no damping, and one step can carry it to where its
    column vanishes for good (c = inf: v_e = v_max, the loss finite), which the line search accepts."""
    largest = float(d[len(d) - n_phys:].abs().max()) if n_phys else 0.0
    return d * (max_log_step / largest) if largest > max_log_step else d


@OPTIMIZERS.register("natgrad")
class NaturalGradient(_SecondOrder):
    def __init__(self, params, weights, iterations, rows=1024, damping_decay=1.0, scale_physical=False,
                 max_log_step=0.5, **kw):
        super().__init__(params, weights, iterations, **kw)
        self.rows, self.decay = int(rows), float(damping_decay)
        self.scale_physical = bool(scale_physical)
        if not float(max_log_step) > 0:
            raise ConfigError(f"optimizer.max_log_step must be positive, got {max_log_step}")
        self.max_log_step = float(max_log_step)

    def direction(self, ev):
        """d = -(G_S + lam D^2)^-1 g: D = I, or with ``scale_physical`` Marquardt's scaling of the
        physical parameters' damping (physical_column_scales), solved as the plain system of the
        rescaled columns B D^-1 and gradient D^-1 g, then d = D^-1 d', bounded on the physical logs
        by ``max_log_step`` (bounded_physical_step)."""
        g = self._grad(ev).detach()
        B = sketched_gramian_factor(ev, self.problem, self.phys, self.rows, self.gen).detach()
        if not (self.scale_physical and self.phys):
            return damped_solve(B, g, self.damping), g
        scale = physical_column_scales(B, len(self.phys))
        d = damped_solve(B / scale, g / scale, self.damping) / scale
        return bounded_physical_step(d, len(self.phys), self.max_log_step), g



@OPTIMIZERS.register("lm")
class LevenbergMarquardt(_SecondOrder):
    def __init__(self, params, weights, iterations, rows=1024, damping_max=1e12, max_tries=12, **kw):
        super().__init__(params, weights, iterations, **kw)
        self.rows, self.damping_max, self.max_tries = int(rows), float(damping_max), int(max_tries)
        self.nu = 2.0

    def direction(self, ev):
        g = self._grad(ev)
        B = sketched_gramian_factor(ev, self.problem, self.phys, self.rows, self.gen)
        self._kernel = KernelSolver(B.detach(), g.detach())
        return self._kernel.solve(self.damping), g.detach()

    def step(self, closure):
        ev = self.evaluate(closure)
        L0 = float(ev.loss.detach())
        d, g = self.direction(ev)
        start = self._snapshot()
        for _ in range(self.max_tries):
            # predicted decrease of the Gauss–Newton model L + 2 g.d + |B d|^2
            pred = -(2 * float(g @ d) + float((self._kernel.B @ d).pow(2).sum()))
            self._add(d)
            L, terms = self._loss(closure)
            gain = (L0 - L) / pred if pred > 0 and math.isfinite(L) else -1.0
            if gain > 0:
                self.damping = max(self.damping * max(1 / 3, 1 - (2 * gain - 1) ** 3), self.damping_min)
                self.nu = 2.0
                self.t += 1
                return L, terms
            self._restore(start)
            self.damping = min(self.damping * self.nu, self.damping_max)
            self.nu *= 2
            d = self._kernel.solve(self.damping)
        self.t += 1
        return L0, as_floats(ev.terms)

    def state_dict(self):
        return {**super().state_dict(), "nu": self.nu}

    def load_state_dict(self, s):
        super().load_state_dict(s)
        self.nu = s["nu"]


class _Kronecker(_SecondOrder):
    """Shared by K-FAC and EK-FAC: factors with an exponential moving average, refreshed every
    ``update_every`` steps, the physical parameters' exact block, a decaying damping schedule."""

    def __init__(self, params, weights, iterations, ema=0.95, update_every=5, damping_decay=1.0, **kw):
        super().__init__(params, weights, iterations, **kw)
        self.ema, self.update_every, self.decay = float(ema), int(update_every), float(damping_decay)
        self.factors = None
        self.Gpp = None
        if not 0 <= self.ema < 1:
            raise ConfigError(f"optimizer.ema must lie in [0, 1), got {ema}")

    def state_dict(self):
        return {**super().state_dict(), "factors": self.factors, "Gpp": self.Gpp, "pre": self._pre_state()}

    def load_state_dict(self, s):
        super().load_state_dict(s)
        device = self.problem.device  # a checkpoint is read on the CPU; the factors live with the weights
        self.factors, self.Gpp = to_device(s["factors"], device), to_device(s["Gpp"], device)
        if s["pre"] is not None:
            self._load_pre(to_device(s["pre"], device))

    def _update_factors(self, ev):
        new = kfac_factors(ev, len(ev.linears))
        Gpp = param_block(ev, param_columns(ev, self.phys)) if self.phys else None
        if self.factors is None:
            self.factors, self.Gpp = new, Gpp
        else:
            b = self.ema
            for q, layers in new.items():
                for old, cur in zip(self.factors[q], layers):
                    old[0].mul_(b).add_(cur[0], alpha=1 - b)
                    old[1].mul_(b).add_(cur[1], alpha=1 - b)
            if Gpp is not None:
                self.Gpp = b * self.Gpp + (1 - b) * Gpp

    def _layer_grads(self, g):
        """Split g (net part) into per-layer (out, in+1) matrices [dW db]."""
        mats, s = [], 0
        for m in self.linears:
            nw, nb = m.weight.numel(), m.bias.numel()
            gw = g[s:s + nw].view_as(m.weight)
            gb = g[s + nw:s + nw + nb]
            mats.append(torch.cat([gw, gb[:, None]], dim=1))
            s += nw + nb
        return mats

    def direction(self, ev):
        g = self._grad(ev).detach()
        if self.t % self.update_every == 0 or self.factors is None:
            self._update_factors(ev)
            self._refresh(ev)
        n_net = sum(p.numel() for p in self.net_params)
        parts = [self._precondition(l, M).reshape(M.shape) for l, M in enumerate(self._layer_grads(g[:n_net]))]
        d = []
        for M in parts:
            d += [M[:, :-1].reshape(-1), M[:, -1]]
        if self.phys:
            P = self.Gpp + self.damping * torch.eye(len(self.Gpp), dtype=g.dtype, device=g.device)
            d.append(torch.linalg.solve(P, g[n_net:]))
        return -torch.cat(d), g



@OPTIMIZERS.register("kfac")
class KFAC(_Kronecker):
    def _refresh(self, ev):
        self.inverses = []
        for l in range(len(self.linears)):
            pairs = [tuple(self.factors[q][l]) for q in ("value", "derivative") if q in self.factors]
            self.inverses.append(KroneckerSumInverse(pairs, self.damping))

    def _precondition(self, l, M):
        return self.inverses[l](M)

    def _pre_state(self):
        return [dict(vars(inv)) for inv in self.inverses] if self.factors is not None else None

    def _load_pre(self, pre):
        self.inverses = []
        for d in pre:
            inv = KroneckerSumInverse.__new__(KroneckerSumInverse)
            inv.__dict__.update(d)
            self.inverses.append(inv)


@OPTIMIZERS.register("ekfac")
class EKFAC(_Kronecker):
    """``rows``: the residual rows (a fresh random subsample at each refresh, 0: all) whose
    projected second moments estimate the diagonal."""

    def __init__(self, params, weights, iterations, rows=4096, **kw):
        super().__init__(params, weights, iterations, **kw)
        self.rows = int(rows)

    def _refresh(self, ev):
        self.bases = []
        for l in range(len(self.linears)):
            qs = [q for q in ("value", "derivative") if q in self.factors]
            trs = torch.stack([torch.trace(self.factors[q][l][0]) for q in qs])
            w = trs / trs.sum().clamp_min(1e-300)
            G = sum(self.factors[q][l][0] for q in qs)
            A = sum(wi * self.factors[q][l][1] for wi, q in zip(w, qs))
            self.bases.append((torch.linalg.eigh(G)[1], torch.linalg.eigh(A)[1]))
        if self.rows > 0:
            select, weight = sample_rows(ev, self.rows, self.gen)
            sub, select = restricted_evaluation(self.problem, ev, select, self.problem.weights)
            self.diag = ekfac_diagonal(sub, self.bases, select, weight)
        else:
            self.diag = ekfac_diagonal(ev, self.bases)

    def _precondition(self, l, M):
        qg, qa = self.bases[l]
        return qg @ ((qg.T @ M @ qa) / (self.diag[l] + self.damping)) @ qa.T

    def _pre_state(self):
        return {"bases": [list(b) for b in self.bases], "diag": self.diag} if self.factors is not None else None

    def _load_pre(self, pre):
        self.bases, self.diag = [tuple(b) for b in pre["bases"]], pre["diag"]


__all__ = ["EKFAC", "KFAC", "KernelSolver", "LevenbergMarquardt", "NaturalGradient", "bounded_physical_step", "damped_solve",
           "physical_column_scales", "restricted_evaluation", "sample_rows", "sketched_gramian_factor"]
