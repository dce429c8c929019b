"""The library of extra velocity-equation terms S_k(fields; theta_k): a name-keyed registry of
:class:`Effect` entries with named parameters, units and starting values. The declared model sums
them (physics.CrowdModel), the solver puts pressure laws in its flux, and the diagnosis fits each
as a candidate."""
from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Callable, Mapping

import torch

from crowd_pinn.core.registry import Registry
from crowd_pinn.model.fields import RHO_FLOOR, Fields

__all__ = ["EFFECTS", "Effect", "get_effect", "register_effect", "simulation_only"]


@dataclass(frozen=True)
class Effect:
    """A term of the velocity equation with named parameters.

    ``source(f, p, c)`` returns (S_x, S_y) from a :class:`Fields` f, the parameter dict p and the
    model's v_e function c(rho) (for effects that re-evaluate v_e). ``needs`` lists the derivatives
    it reads ("grad_rho", "lap_v", "wall_distance", "start_anomaly": the last only a simulation
    supplies, from the state it starts from). ``constants`` are parameters held fixed unless declared
    trainable (identify.train_constants). ``pressure(rho, p)`` -> (p(rho), p'(rho)) marks a pressure
    law: the solver puts p in its flux and S in none of its sources. ``diffusivity(p)`` bounds the
    solver's explicit time step for a diffusive term. ``units`` names each parameter's unit,
    ``init`` a small positive starting value for a fit (parameters are trained as exp(s) > 0) and
    ``plausible`` the range of values a crowd can have.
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
    # (low, high) of each parameter a crowd can plausibly have, in its unit: a fitted value
    # outside counts against the effect (the diagnosis's refit test, the forecast's search range)
    plausible: Mapping[str, tuple[float, float]] = field(default_factory=dict)


EFFECTS = Registry("effect")  # the candidate library of the diagnosis, too


def register_effect(effect: Effect) -> Effect:
    """Add a term to the library: one entry here, nothing else to edit (the PINN residual, the
    solver's source or flux and the diagnosis all read it from the registry)."""
    return EFFECTS.register(effect.name)(effect)


def get_effect(name: str) -> Effect:
    """The registered effect ``name``; an unknown name fails with the valid ones (ConfigError)."""
    return EFFECTS.get(name)


def simulation_only(name: str) -> bool:
    """Whether effect ``name`` reads what only a simulation has (the state it starts from): the
    PINN cannot fit it."""
    return "start_anomaly" in get_effect(name).needs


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


def _wall_slowdown(f: Fields, p, ve_fn):
    # target speed v_e (1 - drop exp(-d / width)) at distance d from the nearest wall:
    # S = -alpha drop exp(-d / width) v_e v0 (drop clamped to 1: the target never reverses)
    drop = p["wall_drop"]
    drop = (torch.tensor(float(drop)) if isinstance(drop, numbers.Real) else drop).clamp(max=1.0)
    k = -p["alpha"] * drop * torch.exp(-f.wall_distance / p["wall_width"]) * f.ve
    return k * f.dx, k * f.dy


def _speed_memory(f: Fields, p, ve_fn):
    # target v_e(rho) v0 + memory A, A = (v(t0).v0 - v_e(rho(t0))) v0 the start state's departure
    # from the diagram along the walking direction at each place: S = alpha memory A (memory 1: the
    # departure persists). Across v0 nothing is kept: a sideways step is no drift of the free speed
    ax, ay = f.start_anomaly
    k = p["alpha"] * p["memory"]
    return k * ax, k * ay


register_effect(Effect("pressure", ("kappa", "gamma"), _pressure, ("grad_rho",), {"gamma": 2.0},
                       pressure=_pressure_law, units={"kappa": "m^2/s^2", "gamma": "1"}, init={"kappa": 0.05},
                       plausible={"kappa": (1e-3, 1.0), "gamma": (0.5, 4.0)},
                       doc="S = -(1/rho) grad p, p = kappa rho^gamma (gamma fixed at 2 unless trained)"))
register_effect(Effect("gradient_avoidance", ("beta",), _gradient_avoidance, ("grad_rho",), units={"beta": "m"}, init={"beta": 0.1},
                       plausible={"beta": (0.01, 3.0)},
                       doc="relaxation target v_e d, d = unit(v0 - beta grad rho / sqrt(1 + |grad rho|^2))"))
register_effect(Effect("viscosity", ("mu",), _viscosity, ("lap_v",), diffusivity=lambda p: p["mu"],
                       units={"mu": "m^2/s"}, init={"mu": 0.01}, plausible={"mu": (1e-4, 1.0)}, doc="S = mu lap v"))
register_effect(Effect("density_relaxation", ("eta",), _density_relaxation, units={"eta": "1"}, init={"eta": 0.1},
                       plausible={"eta": (0.01, 3.0)},
                       doc="relaxation rate alpha (1 + eta rho): denser crowds adapt faster"))
register_effect(Effect("anticipation", ("ell",), _anticipation, ("grad_rho",), units={"ell": "m"}, init={"ell": 0.1},
                       plausible={"ell": (0.05, 3.0)},
                       doc="target speed v_e(rho + ell v0.grad rho): walkers slow for density ahead"))
register_effect(Effect("wall_slowdown", ("wall_drop", "wall_width"), _wall_slowdown, ("wall_distance",),
                       units={"wall_drop": "1", "wall_width": "m"}, init={"wall_drop": 0.1, "wall_width": 0.3},
                       plausible={"wall_drop": (0.01, 0.9), "wall_width": (0.05, 1.0)},
                       doc="target speed v_e (1 - wall_drop exp(-d / wall_width)), d the distance to the nearest wall"))
register_effect(Effect("speed_memory", ("memory",), _speed_memory, ("start_anomaly",), units={"memory": "1"},
                       init={"memory": 0.3}, plausible={"memory": (0.01, 1.0)},
                       doc="target speed v_e(rho) v0 + memory (v(t0).v0 - v_e(rho(t0))) v0: the start state's departure "
                           "from the diagram along the walking direction persists at each place (a slow drift of the walkers' speed that the "
                           "diagram does not follow; simulation only)"))
register_effect(Effect("linear_drag", ("drag",), _linear_drag, units={"drag": "1/s"}, init={"drag": 0.1}, plausible={"drag": (0.01, 3.0)},
                       doc="S = -drag v"))


