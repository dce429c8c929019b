"""The paper's future work as options: each does what its name says."""
import numpy as np
import pytest
import torch
from torch import nn

from crowd_pinn.pinn.networks import NETWORKS
from crowd_pinn.data.observe import OBSERVATIONS
from crowd_pinn.model import CrowdModel
from crowd_pinn.pinn import PinnProblem, reverse_jet, weighted_loss
from crowd_pinn.pinn.samplers import SAMPLERS
from crowd_pinn.optim.weighting import WEIGHTINGS

DOMAIN = {"x": (0.0, 20.0), "y": (0.0, 10.0), "t": (0.0, 3.0)}
SIDES = dict(x_min="open", x_max="open", y_min="wall", y_max="wall")


def _obs(n, seed=0):
    rng = np.random.default_rng(seed)
    t, x, y = rng.uniform(0, 3, n), rng.uniform(0, 20, n), rng.uniform(0, 10, n)
    return np.stack([t, x, y, 0.3 + 0.1 * np.sin(0.3 * x), 1.0 + 0.1 * np.cos(0.2 * y), 0.05 * np.sin(x)], 1)


def _problem(obs, mask=None, sampler=None, weights=None, dtype=torch.float64):
    torch.manual_seed(0)
    net = NETWORKS.build({"name": "mlp", "depth": 2, "width": 16}, lo=[0, 0, 0], hi=[20, 10, 3]).to(dtype)
    sampler = sampler or SAMPLERS.build({"name": "uniform", "n_collocation": 128, "n_boundary": 64})
    return PinnProblem(net, CrowdModel(1.4, (1.0, 0.0)), obs, obs[:50], sampler, DOMAIN, SIDES,
                       weights or {}, {"alpha": 0.5, "c": 0.5}, dtype=dtype, obs_mask=mask)


def test_density_only_data_put_no_weight_on_velocity():
    obs = _obs(300)
    kept, mask = OBSERVATIONS.build({"name": "density_only"})(obs, np.random.default_rng(0))
    pb = _problem(kept, mask)
    loss = pb.residuals()["data"].pow(2).mean()
    out = pb.net(pb.X_obs)
    g = torch.autograd.grad(((out - pb.u_obs) * pb.obs_mask).pow(2).mean(), out)[0]
    assert torch.all(g[:, 1:] == 0) and torch.any(g[:, 0] != 0)
    # the velocity values of the data do not matter at all
    changed = kept.copy()
    changed[:, 4:6] += 100.0
    pb2 = _problem(changed, mask)
    assert torch.equal(pb2.residuals()["data"], pb.residuals()["data"]) and float(loss) > 0


@pytest.mark.parametrize("cfg,share", [({"name": "velocity_only", "fraction": 0.25}, 0.25 * 2 / 3),
                                       ({"name": "gap", "window": [1.0, 2.0]}, 2 / 3),
                                       ({"name": "sensors", "boxes": [[[0, 10], [0, 10]]]}, 0.5)])
def test_partial_observations_keep_what_their_name_says(cfg, share):
    obs = _obs(6000)
    kept, mask = OBSERVATIONS.build(cfg)(obs, np.random.default_rng(0))
    assert abs(mask.sum() / (3 * len(obs)) - share) < 0.03
    if cfg["name"] == "gap":
        assert not np.any((kept[:, 0] >= 1.0) & (kept[:, 0] <= 2.0))
    if cfg["name"] == "sensors":
        assert np.all(kept[:, 1] <= 10)
    if cfg["name"] == "velocity_only":
        assert np.all(mask[:, 0] == 0) and np.all(mask[:, 1:] == 1)


def test_annealed_weights_equalize_the_gradient_norms_on_a_toy_loss():
    """Two terms with very different gradient scales: after one update with alpha = 1, the mean
    |grad| of w_k L_k equals the max |grad| of the reference term (Wang et al. 2021, eq. 40)."""
    class Toy:
        def __init__(self):
            torch.manual_seed(0)
            self.net = nn.Linear(4, 3).double()
            self.weights = {"pde": 1.0, "data": 1.0}
            self.X = torch.randn(50, 4, dtype=torch.float64)

        def residuals(self):
            y = self.net(self.X)
            return {"pde": 100.0 * (y[:, 0] - 1.0), "data": 0.01 * (y[:, 1] + y[:, 2])}

    toy = Toy()
    ann = WEIGHTINGS.build({"name": "annealing", "weights": toy.weights, "every": 1, "alpha": 1.0})
    ann.update(toy, 0)
    params = list(toy.net.parameters())

    def grads(k, w):
        r = toy.residuals()[k]
        g = torch.autograd.grad(w * r.pow(2).mean(), params)
        return torch.cat([x.reshape(-1).abs() for x in g])

    gp, gd = grads("pde", toy.weights["pde"]), grads("data", toy.weights["data"])
    assert toy.weights["data"] > 1e4  # the small term was lifted
    assert abs(float(gd.mean()) / float(gp.max()) - 1) < 1e-10
    # with alpha < 1 it moves part of the way
    toy2 = Toy()
    WEIGHTINGS.build({"name": "annealing", "weights": toy2.weights, "every": 1, "alpha": 0.1}).update(toy2, 0)
    assert abs(toy2.weights["data"] - (0.9 + 0.1 * toy.weights["data"])) < 1e-6 * toy.weights["data"]


def test_ntk_weights_are_the_inverse_kernel_traces():
    obs = _obs(200)
    pb = _problem(obs)
    ntk = WEIGHTINGS.build({"name": "ntk", "weights": pb.weights, "every": 1, "rows": 10_000})
    T = ntk.traces(pb)
    # the data term's trace, directly: mean over rows of |d r_i / d theta|^2 by autograd
    params = list(pb.net.parameters())
    r = pb.residuals()["data"]
    direct = np.mean([float(sum(g.pow(2).sum() for g in torch.autograd.grad(r[i], params, retain_graph=True)))
                      for i in range(len(r))])
    assert abs(T["data"] / direct - 1) < 1e-8
    ntk.update(pb, 0)
    total = sum(T.values())
    assert all(abs(pb.weights[k] - total / T[k]) < 1e-9 * pb.weights[k] for k in T)


def test_rad_sample_density_follows_the_residual():
    rad = SAMPLERS.build({"name": "rad", "n_collocation": 4000, "n_candidates": 20000, "share": 1.0, "k": 1.0,
                          "c": 0.0, "resample_every": 1})
    lo, hi = np.array([0, 0, 0.0]), np.array([20, 10, 3.0])
    rad.interior(lo, hi)  # the first set is uniform
    eps = lambda P: np.where(P[:, 0] < 5, 9.0, 1.0)  # residual energy 9x larger in x < 5
    pts = rad.interior(lo, hi, residual=eps)
    # p ~ eps: the expected share of points in x < 5 is 0.25 * 9 / (0.25 * 9 + 0.75 * 1) = 0.75
    assert abs(np.mean(pts[:, 0] < 5) - 0.75) < 0.03
    rad.c = 1.0  # the RAD floor c: p ~ eps / mean(eps) + 1 -> 0.25 * (3 + 1) / (1 * (1 + 1)) = 0.5
    pts = rad.interior(lo, hi, residual=eps)
    assert abs(np.mean(pts[:, 0] < 5) - 0.5) < 0.03
    assert len(rad.snapshots) == 3


def test_rbf_layer_output_and_gradients_match_a_direct_evaluation():
    torch.manual_seed(0)
    net = NETWORKS.build({"name": "rbf", "n_centres": 16, "depth": 1, "width": 8}, lo=[0, 0, 0], hi=[20, 10, 3]).double()
    X = torch.rand(30, 3, dtype=torch.float64) * torch.tensor([20.0, 10.0, 3.0])
    z = 2 * X / torch.tensor([20.0, 10.0, 3.0]) - 1
    c, s = net.centres.detach(), torch.exp(net.log_width.detach())
    phi = torch.stack([torch.exp(-((z - c[j]) ** 2).sum(1) / (2 * s[j] ** 2)) for j in range(16)], 1)
    assert torch.allclose(net.features(net.normalize(X))[0], phi, atol=1e-14)
    u1, d1 = net.forward_jet(X)
    u2, d2 = reverse_jet(net, X)
    assert torch.allclose(u1, u2, atol=1e-13) and torch.allclose(d1, d2, atol=1e-12)
    # the centres span the normalized domain and the widths start at the nearest-centre spacing
    assert float(c.min()) < -0.7 and float(c.max()) > 0.7 and 0.1 < float(s[0]) < 1.0
    g1 = torch.autograd.grad(d1.pow(2).sum(), [net.centres, net.log_width])
    u2, d2 = reverse_jet(net, X)
    g2 = torch.autograd.grad(d2.pow(2).sum(), [net.centres, net.log_width])
    assert all(torch.allclose(a, b, atol=1e-10) for a, b in zip(g1, g2))
