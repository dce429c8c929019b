"""Effects outside every library entry, for the simulator only: what the diagnosis must call
"outside the library" rather than explain with a library effect (issue 17, item 5).

Each entry of a scenario's ``unmodelled: [{name: ..., ...}]`` adds a source to the conservative
right-hand side of the solver, U = (rho, rho vx, rho vy), at the stage time t:

timed_slow_zone: the desired velocity v0 is scaled by s = 1 - (1 - factor) B(x, y) T(t) inside a
                 box B from t_on to t_off (an announcement, a queue that forms and clears). With the
                 relaxation drive alpha (v_e(rho) v0 - v), the change is
                 d(rho v)/dt += rho alpha (s - 1) v_e(rho) v0.
source:          people appear at q = rate B(x, y) T(t) (density per second: a side door, a stair),
                 with the local velocity, so rho_t gains q and v is not changed:
                 d(rho, rho vx, rho vy)/dt += q (1, vx, vy).
sink:            people leave at q = -rate rho B(x, y) T(t) (1/s: a side exit), with the local
                 velocity, so the density stays positive.

B is the tanh-edged box of :func:`smooth_box` (edge width ``edge``, m) and T the tanh-ramped
window of :func:`smooth_window` (ramp ``ramp``, s; ``times: null`` is always on), so the solution
stays resolved. No model of the library has any of them: the PINN never sees these terms.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry

__all__ = ["UNMODELLED", "Forcing", "smooth_box", "smooth_window", "unmodelled_forcing"]

UNMODELLED = Registry("data.unmodelled entry")


def smooth_box(x, y, box, edge: float):
    """1 inside [[xa, xb], [ya, yb]], 0 outside, tanh edges of width ``edge`` (m)."""
    (xa, xb), (ya, yb) = box
    return 0.25 * (1 + torch.tanh((x - xa) / edge)) * (1 - torch.tanh((x - xb) / edge)) \
        * 0.25 * (1 + torch.tanh((y - ya) / edge)) * (1 - torch.tanh((y - yb) / edge))


def smooth_window(t: float, times, ramp: float) -> float:
    """1 in [t_on, t_off], 0 outside, tanh ramps of width ``ramp`` (s); ``times`` None: always 1."""
    if times is None:
        return 1.0
    t_on, t_off = times
    return 0.25 * (1 + math.tanh((t - t_on) / ramp)) * (1 - math.tanh((t - t_off) / ramp))


def _box(box, where: str):
    try:
        (xa, xb), (ya, yb) = [[float(v) for v in side] for side in box]
    except (TypeError, ValueError):
        raise ConfigError(f"{where}.box must be [[xa, xb], [ya, yb]] in metres, got {box!r}") from None
    if not (xa < xb and ya < yb):
        raise ConfigError(f"{where}.box must have xa < xb and ya < yb, got {box!r}")
    return (xa, xb), (ya, yb)


def _times(times, where: str):
    if times is None:
        return None
    try:
        t_on, t_off = (float(v) for v in times)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}.times must be [t_on, t_off] in seconds or null (always on), got {times!r}") from None
    if not t_on < t_off:
        raise ConfigError(f"{where}.times must have t_on < t_off, got {times!r}")
    return t_on, t_off


def _positive(value, field: str, where: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{where}.{field} must be a positive number, got {value!r}")
    return v


class Forcing(ABC):
    """One unmodelled entry: the smooth box and window, and the source it adds (see the module)."""

    def __init__(self, box, times=None, edge: float = 0.5, ramp: float = 0.2, where: str = "data.unmodelled"):
        self.box, self.times = _box(box, where), _times(times, where)
        self.edge, self.ramp = _positive(edge, "edge", where), _positive(ramp, "ramp", where)

    def weight(self, t: float, X, Y):
        """B(x, y) T(t) on the cell centres."""
        return smooth_box(X, Y, self.box, self.edge) * smooth_window(t, self.times, self.ramp)

    @abstractmethod
    def __call__(self, t: float, W, X, Y, target, alpha: float):
        """d U / dt of this entry: W the primitive state (3, ny, nx), target v_e(rho) v0 (2, ny, nx)."""

    def describe(self) -> dict:
        return {"box": [list(s) for s in self.box], "times": list(self.times) if self.times else None}


@UNMODELLED.register("timed_slow_zone")
class TimedSlowZone(Forcing):
    def __init__(self, box, factor, times=None, edge=0.5, ramp=0.2, where="data.unmodelled"):
        super().__init__(box, times, edge, ramp, where)
        self.factor = float(factor)
        if not 0 < self.factor <= 1:
            raise ConfigError(f"{where}.factor must be in (0, 1] (the share of v0 kept in the zone), got {factor!r}")

    def __call__(self, t, W, X, Y, target, alpha):
        s_minus_1 = -(1 - self.factor) * self.weight(t, X, Y)
        mom = W[0] * alpha * s_minus_1 * target
        return torch.cat([torch.zeros_like(W[:1]), mom])

    def describe(self):
        return {"name": "timed_slow_zone", "factor": self.factor, **super().describe()}


@UNMODELLED.register("source")
class Source(Forcing):
    def __init__(self, box, rate, times=None, edge=0.5, ramp=0.2, where="data.unmodelled"):
        super().__init__(box, times, edge, ramp, where)
        self.rate = _positive(rate, "rate", where)

    def mass_rate(self, t, W, X, Y):
        return self.rate * self.weight(t, X, Y)

    def __call__(self, t, W, X, Y, target, alpha):
        q = self.mass_rate(t, W, X, Y)
        return torch.stack([q, q * W[1], q * W[2]])

    def describe(self):
        return {"name": "source", "rate": self.rate, **super().describe()}


@UNMODELLED.register("sink")
class Sink(Source):
    def mass_rate(self, t, W, X, Y):
        return -self.rate * W[0] * self.weight(t, X, Y)

    def describe(self):
        return {**super().describe(), "name": "sink"}


class _Sum:
    """The solver's forcing: the sum of the entries' sources."""

    def __init__(self, entries):
        self.entries = entries

    def __call__(self, t, W, X, Y, target, alpha):
        return sum(e(t, W, X, Y, target, alpha) for e in self.entries)

    def describe(self) -> list[dict]:
        return [e.describe() for e in self.entries]


def unmodelled_forcing(entries) -> _Sum | None:
    """The solver's ``forcing`` for a scenario's ``unmodelled`` list, or None when it is empty."""
    if not entries:
        return None
    if not isinstance(entries, (list, tuple)):
        raise ConfigError(f"data.unmodelled must be a list of {{name: ..., ...}} entries, got {entries!r}")
    built = []
    for i, entry in enumerate(entries):
        where = f"data.unmodelled[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where} must be a mapping {{name: {'|'.join(UNMODELLED.names())}, ...}}, got {entry!r}")
        built.append(UNMODELLED.build(dict(entry), where=where))
    return _Sum(built)
