"""Exactness of the curvature pieces against an explicit Jacobian (torch.func.jacrev), float64."""
import numpy as np
import pytest
import torch
from torch import nn
from torch.func import functional_call, jacrev

from crowd_pinn.optim.curvature import (KroneckerSumInverse, ekfac_diagonal, evaluate, jacobian_rows, kfac_factors,
                                  layer_slices, param_block, param_columns, row_scales)
from crowd_pinn.pinn.networks import MLP
from crowd_pinn.optim import OPTIMIZERS
from crowd_pinn.model import CrowdModel
from crowd_pinn.pinn import PinnProblem, weighted_loss
from crowd_pinn.pinn.samplers import BoxSampler
from crowd_pinn.optim.second_order import sample_rows, sketched_gramian_factor

DOM = {"x": [0.0, 2.0], "y": [0.0, 1.0], "t": [0.0, 1.0]}
SIDES = {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}


def tiny(n_obs=4, n_col=3, n_bc=2, n_ic=3, depth=2, width=5, weights=None, sides=SIDES, seed=0, effects=(), net=None):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    def rows(n, t=None):
        tt = rng.uniform(0, 1, n) if t is None else np.full(n, t)
        return np.column_stack([tt, rng.uniform(0, 2, n), rng.uniform(0, 1, n), rng.uniform(0.1, 0.7, n),
                                rng.normal(1, 0.2, n), rng.normal(0, 0.1, n)])

    net = (net or MLP([0, 0, 0], [2, 1, 1], depth, width)).double()
    init = {"alpha": 0.7, "c": 0.9, **({"mu": 0.05} if "viscosity" in effects else {})}
    return PinnProblem(net, CrowdModel(1.4, effects=list(effects)), rows(n_obs), rows(n_ic, 0.0),
                       BoxSampler("uniform", n_col, 0, n_bc, seed), DOM, sides,
                       weights or {k: 1.0 for k in ("data", "pde", "ic", "bc")}, init, dtype=torch.float64)


def exact_jacobian(problem):
    """(M, P) Jacobian of all residual rows, net weights first, then log-parameters."""
    names = [n for n, _ in problem.named_parameters()]
    net_names = [n for n in names if n.startswith("net.")] + [n for n in names if n.startswith("raw.")]
    params = {n: p.detach() for n, p in problem.named_parameters()}
    J = jacrev(lambda ps: functional_call(problem, ps, ()))(params)
    return torch.cat([J[n].reshape(J[n].shape[0], -1) for n in net_names], dim=1)


def layer_order(problem, linears, l):
    """Indices of layer l's [W b] entries in the (out, in+1) row-major order of the K-FAC factors."""
    slices, _ = layer_slices(problem.net, linears)
    sw, sb = slices[l]
    out, inp = linears[l].weight.shape
    return [sw.start + o * inp + i if i < inp else sb.start + o for o in range(out) for i in range(inp + 1)]


def viscous_nets():
    """Networks with the Laplacian stream, for a model that reads lap v (viscosity)."""
    from crowd_pinn.pinn.networks import FourierMLP, ResMLP

    return {"mlp": MLP([0, 0, 0], [2, 1, 1], 2, 5), "resmlp": ResMLP([0, 0, 0], [2, 1, 1], 3, 5),
            "fourier": FourierMLP([0, 0, 0], [2, 1, 1], 2, 5, n_features=3)}


@pytest.mark.parametrize("effects,net", [((), None)] + [(("viscosity",), n) for n in ("mlp", "resmlp", "fourier")])
def test_jacobian_rows_columns_and_gramian_match_jacrev(effects, net):
    """Exact rows and columns, for a first-order model and for one that reads lap v (the
    Laplacian stream of the forward Laplacian is a fourth stream of every layer)."""
    pb = tiny(effects=effects, net=None if net is None else viscous_nets()[net])
    J = exact_jacobian(pb)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    P = sum(p.numel() for p in pb.net.parameters())
    Jn, index = jacobian_rows(ev, pb.net, ev.linears)
    assert torch.equal(torch.sort(index).values, torch.arange(len(J)))
    assert torch.allclose(Jn, J[index, :P], atol=1e-12, rtol=0)
    cols = param_columns(ev, list(pb.raw.values()))
    assert torch.allclose(cols, J[:, P:], atol=1e-12, rtol=0)
    w = row_scales(ev)
    G = (J * w[:, None]).T @ J
    B = sketched_gramian_factor(ev, pb, list(pb.raw.values()), 0, torch.Generator())
    assert torch.allclose(B.T @ B, G, atol=1e-10, rtol=0)
    # the parameter block is the exact Gramian entries of (log alpha, log c)
    assert torch.allclose(param_block(ev, cols), G[P:, P:], atol=1e-12, rtol=0)
    # and the Gramian's gradient identity: grad L = 2 sum w J^T r
    r = torch.cat([R.reshape(-1) for _, R, _, _ in ev.blocks]).detach()
    loss, _ = weighted_loss(pb.residuals(), pb.weights)
    grads = torch.autograd.grad(loss, [p for n, p in pb.named_parameters() if n.startswith("net.")] + list(pb.raw.values()))
    assert torch.allclose(torch.cat([g.reshape(-1) for g in grads]), 2 * J.T @ (w * r), atol=1e-12)


def fed_and_masked(seed=0):
    """A problem whose x_min side is fed a measured series (given_bc) and whose data hide some
    fields (obs_mask), with every boundary kind that reads derivatives or values."""
    from crowd_pinn.model import BoundarySeries

    values = np.random.default_rng(seed).uniform(0.1, 0.5, (2, 3, 3))
    series = BoundarySeries(np.array([0.0, 1.0]), np.array([0.0, 0.5, 1.0]), values)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    obs = np.column_stack([rng.uniform(0, 1, 9), rng.uniform(0, 2, 9), rng.uniform(0, 1, 9), rng.uniform(0.1, 0.7, (9, 3))])
    mask = (rng.uniform(size=(9, 3)) > 0.3).astype(float)
    return PinnProblem(MLP([0, 0, 0], [2, 1, 1], 2, 5).double(), CrowdModel(1.4), obs, obs[:4],
                       BoxSampler("uniform", 6, 0, 3, seed), DOM, {**SIDES, "x_min": "inflow"},
                       {k: 1.0 for k in ("data", "pde", "ic", "bc")}, {"alpha": 0.7, "c": 0.9},
                       dtype=torch.float64, obs_mask=mask, series={"x_min": series})


@pytest.mark.parametrize("case", ["first_order", "viscosity_mlp", "viscosity_resmlp", "viscosity_fourier", "fed_and_masked"])
def test_sketch_on_its_own_points_gives_the_rows_of_the_whole_evaluation(case):
    """The sketch evaluates only the points of its sampled rows (restricted_evaluation); each of
    its rows must equal the same row of the whole evaluation's exact Jacobian (jacrev), for every
    term and component, with lap v, a measured inflow side and masked data."""
    from crowd_pinn.optim.second_order import restricted_evaluation, sample_rows

    if case == "fed_and_masked":
        pb = fed_and_masked()
    else:
        effects, net = ((), None) if case == "first_order" else (("viscosity",), viscous_nets()[case.split("_")[1]])
        pb = tiny(n_obs=7, n_col=6, n_bc=3, n_ic=5, effects=effects, net=net)
    J = exact_jacobian(pb)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    P = sum(p.numel() for p in pb.net.parameters())
    gen = torch.Generator().manual_seed(3)
    for _ in range(3):  # three draws: different blocks, components and points
        select, _ = sample_rows(ev, 10, gen)
        _, index = jacobian_rows(ev, pb.net, ev.linears, select)  # the rows' places in the whole vector
        sub, sub_select = restricted_evaluation(pb, ev, select, pb.weights)
        assert sum(R.shape[0] for _, R, _, _ in sub.blocks) < sum(R.shape[0] for _, R, _, _ in ev.blocks)
        Jn, sub_index = jacobian_rows(sub, pb.net, sub.linears, sub_select)
        assert torch.allclose(Jn, J[index, :P], atol=1e-12, rtol=0)
        assert torch.allclose(param_columns(sub, list(pb.raw.values()))[sub_index], J[index, P:], atol=1e-12, rtol=0)
        rows = torch.cat([R.reshape(-1) for _, R, _, _ in sub.blocks])[sub_index]
        whole = torch.cat([R.reshape(-1) for _, R, _, _ in ev.blocks])[index]
        assert torch.allclose(rows, whole, atol=1e-14, rtol=0)


@pytest.mark.parametrize("shape", [(6, 15), (15, 6)])
@pytest.mark.parametrize("lam", [1e-6, 1e-2, 1.0])
def test_damped_solves_match_a_dense_solve(shape, lam):
    """The kernel (wide B) and primal (tall B) forms, by eigendecomposition and by Cholesky,
    against torch.linalg.solve on the dense (B^T B + lam I), float64."""
    from crowd_pinn.optim.second_order import KernelSolver, damped_solve

    gen = torch.Generator().manual_seed(int(shape[0]))
    B = torch.randn(*shape, generator=gen, dtype=torch.float64)
    g = torch.randn(shape[1], generator=gen, dtype=torch.float64)
    dense = -torch.linalg.solve(B.T @ B + lam * torch.eye(shape[1], dtype=torch.float64), g)
    scale = dense.abs().max()
    assert torch.allclose(KernelSolver(B, g).solve(lam), dense, atol=1e-9 * scale, rtol=0)
    assert torch.allclose(damped_solve(B, g, lam), dense, atol=1e-9 * scale, rtol=0)


def sketch_from_rows(ev, B_all, select, weight):
    """B_S^T B_S built from the whole factor's rows: each selected row of term k is the whole
    factor's row of that residual times sqrt(N_k / m_k) (weight w_k/m_k over scale w_k/N_k). The
    whole factor holds block b's component c at rows first_row[b, c] + point."""
    first_row, at = {}, 0
    for b, (_, R, _, _) in enumerate(ev.blocks):
        for c in range(R.shape[1]):
            first_row[b, c], at = at, at + len(R)
    rows = torch.cat([first_row[key] + idx for key, idx in select.items()])
    ratio = torch.cat([torch.full((len(idx),), weight[ev.blocks[b][0]] / ev.scale[ev.blocks[b][0]], dtype=B_all.dtype)
                       for (b, _), idx in select.items()])
    picked = B_all[rows]
    return (picked * ratio[:, None]).T @ picked


def test_sketched_gramian_is_unbiased():
    """E[B_S^T B_S] = G in two parts that make the whole: a sketch is, to round-off, the whole
    factor's rows of the rows sample_rows draws, reweighted (checked on several draws of the
    function itself), and those draws with their weights average to G (12,000 draws of the
    sampler alone, cheap enough for a tighter tolerance than a Monte-Carlo over whole sketches)."""
    pb = tiny(n_obs=6, n_col=4)
    phys = list(pb.raw.values())
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    B_all = sketched_gramian_factor(ev, pb, phys, 0, torch.Generator())
    G = B_all.T @ B_all
    for seed in range(4):
        B = sketched_gramian_factor(ev, pb, phys, 8, torch.Generator().manual_seed(seed))
        select, weight = sample_rows(ev, 8, torch.Generator().manual_seed(seed))  # the same draw
        assert sum(len(idx) for idx in select.values()) == B.shape[0] < B_all.shape[0]
        assert torch.allclose(B.T @ B, sketch_from_rows(ev, B_all, select, weight), atol=1e-12, rtol=1e-10)
    gen, draws = torch.Generator().manual_seed(1), 12000
    mean = sum(sketch_from_rows(ev, B_all, *sample_rows(ev, 8, gen)) for _ in range(draws)) / draws
    assert (mean - G).norm() / G.norm() < 0.02


def test_kfac_exact_for_one_data_point_every_layer():
    pb = tiny(n_obs=1, weights={"data": 1.0, "pde": 0.0, "ic": 0.0, "bc": 0.0})
    J = exact_jacobian(pb)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    w = row_scales(ev)
    rows = torch.arange(3)  # the data block comes first: one point, three outputs
    G = (J[rows] * w[rows, None]).T @ J[rows]
    fac = kfac_factors(ev, len(ev.linears))["value"]
    for l in range(len(ev.linears)):
        idx = layer_order(pb, ev.linears, l)
        assert torch.allclose(torch.kron(*fac[l]), G[np.ix_(idx, idx)], atol=1e-12, rtol=0)


def test_kfac_exact_for_one_derivative_stream():
    # a single linear layer with a linear output: the open-boundary residual d_x u at one point
    # depends on W through the x-tangent stream only
    pb = tiny(n_col=1, n_bc=1, sides={"x_min": "open", "x_max": "wall", "y_min": "wall", "y_max": "wall"},
              weights={"data": 0.0, "pde": 0.0, "ic": 0.0, "bc": 1.0})
    pb.net.body = nn.Sequential(nn.Linear(3, 3).double())
    pb.X_bc = {"x_min": pb.X_bc["x_min"]}  # the one boundary point, on the open side
    J = exact_jacobian(pb)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    w = row_scales(ev)
    G = (J * w[:, None]).T @ J
    fac = kfac_factors(ev, 1)["derivative"]
    idx = layer_order(pb, ev.linears, 0)
    assert G[np.ix_(idx, idx)].abs().max() > 0.1
    assert torch.allclose(torch.kron(*fac[0]), G[np.ix_(idx, idx)], atol=1e-12, rtol=0)


def test_kfac_exact_for_one_point_of_a_model_with_viscosity():
    """One collocation point, the PDE term only, viscosity declared: the Gramian block of the
    last layer (the streams' gradients are then the residual components' weights, shared by
    every stream) is exactly Gq (x) Aq summed over the point's streams -- and the Laplacian
    stream is among them."""
    pb = tiny(n_obs=1, n_col=1, n_bc=1, n_ic=1, effects=("viscosity",), weights={"data": 0.0, "pde": 1.0, "ic": 0.0, "bc": 0.0})
    J = exact_jacobian(pb)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    assert all(r.al is not None for r in ev.calls[1])  # the tape saw the Laplacian stream
    P = sum(p.numel() for p in pb.net.parameters())
    rows, index = jacobian_rows(ev, pb.net, ev.linears)
    assert torch.allclose(rows, J[index, :P], atol=1e-12, rtol=0)


def test_kfac_general_case_is_the_expand_formula():
    # many data points: G sums the per-row output gradients, A averages the layer inputs; both are
    # recomputed here from an explicit split of the network at each layer
    pb = tiny(n_obs=7, weights={"data": 1.0, "pde": 0.0, "ic": 0.0, "bc": 0.0})
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    fac = kfac_factors(ev, len(ev.linears))["value"]
    body = list(pb.net.body)
    X = pb.normalize_input = pb.net.normalize(pb.X_obs).detach()
    lin_pos = [i for i, m in enumerate(body) if isinstance(m, nn.Linear)]
    J = exact_jacobian(pb)
    w = row_scales(ev)
    for l, pos in enumerate(lin_pos):
        a = nn.Sequential(*body[:pos])(X) if pos else X
        abar = torch.cat([a, torch.ones(len(a), 1, dtype=a.dtype)], 1)
        z = body[pos](a)
        head = nn.Sequential(*body[pos + 1:])
        g = torch.stack([jacrev(head)(zi) for zi in z])  # (n, 3 outputs, out)
        Gl = ev.scale["data"] * torch.einsum("nco,ncp->op", g, g)
        Al = abar.T @ abar / len(abar)
        assert torch.allclose(fac[l][0], Gl.detach(), atol=1e-12) and torch.allclose(fac[l][1], Al.detach(), atol=1e-12)
        idx = layer_order(pb, ev.linears, l)
        exact = (J[:21] * w[:21, None]).T @ J[:21]
        err = (torch.kron(*fac[l]) - exact[np.ix_(idx, idx)]).norm() / exact[np.ix_(idx, idx)].norm()
        assert 0 < err < 1  # an approximation, not the exact block


def test_ekfac_diagonal_is_the_projected_exact_second_moment():
    pb = tiny()
    J = exact_jacobian(pb)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    w = row_scales(ev)
    G = (J * w[:, None]).T @ J
    fac = kfac_factors(ev, len(ev.linears))
    bases = []
    for l in range(len(ev.linears)):
        Gl = fac["value"][l][0] + fac["derivative"][l][0]
        Al = fac["value"][l][1] + fac["derivative"][l][1]
        bases.append((torch.linalg.eigh(Gl)[1], torch.linalg.eigh(Al)[1]))
    diag = ekfac_diagonal(ev, bases)
    for l, (qg, qa) in enumerate(bases):
        idx = layer_order(pb, ev.linears, l)
        Q = torch.kron(qg, qa)
        expected = torch.diagonal(Q.T @ G[np.ix_(idx, idx)] @ Q).reshape(diag[l].shape)
        assert torch.allclose(diag[l], expected, atol=1e-12, rtol=0)


def test_kronecker_sum_inverse_is_exact():
    gen = torch.Generator().manual_seed(0)
    spd = lambda n: (lambda M: M @ M.T + 0.1 * torch.eye(n, dtype=torch.float64))(torch.randn(n, n, generator=gen, dtype=torch.float64))
    pairs = [(spd(3), spd(4)), (spd(3), spd(4))]
    lam = 0.3
    inv = KroneckerSumInverse(pairs, lam)
    R = torch.randn(3, 4, generator=gen, dtype=torch.float64)
    # rebuild the damped sum the class inverts and check the solve
    d = (lam / 2) ** 0.5
    K = 0
    for G, A in pairs:
        pi = torch.sqrt((torch.trace(A) / 4) / (torch.trace(G) / 3))
        K = K + torch.kron(G + d / pi * torch.eye(3, dtype=torch.float64), A + d * pi * torch.eye(4, dtype=torch.float64))
    assert torch.allclose(K @ inv(R).reshape(-1), R.reshape(-1), atol=1e-10)
    single = KroneckerSumInverse(pairs[:1], lam)
    G, A = pairs[0]
    pi = torch.sqrt((torch.trace(A) / 4) / (torch.trace(G) / 3))
    K1 = torch.kron(G + lam ** 0.5 / pi * torch.eye(3, dtype=torch.float64), A + lam ** 0.5 * pi * torch.eye(4, dtype=torch.float64))
    assert torch.allclose(K1 @ single(R).reshape(-1), R.reshape(-1), atol=1e-10)


SECOND_ORDER = {"natgrad": {"rows": 0}, "lm": {"rows": 0}, "kfac": {"update_every": 1}, "ekfac": {"update_every": 1, "rows": 0}}


def _build(name, pb, **kw):
    return OPTIMIZERS.build({"name": name, **SECOND_ORDER[name], **kw}, params=list(pb.net.parameters()),
                            weights=pb.weights, iterations=10, physical_params=list(pb.raw.values()), problem=pb)


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
def test_infinite_damping_gives_the_scaled_gradient(name):
    pb = tiny()
    opt = _build(name, pb, damping=1e16)
    ev = opt.evaluate(pb.residuals)
    d, g = opt.direction(ev)
    assert torch.allclose(d * 1e16, -g, rtol=1e-5, atol=1e-14)


def test_scaled_physical_damping_solves_the_dense_marquardt_system():
    """natgrad with scale_physical: d solves (G + lam D^2) d = -g on the dense exact Gramian, D = 1
    on the weights and, on each physical parameter, its Jacobian column's norm over the root mean
    square of the weights' columns (all from jacrev, not from the optimizer's factor)."""
    pb = tiny(effects=("viscosity",))
    opt = _build("natgrad", pb, damping=1e-3, scale_physical=True, max_log_step=1e9)  # the solve itself, unbounded
    ev = opt.evaluate(pb.residuals)
    d, g = opt.direction(ev)
    J = exact_jacobian(pb)
    w = row_scales(ev)
    G = (J * w[:, None]).T @ J
    n_phys = len(pb.raw)
    norms = G.diagonal().sqrt()
    D = torch.ones(len(G), dtype=G.dtype)
    D[-n_phys:] = norms[-n_phys:] / norms[:-n_phys].pow(2).mean().sqrt()
    assert D[-n_phys:].min() < 0.5 or D[-n_phys:].max() > 2  # the scaling changes something here
    expected = torch.linalg.solve(G + 1e-3 * torch.diag(D ** 2), -g)
    assert torch.allclose(d, expected, rtol=1e-8, atol=1e-12 * float(expected.abs().max()))
    plain, _ = _build("natgrad", pb, damping=1e-3).direction(ev)
    assert (plain - d).norm() > 1e-3 * d.norm()


def test_the_scaled_step_is_shrunk_whole_to_the_bound_on_the_physical_logs():
    """With scale_physical, max_log_step bounds every physical parameter's change of log per full
    step by shrinking the whole direction (so it stays the same descent direction); a bound above
    the step changes nothing."""
    pb = tiny(effects=("viscosity",))
    ev = _build("natgrad", pb).evaluate(pb.residuals)
    free, g = _build("natgrad", pb, damping=1e-3, scale_physical=True, max_log_step=1e9).direction(ev)
    n_phys = len(pb.raw)
    largest = float(free[-n_phys:].abs().max())
    bound = largest / 7
    bounded, _ = _build("natgrad", pb, damping=1e-3, scale_physical=True, max_log_step=bound).direction(ev)
    assert float(bounded[-n_phys:].abs().max()) == pytest.approx(bound, rel=1e-12)
    assert torch.allclose(bounded, free / 7, rtol=1e-10, atol=0)
    assert float(g @ bounded) < 0
    loose, _ = _build("natgrad", pb, damping=1e-3, scale_physical=True, max_log_step=2 * largest).direction(ev)
    assert torch.equal(loose, free)


@pytest.mark.parametrize("name", sorted(SECOND_ORDER))
@pytest.mark.parametrize("effects", [(), ("viscosity",)])
def test_each_method_decreases_the_loss_on_a_small_identification(name, effects):
    pb = tiny(n_obs=30, n_col=20, n_bc=5, n_ic=10, effects=effects)
    opt = _build(name, pb, damping=1e-3)
    L0 = float(weighted_loss(pb.residuals(), pb.weights)[0])
    losses = [opt.step(pb.residuals)[0] for _ in range(15)]
    assert losses[-1] < 0.5 * L0 and all(b <= a + 1e-15 for a, b in zip(losses, losses[1:]))


def test_ekfac_diagonal_on_its_own_points_is_the_whole_evaluations():
    """EK-FAC's sampled diagonal from the restricted evaluation (as EKFAC._refresh takes it) equals
    the same rows' diagonal from the whole evaluation."""
    from crowd_pinn.optim.second_order import restricted_evaluation, sample_rows

    pb = tiny(n_obs=7, n_col=6, n_bc=3, n_ic=5)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    bases = [(torch.linalg.qr(torch.randn(m.out_features, m.out_features, dtype=torch.float64))[0],
              torch.linalg.qr(torch.randn(m.in_features + 1, m.in_features + 1, dtype=torch.float64))[0])
             for m in ev.linears]
    select, weight = sample_rows(ev, 10, torch.Generator().manual_seed(4))
    sub, sub_select = restricted_evaluation(pb, ev, select, pb.weights)
    for whole, own in zip(ekfac_diagonal(ev, bases, select, weight), ekfac_diagonal(sub, bases, sub_select, weight)):
        assert whole.abs().max() > 0 and torch.allclose(own, whole, atol=1e-13, rtol=0)


def row_weights(ev, select, weight):
    """The weight N_k/m_k of every row of the whole factor that ``select`` holds, 0 elsewhere (the
    whole factor's layout of sketch_from_rows: block b's component c at first_row[b, c] + point)."""
    first_row, at = {}, 0
    for b, (_, R, _, _) in enumerate(ev.blocks):
        for c in range(R.shape[1]):
            first_row[b, c], at = at, at + len(R)
    out = torch.zeros(at, dtype=torch.float64)
    for (b, c), idx in select.items():
        term = ev.blocks[b][0]
        out[first_row[b, c] + idx] = weight[term] / ev.scale[term]
    return out


def test_ekfac_subsampled_diagonal_is_unbiased():
    """E[sampled EK-FAC diagonal] = the whole one, in two parts that make the whole, as for the
    sketch: the sampled diagonal is, to round-off, the sum of the drawn rows' own projected squares
    (Q_G^T J_row Q_A)^2 (from the whole Gramian factor's rows, not from ekfac_diagonal), each times
    N_k/m_k, on several draws of the function itself; and the sampler's row weights average to 1 on
    every row (12,000 draws of the sampler alone), which makes any such weighted sum unbiased."""
    pb = tiny(n_obs=6, n_col=4)
    ev = evaluate(pb.net, pb.residuals, pb.weights)
    gen = torch.Generator().manual_seed(3)
    bases = [(torch.linalg.qr(torch.randn(m.out_features, m.out_features, dtype=torch.float64, generator=gen))[0],
              torch.linalg.qr(torch.randn(m.in_features + 1, m.in_features + 1, dtype=torch.float64, generator=gen))[0])
             for m in ev.linears]
    B_all = sketched_gramian_factor(ev, pb, [], 0, torch.Generator())  # rows sqrt(w_k/N_k) J_row
    per_row = []  # per layer, (rows, out, in+1): each row's projected square
    for l, (qg, qa) in enumerate(bases):
        blocks = B_all[:, layer_order(pb, ev.linears, l)].reshape(len(B_all), qg.shape[0], qa.shape[0])
        per_row.append((qg.T @ blocks @ qa).pow(2))
    for whole, rows in zip(ekfac_diagonal(ev, bases), per_row):
        assert torch.allclose(whole, rows.sum(0), atol=1e-12, rtol=1e-10)
    for seed in range(4):
        select, weight = sample_rows(ev, 8, torch.Generator().manual_seed(seed))
        r = row_weights(ev, select, weight)
        assert 0 < int((r > 0).sum()) < len(r)
        for sampled, rows in zip(ekfac_diagonal(ev, bases, select, weight), per_row):
            assert torch.allclose(sampled, torch.einsum("r,roi->oi", r, rows), atol=1e-12, rtol=1e-10)
    draws, gen = 12000, torch.Generator().manual_seed(1)
    mean = sum(row_weights(ev, *sample_rows(ev, 8, gen)) for _ in range(draws)) / draws
    assert (mean - 1).abs().max() < 0.1 and (mean - 1).abs().mean() < 0.03
    for rows in per_row:
        whole = rows.sum(0)
        assert (torch.einsum("r,roi->oi", mean, rows) - whole).norm() / whole.norm() < 0.02
