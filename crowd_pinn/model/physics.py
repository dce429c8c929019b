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
Effects plug in through ``effects.EFFECTS``, boundary kinds through ``boundaries.BOUNDARY_KINDS``:
name-keyed registries.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.model.effects import EFFECTS, get_effect
from crowd_pinn.model.fields import Fields, equilibrium_speed

__all__ = ["BASE_PARAMETERS", "CrowdModel"]

BASE_PARAMETERS = ("alpha", "c")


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
    rho_jam: float = 1.0  # where v_e reaches 0, in units of the density scale (1: at rho_max)
    # (x, y) -> distance to the nearest wall (tensors), for effects of the geometry (wall_slowdown);
    # the solver measures it on its own grid instead
    wall_distance: Callable | None = None

    def __post_init__(self):
        self.effects = list(self.effects)
        for e in self.effects:  # KeyError: the caller names the config key (identify:, data.effects:)
            if e not in EFFECTS.names():
                raise KeyError(f"unknown effect '{e}'; valid names: {', '.join(EFFECTS.names())}")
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

    def fields(self, rho, vx, vy, x, y, params, rho_x=None, rho_y=None, lap_vx=None, lap_vy=None,
               wall_distance=None, start_anomaly=None) -> Fields:
        dx, dy = self.direction(x, y)
        ve = equilibrium_speed(rho, params["c"], self.v_max, self.rho_jam)
        if wall_distance is None and self.needs("wall_distance"):
            wall_distance = self.distance_to_walls(x, y)
        if start_anomaly is None and self.needs("start_anomaly"):
            named = ", ".join(e for e in self.effects if "start_anomaly" in get_effect(e).needs)
            raise ConfigError(f"effect {named} reads the start state's departure from the diagram, which only "
                              f"a simulation has (crowd-pinn-forecast, the loop on measured data, crowd-pinn-simulate); "
                              f"the PINN cannot fit it: leave it out of the PINN's effects and candidates")
        return Fields(rho, vx, vy, dx, dy, ve, rho_x, rho_y, lap_vx, lap_vy, self.v_max, wall_distance, start_anomaly)

    def distance_to_walls(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if self.wall_distance is None:
            raise ConfigError("an effect of the geometry (wall_slowdown) needs the model's wall_distance "
                             "(CrowdModel(..., wall_distance=f), f(x, y) -> distance to the nearest wall)")
        return torch.as_tensor(self.wall_distance(x, y), dtype=x.dtype, device=x.device)

    def effect_source(self, name: str, f: Fields, params):
        """(S_x, S_y) of one effect (whether declared or not: the diagnosis evaluates candidates)."""
        p = {**{k: float(v) for k, v in get_effect(name).constants.items()}, **self.fixed(), **params}
        return get_effect(name).source(f, p, lambda r: equilibrium_speed(r, params["c"], self.v_max, self.rho_jam))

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
        law = self.pressure_law(params)
        return None if law is None else law(rho)

    def pressure_law(self, params):
        """rho -> (p, p') summed over the declared pressure laws at fixed ``params``, or None when
        there is none (the solver evaluates it on every face of every stage: the parameter
        dictionaries are merged once, here)."""
        laws = [(get_effect(name).pressure, {**get_effect(name).constants, **self.fixed(), **params})
                for name in self.effects if get_effect(name).pressure is not None]
        if not laws:
            return None

        def summed(rho):
            out = None
            for law, p in laws:
                pp = law(rho, p)
                out = pp if out is None else (out[0] + pp[0], out[1] + pp[1])
            return out

        return summed


