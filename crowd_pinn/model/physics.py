"""The Bellomo–Dogbé crowd model, written once and shared by the PINN and the forward solver.

    rho_t + div(rho v) = 0                                   (mass)
    v_t + (v . grad) v = S(rho, v; theta)                    (velocity)
    S = alpha (v_e(rho) v0 - v) + sum_k S_k(fields; theta_k)  (relaxation + declared effects)
    v_e(rho) = v_max (1 - exp(-c (1 - rho) / rho))

The PINN evaluates the residuals f1, f2 from a jet (values and derivatives of (rho, vx, vy) with
respect to (x, y, t)); the finite-volume solver integrates the conservative form
(rho, rho v)_t + div(rho v, rho v (x) v + p I) = (0, rho S) with the same source S. Both hand the
effects a :class:`Fields` (state, direction, grad rho, lap v); an effect with a pressure law p(rho)
enters the PINN as S_k = -(1/rho) p'(rho) grad rho and the solver's momentum flux as p.
Effects plug in through ``EFFECTS``: a name-keyed registry of terms with named parameters.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import torch

RHO_FLOOR = 1e-3  # v_e is evaluated on rho clamped to [RHO_FLOOR, 1]: finite value and gradient
BASE_PARAMETERS = ("alpha", "c")


def equilibrium_speed(rho: torch.Tensor, c, v_max: float) -> torch.Tensor:
    """v_e(rho) = v_max (1 - exp(-c (1 - rho)/rho)), v_e(0) = v_max, v_e(1) = 0.

    The network may output rho <= 0 or rho >= 1 during training, where the formula blows up
    (rho < 0) or turns negative (rho > 1). rho is clamped into [RHO_FLOOR, 1] first, so v_e stays in
    [0, v_max] with finite gradients everywhere (zero outside the physical range).
    """
    r = rho.clamp(RHO_FLOOR, 1.0)
    return v_max * (1.0 - torch.exp(-c * (1.0 - r) / r))


@dataclass
class Fields:
    """What an effect may read at a set of points: the state, the desired direction v0, the
    equilibrium speed v_e(rho), grad rho and (for second-order effects) lap v. The PINN fills it
    from its jet, the solver from central differences on its grid."""

    rho: torch.Tensor
    vx: torch.Tensor
    vy: torch.Tensor
    dx: torch.Tensor  # v0 components
    dy: torch.Tensor
    ve: torch.Tensor
    rho_x: torch.Tensor | None = None
    rho_y: torch.Tensor | None = None
    lap_vx: torch.Tensor | None = None
    lap_vy: torch.Tensor | None = None
    v_max: float = 1.0


# ---------------------------------------------------------------- effects (extra terms)
@dataclass(frozen=True)
class Effect:
    """A term of the velocity equation with named parameters.

    ``source(f, p, c)`` returns (S_x, S_y) from a :class:`Fields` f, the parameter dict p and the
    model's v_e function c(rho) (for effects that re-evaluate v_e). ``needs`` lists the derivatives
    it reads ("grad_rho", "lap_v"). ``constants`` are parameters held fixed unless declared
    trainable (identify.train_constants). ``pressure(rho, p)`` -> (p(rho), p'(rho)) marks a pressure
    law: the solver puts p in its flux and S in none of its sources. ``diffusivity(p)`` bounds the
    solver's explicit time step for a diffusive term. ``units`` names each parameter's unit and
    ``init`` a small positive starting value for a fit (parameters are trained as exp(s) > 0).
    """

    name: str
    parameters: tuple[str, ...]
    source: Callable
    needs: tuple[str, ...] = ()
    constants: Mapping[str, float] = field(default_factory=dict)
    pressure: Callable | None = None
    diffusivity: Callable | None = None
    units: Mapping[str, str] = field(default_factory=dict)
    init: Mapping[str, float] = field(default_factory=dict)
    doc: str = ""


EFFECTS: dict[str, Effect] = {}


def register_effect(effect: Effect) -> Effect:
    EFFECTS[effect.name] = effect
    return effect


def get_effect(name: str) -> Effect:
    if name not in EFFECTS:
        raise KeyError(f"unknown effect '{name}'; valid names: {', '.join(sorted(EFFECTS))}")
    return EFFECTS[name]


def _pressure_law(rho, p):
    r = rho.clamp(RHO_FLOOR, 1.0)
    return p["kappa"] * r ** p["gamma"], p["kappa"] * p["gamma"] * r ** (p["gamma"] - 1)


def _pressure(f: Fields, p, ve_fn):
    # S = -(1/rho) grad p(rho) = -(p'(rho)/rho) grad rho
    _, slope = _pressure_law(f.rho, p)
    k = slope / f.rho.clamp(RHO_FLOOR, 1.0)
    return -k * f.rho_x, -k * f.rho_y


def _gradient_avoidance(f: Fields, p, ve_fn):
    # S = alpha v_e (d - v0),  d = (v0 - beta g)/|v0 - beta g|,  g = grad rho / sqrt(1 + |grad rho|^2)
    s = torch.sqrt(1.0 + f.rho_x ** 2 + f.rho_y ** 2)
    wx, wy = f.dx - p["beta"] * f.rho_x / s, f.dy - p["beta"] * f.rho_y / s
    n = torch.sqrt(wx ** 2 + wy ** 2).clamp_min(1e-9)
    a = p["alpha"] * f.ve
    return a * (wx / n - f.dx), a * (wy / n - f.dy)


def _viscosity(f: Fields, p, ve_fn):
    # S = mu lap v
    return p["mu"] * f.lap_vx, p["mu"] * f.lap_vy


def _density_relaxation(f: Fields, p, ve_fn):
    # alpha(rho) = alpha (1 + eta rho): S = alpha eta rho (v_e v0 - v)
    k = p["alpha"] * p["eta"] * f.rho
    return k * (f.ve * f.dx - f.vx), k * (f.ve * f.dy - f.vy)


def _anticipation(f: Fields, p, ve_fn):
    # target speed from the density a distance ell ahead: S = alpha (v_e(rho + ell v0.grad rho) - v_e(rho)) v0
    ahead = f.rho + p["ell"] * (f.dx * f.rho_x + f.dy * f.rho_y)
    k = p["alpha"] * (ve_fn(ahead) - f.ve)
    return k * f.dx, k * f.dy


def _linear_drag(f: Fields, p, ve_fn):
    # S = -drag v : friction independent of the target direction
    return -p["drag"] * f.vx, -p["drag"] * f.vy


register_effect(Effect("pressure", ("kappa", "gamma"), _pressure, ("grad_rho",), {"gamma": 2.0},
                       pressure=_pressure_law, units={"kappa": "m^2/s^2", "gamma": "1"}, init={"kappa": 0.05},
                       doc="S = -(1/rho) grad p, p = kappa rho^gamma (gamma fixed at 2 unless trained)"))
register_effect(Effect("gradient_avoidance", ("beta",), _gradient_avoidance, ("grad_rho",), units={"beta": "m"}, init={"beta": 0.1},
                       doc="relaxation target v_e d, d = unit(v0 - beta grad rho / sqrt(1 + |grad rho|^2))"))
register_effect(Effect("viscosity", ("mu",), _viscosity, ("lap_v",), diffusivity=lambda p: float(p["mu"]),
                       units={"mu": "m^2/s"}, init={"mu": 0.01}, doc="S = mu lap v"))
register_effect(Effect("density_relaxation", ("eta",), _density_relaxation, units={"eta": "1"}, init={"eta": 0.1},
                       doc="relaxation rate alpha (1 + eta rho): denser crowds adapt faster"))
register_effect(Effect("anticipation", ("ell",), _anticipation, ("grad_rho",), units={"ell": "m"}, init={"ell": 0.1},
                       doc="target speed v_e(rho + ell v0.grad rho): walkers slow for density ahead"))
register_effect(Effect("linear_drag", ("drag",), _linear_drag, units={"drag": "1/s"}, init={"drag": 0.1}, doc="S = -drag v"))


# ---------------------------------------------------------------- the model
@dataclass
class CrowdModel:
    """Known constants of the model (v_max, v0), the declared effects and their fixed constants.

    ``v0`` is either a constant unit vector (tuple) or a callable (x, y) -> (v0x, v0y) tensors.
    ``constants`` overrides the effects' default constants (e.g. {"gamma": 3}); names listed in
    ``train_constants`` become trainable parameters instead.
    """

    v_max: float
    v0: tuple[float, float] | Callable = (1.0, 0.0)
    effects: list[str] = field(default_factory=list)
    constants: dict = field(default_factory=dict)
    train_constants: tuple = ()

    def __post_init__(self):
        self.effects = list(self.effects)
        for e in self.effects:
            get_effect(e)
        known = {k for e in self.effects for k in get_effect(e).constants}
        for k in list(self.constants) + list(self.train_constants):
            if k not in known:
                raise KeyError(f"'{k}' is not a constant of the declared effects "
                               f"({', '.join(sorted(known)) or 'none declared'})")

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The trainable parameters: alpha, c and each effect's (constants only when trained)."""
        names = list(BASE_PARAMETERS)
        for e in self.effects:
            eff = get_effect(e)
            names += [k for k in eff.parameters if k not in eff.constants or k in self.train_constants]
        return tuple(names)

    def fixed(self) -> dict[str, float]:
        """The constants held fixed, with their values."""
        out = {}
        for e in self.effects:
            for k, v in get_effect(e).constants.items():
                if k not in self.train_constants:
                    out[k] = float(self.constants.get(k, v))
        return out

    def needs(self, what: str) -> bool:
        return any(what in get_effect(e).needs for e in self.effects)

    def direction(self, x: torch.Tensor, y: torch.Tensor):
        if callable(self.v0):
            return self.v0(x, y)
        return (torch.full_like(x, float(self.v0[0])), torch.full_like(x, float(self.v0[1])))

    def fields(self, rho, vx, vy, x, y, params, rho_x=None, rho_y=None, lap_vx=None, lap_vy=None) -> Fields:
        dx, dy = self.direction(x, y)
        ve = equilibrium_speed(rho, params["c"], self.v_max)
        return Fields(rho, vx, vy, dx, dy, ve, rho_x, rho_y, lap_vx, lap_vy, self.v_max)

    def effect_source(self, name: str, f: Fields, params):
        """(S_x, S_y) of one effect (whether declared or not: the diagnosis evaluates candidates)."""
        p = {**{k: float(v) for k, v in get_effect(name).constants.items()}, **self.fixed(), **params}
        return get_effect(name).source(f, p, lambda r: equilibrium_speed(r, params["c"], self.v_max))

    def source(self, f: Fields, params: Mapping[str, torch.Tensor], skip_pressure: bool = False):
        """S = alpha (v_e(rho) v0 - v) + the declared effects (the velocity-equation right side).
        ``skip_pressure`` leaves out pressure laws (the solver has them in its flux)."""
        sx = params["alpha"] * (f.ve * f.dx - f.vx)
        sy = params["alpha"] * (f.ve * f.dy - f.vy)
        for name in self.effects:
            if skip_pressure and get_effect(name).pressure is not None:
                continue
            ex, ey = self.effect_source(name, f, params)
            sx, sy = sx + ex, sy + ey
        return sx, sy

    def residuals(self, u: torch.Tensor, du: torch.Tensor, x, y, params, lap=None) -> dict[str, torch.Tensor]:
        """PDE residuals from a jet.

        u: (N, 3) values (rho, vx, vy); du: (N, 3, 3) with du[:, i, j] = d u_i / d (x, y, t)_j;
        lap: (N, 2) (lap vx, lap vy) when an effect needs it.
            f1  = rho_t + d_x(rho vx) + d_y(rho vy)
            f2x = vx_t + vx vx_x + vy vx_y - S_x
            f2y = vy_t + vx vy_x + vy vy_y - S_y
        """
        rho, vx, vy = u[:, 0], u[:, 1], u[:, 2]
        g = du
        f1 = g[:, 0, 2] + g[:, 0, 0] * vx + rho * g[:, 1, 0] + g[:, 0, 1] * vy + rho * g[:, 2, 1]
        lx, ly = (lap[:, 0], lap[:, 1]) if lap is not None else (None, None)
        f = self.fields(rho, vx, vy, x, y, params, g[:, 0, 0], g[:, 0, 1], lx, ly)
        sx, sy = self.source(f, params)
        f2x = g[:, 1, 2] + vx * g[:, 1, 0] + vy * g[:, 1, 1] - sx
        f2y = g[:, 2, 2] + vx * g[:, 2, 0] + vy * g[:, 2, 1] - sy
        return {"f1": f1, "f2x": f2x, "f2y": f2y}

    def pressure(self, rho, params):
        """(p, p') summed over the declared pressure laws, or None when there is none."""
        out = None
        for name in self.effects:
            law = get_effect(name).pressure
            if law is not None:
                p = {**get_effect(name).constants, **self.fixed(), **params}
                pp = law(rho, p)
                out = pp if out is None else (out[0] + pp[0], out[1] + pp[1])
        return out


# ---------------------------------------------------------------- boundary operators
BOUNDARY_KINDS = ("open", "wall")


def boundary_residual(kind: str, axis: int, u: torch.Tensor, du: torch.Tensor) -> torch.Tensor:
    """Residual of a boundary condition on a side normal to ``axis`` (0: x, 1: y).

    wall (reflecting, zero normal flux): v_n = 0. rho and the tangential velocity keep whatever
        gradient the flow gives them.
    open (transmissive, the continuum limit of the solver's zero-gradient ghost cells):
        d_n (rho, vx, vy) = 0.
    Returns an (N, k) tensor (k = 1 for a wall, 3 for an open side).
    """
    if kind == "wall":
        return u[:, 1 + axis : 2 + axis]
    if kind == "open":
        return du[:, :, axis]
    raise ValueError(f"unknown boundary type '{kind}'; valid types: {', '.join(BOUNDARY_KINDS)}")
