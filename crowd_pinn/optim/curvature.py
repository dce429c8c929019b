"""Curvature of the PINN loss from per-point layer streams: exact Jacobian rows, the Gauss–Newton
Gramian, K-FAC factors that account for the weight sharing of the tangent streams, and the EK-FAC
diagonal. Used by the optimizers in :mod:`crowd_pinn.second_order`.

The loss is L = sum_k w_k/N_k ||r_k||^2 (N_k rows in term k), so its Gauss–Newton matrix is 2 G with

    G = sum_k w_k/N_k J_k^T J_k,      grad L = 2 sum_k w_k/N_k J_k^T r_k.

Every residual row depends on one point only. At that point a linear layer z = W a + b is used by
S streams: the value (a, z) and, for the PDE and boundary terms, the three input tangents
(a_j, z_j = W a_j) of the forward-mode jet, and for a model that reads lap v the Laplacian stream
(a_L, z_L = W a_L) of the forward Laplacian (networks.act_jet: Taylor mode to second order). With a_bar = (a, 1) for the value and (a_j, 0) for a
tangent, the row's Jacobian block of the layer, as an (out, in+1) matrix [dW db], is

    dr/d[W b] = sum_s g_s a_bar_s^T,      g_s = dr/dz_s.

g_s comes from one backward pass of sum_points R[:, c] per residual component c: rows at different
points do not interact, but the components at one point do, so they are never lumped together.

K-FAC, 'expand' approximation (Dangel, Müller & Zeinhofer, NeurIPS 2024), per group q of terms:

    G_layer ~ sum_q  Gq (x) Aq,   Aq = mean over the group's points and streams of a_bar a_bar^T,
                                  Gq = sum_{k in q} w_k/N_k sum over rows and streams of g g^T,

in the row-major vec of the (out, in+1) matrix. It is exact for one point with one stream that
reaches the residual (streams whose gradient vanishes are left out). The groups are 'value' (data, ic: output-only terms,
ordinary K-FAC) and 'derivative' (pde, bc). The physical parameters are not in a linear layer:
their block is exact, from the Jacobian columns d r / d log(theta).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.pinn.networks import supports_jet
from crowd_pinn.pinn.losses import weighted_loss

__all__ = ["GROUPS", "Evaluation", "KroneckerSumInverse", "Record", "Tape", "check_network", "ekfac_diagonal", "evaluate", "input_streams", "jacobian_rows", "kfac_factors", "layer_slices", "output_grads", "param_block", "param_columns", "per_point", "record_streams", "row_scales"]

GROUPS = {"data": "value", "ic": "value", "pde": "derivative", "bc": "derivative"}


@dataclass
class Record:
    """One use of a linear layer in one network evaluation: value stream, and tangents if any."""
    layer: nn.Linear
    a: torch.Tensor                    # (N, in)
    z: torch.Tensor                    # (N, out)
    at: torch.Tensor | None = None     # (N, 3, in)
    zt: torch.Tensor | None = None     # (N, 3, out)
    al: torch.Tensor | None = None     # (N, in): the Laplacian stream (effects that read lap v)
    zl: torch.Tensor | None = None     # (N, out)


def check_network(net: nn.Module, who: str = "the curvature optimizers (natgrad, lm, kfac, ekfac)"):
    """Refuse, in one sentence, a network with trainable parameters outside its linear layers (the
    RBF network's centres and widths): the per-point Jacobian rows, K-FAC factors and Gramians
    here are built from the linear layers' input and output streams, so such parameters would get
    no curvature at all (natgrad, lm: a zero Jacobian and a step of -g / lambda) or misaligned
    blocks (kfac, ekfac)."""
    if not supports_jet(net):
        raise ConfigError(f"{who} need a network with forward-mode jets "
                          "(model.activation one of tanh, sin, silu, softplus)")
    in_linear = {id(p) for m in net.modules() if isinstance(m, nn.Linear) for p in m.parameters()}
    other = [name for name, p in net.named_parameters() if p.requires_grad and id(p) not in in_linear]
    if other:
        raise ConfigError(f"{who} build their curvature from linear layers only, and this network also trains "
                          f"{', '.join(other)}; use optimizer=adam, lbfgs or adam_lbfgs with it, or model=mlp, "
                          "fourier or resmlp")


class Tape:
    """Context that records every linear layer of ``net``: the value stream through a forward
    hook, the tangent streams through :func:`networks.linear_jet` (each recorded layer carries
    ``tangent_hook`` while the tape is open; no global state)."""

    def __init__(self, net: nn.Module):
        check_network(net)
        self.linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
        self.records: list[Record] = []

    def __enter__(self):
        self._handles = [m.register_forward_hook(self._value) for m in self.linears]
        for m in self.linears:
            m.tangent_hook = self._tangent
        return self

    def __exit__(self, *exc):
        for h in self._handles:
            h.remove()
        for m in self.linears:
            del m.tangent_hook

    def _value(self, layer, inputs, output):
        self.records.append(Record(layer, inputs[0], output))

    def _tangent(self, layer, T, Tz, L=None, Lz=None):
        rec = self.records[-1]
        assert rec.layer is layer, "tangent step without its value step"
        rec.at, rec.zt, rec.al, rec.zl = T, Tz, L, Lz

    def calls(self) -> list[list[Record]]:
        """The records split into network evaluations, each using every linear layer once, in order."""
        L = len(self.linears)
        calls = [self.records[i:i + L] for i in range(0, len(self.records), L)]
        for c in calls:
            if len(c) != L or any(r.layer is not m for r, m in zip(c, self.linears)):
                raise RuntimeError("the network does not use each linear layer once per evaluation")
        return calls


@dataclass
class Evaluation:
    """The residuals, the loss and the recorded streams of one forward pass."""
    blocks: list
    calls: list
    loss: torch.Tensor
    terms: dict
    scale: dict        # term -> w_k / N_k
    starts: list       # row offset of each block in the stacked residual vector
    linears: list      # the network's linear layers, in evaluation order


def evaluate(net: nn.Module, closure, weights: dict) -> Evaluation:
    """Call the residual closure with the tape on; the closure's result carries ``.blocks``."""
    with Tape(net) as tape:
        res = closure()
    loss, terms = weighted_loss(res, weights)
    scale = {k: weights[k] / max(v.numel(), 1) for k, v in res.items()}
    starts, s = [], 0
    for _, R, _, _ in res.blocks:
        starts.append(s)
        s += R.numel()
    return Evaluation(res.blocks, tape.calls(), loss, terms, scale, starts, tape.linears)


def input_streams(rec: Record, off: int, n: int) -> torch.Tensor:
    """(n, S, in+1): a_bar of the value stream and of each tangent stream at points off..off+n."""
    a = rec.a[off:off + n]
    rows = [torch.cat([a, torch.ones_like(a[:, :1])], dim=1).unsqueeze(1)]
    if rec.at is not None:
        at = rec.at[off:off + n]
        rows.append(torch.cat([at, torch.zeros_like(at[..., :1])], dim=2))
    if rec.al is not None:  # the Laplacian stream z_L = W a_L: no bias, like a tangent
        al = rec.al[off:off + n]
        rows.append(torch.cat([al, torch.zeros_like(al[:, :1])], dim=1).unsqueeze(1))
    return torch.cat(rows, dim=1).detach()


def record_streams(rec: Record) -> list[tuple[torch.Tensor, bool]]:
    """The layer outputs of ``rec``'s streams in input_streams' order: (z, one stream?) of the
    value, the tangents (three streams) and the Laplacian stream, where recorded."""
    out = [(rec.z, True)]
    if rec.zt is not None:
        out.append((rec.zt, False))
    if rec.zl is not None:
        out.append((rec.zl, True))
    return out


def output_grads(R: torch.Tensor, c: int, recs: list[Record], off: int) -> list[torch.Tensor]:
    """Per layer (n, S, out): d R[i, c] / d z_s at each point i of the block, for every stream s."""
    n = len(R)
    streams = [record_streams(rec) for rec in recs]
    outs = [z for layer in streams for z, _ in layer]
    gs = iter(torch.autograd.grad(R[:, c].sum(), outs, retain_graph=True, allow_unused=True))
    res = []
    for layer in streams:
        parts = []
        for z, single in layer:
            g = next(gs)
            g = (torch.zeros_like(z) if g is None else g)[off:off + n]
            parts.append(g.unsqueeze(1) if single else g)
        res.append(torch.cat(parts, dim=1))
    return res


def per_point(ev: Evaluation):
    """Yield (block index, term, component, [A_s per layer], [G_s per layer]) over all blocks."""
    for bi, (term, R, call, off) in enumerate(ev.blocks):
        recs = ev.calls[call]
        A = [input_streams(r, off, len(R)) for r in recs]
        for c in range(R.shape[1]):
            yield bi, term, c, A, output_grads(R, c, recs, off)


# ------------------------------------------------------------------------------ exact pieces
def param_columns(ev: Evaluation, raw: list[torch.Tensor]) -> torch.Tensor:
    """(M, p) exact Jacobian columns d r / d log(theta) of all M residual rows (block order), by
    the double-backward trick: u -> grad_theta(u . r) is linear in u, its gradient in u is J^T e."""
    r = torch.cat([R.reshape(-1) for _, R, _, _ in ev.blocks])
    u = torch.zeros_like(r, requires_grad=True)
    gs = torch.autograd.grad(r, raw, grad_outputs=u, create_graph=True, allow_unused=True)
    cols = []
    for g in gs:
        if g is None or not g.requires_grad:
            cols.append(torch.zeros_like(r))
        else:
            cols.append(torch.autograd.grad(g, u, retain_graph=True)[0])
    return torch.stack(cols, dim=1).detach()


def param_block(ev: Evaluation, cols: torch.Tensor) -> torch.Tensor:
    """The exact (p, p) Gramian block of the physical parameters: sum_k w_k/N_k J_kp^T J_kp."""
    w = row_scales(ev)
    return (cols * w[:, None]).T @ cols


def row_scales(ev: Evaluation) -> torch.Tensor:
    """w_k / N_k for every residual row, in block order."""
    return torch.cat([torch.full((R.numel(),), ev.scale[t], dtype=R.dtype, device=R.device) for t, R, _, _ in ev.blocks])


def layer_slices(net: nn.Module, linears: list[nn.Linear]):
    """For each linear layer, the slices of its weight and bias in the flat net-parameter vector."""
    where, s = {}, 0
    for p in net.parameters():
        where[id(p)] = slice(s, s + p.numel())
        s += p.numel()
    return [(where[id(m.weight)], where[id(m.bias)]) for m in linears], s


def jacobian_rows(ev: Evaluation, net: nn.Module, linears, select: dict | None = None, spare: int = 0):
    """Exact Jacobian rows d r / d theta_net, (M_sel, P_net + spare), and their indices in block order.

    ``select`` maps (block, component) to point indices to keep (None: every row). ``spare`` zero
    columns follow the network's, for the caller to fill (the physical parameters' columns): one
    allocation of the whole matrix, written in place (a sketch's rows are tens of MB, and a copy
    of them costs as much as computing them)."""
    slices, P = layer_slices(net, linears)
    chosen = [(bi, c, torch.arange(len(R)) if select is None else select.get((bi, c)))  # indices stay on the CPU
              for bi, (_, R, _, _) in enumerate(ev.blocks) for c in range(R.shape[1])]
    M = sum(len(idx) for _, _, idx in chosen if idx is not None)
    R0 = ev.blocks[0][1]
    J = torch.zeros(M, P + spare, dtype=R0.dtype, device=R0.device)
    index, at = [], 0
    for (bi, term, c, A, G), (_, _, idx) in zip(per_point(ev), chosen):
        R = ev.blocks[bi][1]
        if idx is None or len(idx) == 0:
            continue
        rows = J[at:at + len(idx)]
        for (sw, sb), a, g in zip(slices, A, G):
            blk = torch.einsum("nso,nsi->noi", g[idx], a[idx])
            rows[:, sw] = blk[:, :, :-1].reshape(len(idx), -1)
            rows[:, sb] = blk[:, :, -1]
        index.append(ev.starts[bi] + idx * R.shape[1] + c)
        at += len(idx)
    return J, torch.cat(index) if index else torch.zeros(0, dtype=torch.long)


# ------------------------------------------------------------------------------ K-FAC / EK-FAC
def kfac_factors(ev: Evaluation, n_layers: int) -> dict[str, list[list[torch.Tensor]]]:
    """{group: [[Gq, Aq] per layer]} in the expand approximation (module docstring). A stream whose
    output gradient vanishes for every row of a block (the value stream of a linear layer in a
    derivative residual, the tangents in a wall condition on v_n) does not reach that block's
    residual and is left out of its Aq."""
    acc, count = {}, {}
    for bi, (term, R, call, off) in enumerate(ev.blocks):
        if ev.scale[term] == 0:  # a term weighted out of the loss has no curvature
            continue
        q = GROUPS[term]
        recs = ev.calls[call]
        A = [input_streams(r, off, len(R)) for r in recs]
        if q not in acc:
            acc[q] = [[torch.zeros(r.z.shape[1], r.z.shape[1], dtype=R.dtype, device=R.device),
                       torch.zeros(a.shape[-1], a.shape[-1], dtype=R.dtype, device=R.device)] for r, a in zip(recs, A)]
            count[q] = [0] * n_layers
        active = [torch.zeros(a.shape[1], dtype=torch.bool, device=a.device) for a in A]
        for c in range(R.shape[1]):
            for l, g in enumerate(output_grads(R, c, recs, off)):
                acc[q][l][0] += ev.scale[term] * torch.einsum("nso,nsp->op", g, g)
                active[l] |= g.abs().amax(dim=(0, 2)) > 0
        for l, a in enumerate(A):
            a = a[:, active[l]]
            acc[q][l][1] += torch.einsum("nsi,nsj->ij", a, a)
            count[q][l] += a.shape[0] * a.shape[1]
    for q in acc:
        for l in range(n_layers):
            acc[q][l][1] /= max(count[q][l], 1)
    return acc


def ekfac_diagonal(ev: Evaluation, bases: list[tuple[torch.Tensor, torch.Tensor]], select: dict | None = None,
                   weight: dict | None = None, chunk: int = 2048):
    """Per layer (out, in+1): sum over rows of w_k/N_k (QG^T J_row QA)^2, the exact second moments
    of the per-row Jacobians (so of the Gramian's diagonal) in the K-FAC eigenbasis (George et al. 2018).
    With ``select`` {(block, component): point indices} and ``weight`` {term: w_k/m_k}, the unbiased
    estimate from that row subsample."""
    S = [torch.zeros(qg.shape[0], qa.shape[0], dtype=qg.dtype, device=qg.device) for qg, qa in bases]
    for bi, term, c, A, G in per_point(ev):
        idx = None if select is None else select.get((bi, c))
        if select is not None and (idx is None or len(idx) == 0):
            continue
        w = ev.scale[term] if weight is None else weight[term]
        for l, ((qg, qa), a, g) in enumerate(zip(bases, A, G)):
            if idx is not None:
                a, g = a[idx], g[idx]
            for s in range(0, len(a), chunk):
                proj = torch.einsum("nso,nsi->noi", g[s:s + chunk] @ qg, a[s:s + chunk] @ qa)
                S[l] += w * proj.pow(2).sum(0)
    return S


def _gen_eigh(M: torch.Tensor, B: torch.Tensor):
    """V, lam with V^T B V = I and V^T M V = diag(lam) (M symmetric, B positive definite)."""
    L = torch.linalg.cholesky(B)
    Li = torch.linalg.solve_triangular(L, torch.eye(len(B), dtype=B.dtype, device=B.device), upper=False)
    lam, W = torch.linalg.eigh(Li @ M @ Li.T)
    return Li.T @ W, lam


class KroneckerSumInverse:
    """Applies (sum_q (Gq + dG I) (x) (Aq + dA I))^-1 to an (out, in+1) matrix, exactly, for one or
    two terms q (two via generalized eigendecompositions of both factors). The damping is split
    between the factors by the pi rule of Martens & Grosse (2015), sqrt(damping / n_terms) in all."""

    def __init__(self, pairs: list[tuple[torch.Tensor, torch.Tensor]], damping: float):
        if not 1 <= len(pairs) <= 2:
            raise ValueError("K-FAC inverts a sum of one or two Kronecker products")
        dpairs = []
        for G, A in pairs:
            pi = torch.sqrt((torch.trace(A) / len(A)).clamp_min(1e-30) / (torch.trace(G) / len(G)).clamp_min(1e-30))
            d = (damping / len(pairs)) ** 0.5
            dpairs.append((G + d / pi * torch.eye(len(G), dtype=G.dtype, device=G.device), A + d * pi * torch.eye(len(A), dtype=A.dtype, device=A.device)))
        if len(dpairs) == 1:
            (G, A), = dpairs
            self.Gi, self.Ai = torch.linalg.inv(G), torch.linalg.inv(A)
            self.two = False
        else:
            (G1, A1), (G2, A2) = dpairs
            self.U, lg = _gen_eigh(G2, G1)
            self.V, la = _gen_eigh(A2, A1)
            self.denom = 1.0 + lg[:, None] * la[None, :]
            self.two = True

    def __call__(self, R: torch.Tensor) -> torch.Tensor:
        if not self.two:
            return self.Gi @ R @ self.Ai
        return self.U @ ((self.U.T @ R @ self.V) / self.denom) @ self.V.T
