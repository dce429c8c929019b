"""The P-direction tangents (crowd_pinn/solver/tangents.py): each operation's rule against
torch.func.jvp (torch's own forward mode, an independent implementation), one direction at a
time, and all directions of one pass against separate passes."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.func import jvp

from crowd_pinn.model import CrowdModel
from crowd_pinn.solver.finite_volume import FiniteVolumeSolver, Grid
from crowd_pinn.solver.tangents import Dual, seeded

OPERATIONS = {
    "mul": lambda x, y, z: x * y * z,
    "div": lambda x, y, z: x / (y + 2) / z,
    "number over": lambda x, y, z: 2.0 / x - 0.5 / z,
    "power": lambda x, y, z: x ** 2.5 * z + x ** z,
    "sub": lambda x, y, z: 1 - x - y - z,
    "exp": lambda x, y, z: torch.exp(-z * x),
    "sqrt": lambda x, y, z: x.sqrt() + torch.sqrt(z),
    "abs": lambda x, y, z: y.abs(),
    "maximum": lambda x, y, z: torch.maximum(x, y + 0.6),
    "minimum": lambda x, y, z: torch.minimum(x, z),
    "clamp": lambda x, y, z: y.clamp(-0.1, 0.2) + y.clamp_min(0.0) + x.clamp(max=z),
    "where": lambda x, y, z: torch.where(y > 0, x * z, torch.zeros_like(x)),
    "cat": lambda x, y, z: torch.cat([x[:, :2], y, x], dim=1),
    "stack": lambda x, y, z: torch.stack([x[0], y[1] * z, x[2]]),
    "narrow": lambda x, y, z: x.narrow(2, 1, 3) * y.narrow(2, 0, 3),
    "flip": lambda x, y, z: x.flip(1) * y,
    "transpose": lambda x, y, z: x.transpose(1, 2) * z,
    "expand": lambda x, y, z: x[:, :1].expand_as(y) * y + z.unsqueeze(0),
    "getitem": lambda x, y, z: x[1:, 2:, :-1] * y[0, 2:, 1:],
    "diff": lambda x, y, z: torch.diff(x * y, dim=2),
    "vanleer": lambda x, y, z: torch.where(x * y > 0, 2 * x * y / (x + y + 1e-300), torch.zeros_like(x)),
    "mask": lambda x, y, z: x[x > 1.0] * z,
    "broadcast": lambda x, y, z: (x[0] * z) / (y[:, :1, :] + 2),
    "reductions": lambda x, y, z: (x * y).max() + (x * z).min() + (x - y).sum(),
    "index_select": lambda x, y, z: x.index_select(1, torch.tensor([0, 2])) * y.index_select(1, torch.tensor([3, 1])),
    "index_copy": lambda x, y, z: (x * z).index_copy(2, torch.tensor([4, 0]), y.narrow(2, 1, 2))
    + torch.zeros_like(x).index_copy(1, torch.tensor([1]), y.narrow(1, 0, 1) * z),
    # a plain tensor against a Dual cap (the exit capacity's limit on a flux that carries no tangent yet)
    "plain against dual": lambda x, y, z: torch.where(PLAIN > z, z / PLAIN, torch.ones_like(PLAIN)) * x
    + torch.where(PLAIN.le(z) | PLAIN.ge(2 * z) | PLAIN.lt(z) | torch.gt(PLAIN, z), y, x),
}
PLAIN = torch.linspace(0.1, 1.5, 5, dtype=torch.float64)


@pytest.mark.parametrize("name", list(OPERATIONS))
def test_each_rule_matches_torch_forward_mode(name):
    g = torch.Generator().manual_seed(0)
    x = torch.rand(3, 4, 5, dtype=torch.float64, generator=g) + 0.5
    y = torch.rand(3, 4, 5, dtype=torch.float64, generator=g) - 0.5
    z = torch.tensor(0.7, dtype=torch.float64)
    tangents = [torch.rand(3, 4, 5, dtype=torch.float64, generator=g), torch.rand(3, 4, 5, dtype=torch.float64, generator=g),
                torch.tensor(0.3, dtype=torch.float64)]
    f = OPERATIONS[name]
    value, slope = jvp(f, (x, y, z), tuple(tangents))
    # two directions in one pass: the given tangents and twice them
    duals = [Dual(a, torch.stack([t, 2 * t])) for a, t in zip((x, y, z), tangents)]
    out = f(*duals)
    assert torch.equal(out.primal, value)
    assert torch.allclose(out.tangent[0], slope, rtol=1e-14, atol=1e-14)
    assert torch.allclose(out.tangent[1], 2 * slope, rtol=1e-14, atol=1e-14)


def test_a_number_stays_float64():
    """A Python number in an operation is exact in float64 (torch.as_tensor(0.1) is float32: a
    rounded constant gave derivatives off by 1e-7)."""
    d = Dual(torch.tensor([1.0, 2.0], dtype=torch.float64), torch.ones(1, 2, dtype=torch.float64))
    assert (d / 0.1).tangent[0, 0].item() == 1.0 / 0.1
    assert d.clamp(0.1, 1.5).primal[0].item() == 1.0 and d.clamp(0.1, 1.5).primal[1].item() == 1.5


def test_one_pass_gives_every_direction_of_separate_passes():
    """The solver run once with three parameters seeded equals three runs with one each, to the
    last bit in the states and to round-off in the tangents; an operation without a rule is refused."""
    grid = Grid((0.0, 8.0), (0.0, 1.8), 12, 3)
    X, Y = grid.centres()
    rho0 = 0.3 + 0.2 * np.exp(-(X - 3) ** 2) * (1 + 0.5 * np.cos(Y))
    sides = {"x_min": "open", "x_max": "open", "y_min": "wall", "y_max": "wall"}
    model = CrowdModel(1.34, (1.0, 0.0), ["pressure"])
    params = {"alpha": 1.37, "c": 0.63, "kappa": 0.2}

    def run(p):
        return FiniteVolumeSolver(model, grid, p, sides).run(rho0, 0.8 + 0 * X, 0 * X, [0.0, 0.5, 1.0])

    together = run(seeded(params, ["alpha", "c", "kappa"]))
    plain = run(params)
    assert np.array_equal(together.states, plain.states)
    for j, name in enumerate(["alpha", "c", "kappa"]):
        alone = run(seeded(params, [name]))
        assert np.allclose(together.tangents[j], alone.tangents[0], rtol=0, atol=1e-13)
    with pytest.raises(NotImplementedError, match="no derivative rule"):
        torch.matmul(Dual(torch.eye(2, dtype=torch.float64), torch.zeros(1, 2, 2, dtype=torch.float64)),
                     torch.eye(2, dtype=torch.float64))
