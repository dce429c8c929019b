"""Finite-volume forward solver for the conservative form of the crowd model.

    U = (rho, rho vx, rho vy),   U_t + F(U)_x + G(U)_y = (0, rho S)

with S the velocity source of :class:`crowd_pinn.model.physics.CrowdModel` (relaxation and effects, the
same code the PINN residual uses; the effects read grad rho and lap v from central differences
over the ghost-padded grid, and an effect of the start state its departure from the diagram,
taken when a run starts). A declared pressure law p(rho) enters the momentum fluxes instead,
F = (rho vx, rho vx^2 + p, rho vx vy). Space: MUSCL reconstruction of the primitive variables
(rho, vx, vy) with a slope limiter, Rusanov (local Lax–Friedrichs) fluxes with the wave speed
|v_n| + sqrt(p'(rho)) (|v_n| without pressure).
Time: the three-stage SSP Runge–Kutta scheme of Shu and Osher with a CFL-adaptive step.
First-order mode (``first_order=True``, the LWR model rho_t + div(rho v_e(rho) v0) = 0, e.g.
Weidmann's): the velocity is v_e(rho) v0 in every cell and ghost cell, only the mass equation
evolves, and the Rusanov speed is the LWR characteristic speed |q'(rho)|.
Capacity (``capacity={side: J}``): the outward mass flux through each face of that side is
capped at J (the solver's units, rho m/s; J persons/(m s) over rho_max): a constricted exit.
Boundaries: each side's kind (model/boundaries.py) fills its ghost cells: ``wall`` (mirror:
zero normal flux, reflecting), ``open`` (zero gradient: transmissive), ``inflow`` (the measured
state of a BoundarySeries at the stage's time, linear in time). Obstacles are cells masked as walls; next to them the effects see a
zero gradient. A diffusive effect (viscosity mu lap v) bounds the explicit step by dx^2 / mu.
Derivatives: every parameter (``params``, the model's v_max and rho_jam, a capacity) may be a
:class:`~crowd_pinn.solver.tangents.Dual` carrying P tangent directions. Everything a step does is
then differentiated in all P at once, the adaptive step size and the stage times included (the
step is a piecewise smooth function of the state, and the last step of each snapshot interval
ends on the snapshot's time exactly), and :attr:`Solution.tangents` holds the derivatives of the
snapshots, (P, n_times, 3, ny, nx).
"""
from __future__ import annotations

import numbers
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.solver.tangents import Dual, primal_of, tangent_of
from crowd_pinn.model import BOUNDARY_KINDS, RHO_FLOOR, SIDES, CrowdModel, equilibrium_speed, get_boundary, get_effect, \
    inside_boxes, side_axis

__all__ = ["RHO_TINY", "FiniteVolumeSolver", "Grid", "Solution", "refinement_difference", "restrict"]

RHO_TINY = 1e-10


@dataclass
class Grid:
    """Cell-centred grid on [x0, x1] x [y0, y1] with nx x ny cells; arrays are (ny, nx)."""

    x: tuple[float, float]
    y: tuple[float, float]
    nx: int
    ny: int

    @property
    def dx(self) -> float:
        return (self.x[1] - self.x[0]) / self.nx

    @property
    def dy(self) -> float:
        return (self.y[1] - self.y[0]) / self.ny

    def centres(self):
        xc = self.x[0] + (np.arange(self.nx) + 0.5) * self.dx
        yc = self.y[0] + (np.arange(self.ny) + 0.5) * self.dy
        X, Y = np.meshgrid(xc, yc)  # (ny, nx)
        return X, Y

    def solid_mask(self, obstacles) -> np.ndarray:
        X, Y = self.centres()
        return inside_boxes(X, Y, obstacles)

    def wall_distance(self, boundaries: dict, solid: np.ndarray) -> np.ndarray:
        """(ny, nx) distance from each cell centre to the nearest wall: the faces of the solid
        cells and of the sides of kind ``wall`` (a ghost row of solid cells beyond each).
        The nearest solid cell comes from scipy's Euclidean distance transform; the distance
        is then to that cell's box, so a wall face next to a cell is half a cell away."""
        from scipy.ndimage import distance_transform_edt

        walls = {side: boundaries.get(side) == "wall" for side in SIDES}
        fluid = np.pad(~solid, 1, constant_values=True)
        fluid[:, 0], fluid[:, -1] = not walls["x_min"], not walls["x_max"]
        fluid[0, :] &= not walls["y_min"]
        fluid[-1, :] &= not walls["y_max"]
        if fluid.all():
            return np.full(solid.shape, np.inf)
        _, (jj, ii) = distance_transform_edt(fluid, sampling=(self.dy, self.dx), return_indices=True)
        near_j, near_i = jj[1:-1, 1:-1] - 1, ii[1:-1, 1:-1] - 1  # the nearest solid cell, real indices
        gap_x = np.maximum(np.abs(np.arange(self.nx)[None, :] - near_i) * self.dx - 0.5 * self.dx, 0.0)
        gap_y = np.maximum(np.abs(np.arange(self.ny)[:, None] - near_j) * self.dy - 0.5 * self.dy, 0.0)
        return np.where(solid, 0.0, np.hypot(gap_x, gap_y))


@dataclass
class Solution:
    """Snapshots of (rho, vx, vy) at ``times``: array (n_times, 3, ny, nx), float64."""

    grid: Grid
    times: np.ndarray
    states: np.ndarray
    solid: np.ndarray
    rho_min: float
    rho_max: float
    steps: int
    outflow: np.ndarray  # cumulative mass that left through the domain sides, at each snapshot
    warnings: list[str] = field(default_factory=list)
    tangents: np.ndarray | None = None  # (P, n_times, 3, ny, nx): d states / d (each Dual direction), or None

    def mass(self) -> np.ndarray:
        return (self.states[:, 0] * ~self.solid).sum(axis=(1, 2)) * self.grid.dx * self.grid.dy

    def sample(self, t, x, y) -> np.ndarray:
        """(rho, vx, vy) at scattered points: bilinear in space, linear in time. Returns (N, 3)."""
        g = self.grid
        t = np.asarray(t, float)
        fi = np.clip((x - g.x[0]) / g.dx - 0.5, 0, g.nx - 1)
        fj = np.clip((y - g.y[0]) / g.dy - 0.5, 0, g.ny - 1)
        i0 = np.minimum(np.floor(fi).astype(int), g.nx - 2)
        j0 = np.minimum(np.floor(fj).astype(int), g.ny - 2)
        wx, wy = fi - i0, fj - j0
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        wt = np.clip((t - self.times[k]) / (self.times[k + 1] - self.times[k]), 0, 1)
        out = 0.0
        for dk, at in ((0, 1 - wt), (1, wt)):
            S = lambda j, i: self.states[k + dk, :, j, i]  # (N, 3)
            v = ((1 - wx) * (1 - wy))[:, None] * S(j0, i0) + (wx * (1 - wy))[:, None] * S(j0, i0 + 1) \
                + ((1 - wx) * wy)[:, None] * S(j0 + 1, i0) + (wx * wy)[:, None] * S(j0 + 1, i0 + 1)
            out = out + at[:, None] * v
        return out


def _limited_slope(d_minus, d_plus, limiter: str):
    if limiter == "minmod":
        return torch.where(d_minus * d_plus > 0, torch.sign(d_minus) * torch.minimum(d_minus.abs(), d_plus.abs()),
                           torch.zeros_like(d_minus))
    if limiter == "vanleer":
        prod = d_minus * d_plus
        return torch.where(prod > 0, 2 * prod / (d_minus + d_plus + 1e-300), torch.zeros_like(d_minus))
    if limiter == "none":  # unlimited central slope: second order for smooth data, oscillates at jumps
        return 0.5 * (d_minus + d_plus)
    raise ConfigError(f"unknown limiter '{limiter}'; valid limiters: minmod, vanleer, none")


class FiniteVolumeSolver:
    """Second-order MUSCL / Rusanov / SSP-RK3 solver on a :class:`Grid`.

    ``params`` maps parameter names (alpha, c, effect parameters) to floats.
    """

    def __init__(self, model: CrowdModel, grid: Grid, params: dict, boundaries: dict,
                 obstacles=None, cfl: float = 0.4, limiter: str = "vanleer", series: dict | None = None,
                 first_order: bool = False, capacity: dict | None = None, forcing=None):
        for side in SIDES:
            if boundaries.get(side) not in BOUNDARY_KINDS.names():
                raise ConfigError(f"boundary '{side}' must be one of {', '.join(BOUNDARY_KINDS.names())}, "
                                 f"got {boundaries.get(side)!r}")
        self.model, self.grid, self.boundaries = model, grid, dict(boundaries)
        self.series = self.side_series(series or {})
        self.series_at = {side: self.ghost_positions(side) for side in self.series}
        # each series sampled once at its side's ghost positions: (times, (T, 3, L)); a stage then
        # only interpolates in time, differentiably in the stage's time
        tables = {side: np.stack([np.stack([np.interp(self.series_at[side], s.s, v[c]) for c in range(3)]) for v in s.values])
                  for side, s in self.series.items()}
        self.series_table = {side: (self.series[side].times, torch.as_tensor(table)) for side, table in tables.items()}
        # the given states sit in the ghost cells, so they enter the CFL bound: per side and sample,
        # the fastest state along the side, |vx|/dx + |vy|/dy (series_speed reads the samples around t)
        self.series_speeds = {side: (self.series[side].times,
                                     (np.abs(table[:, 1]) / grid.dx + np.abs(table[:, 2]) / grid.dy).max(axis=1))
                              for side, table in tables.items()}
        self.time = 0.0  # of the stage being evaluated (a measured boundary state depends on it)
        self.params = {k: torch.tensor(float(v), dtype=torch.float64) if isinstance(v, numbers.Real) else v
                       for k, v in params.items()}
        missing = [k for k in model.parameter_names if k not in self.params]
        if missing:
            raise ConfigError(f"the solver needs a value for {', '.join(missing)} (the declared effects' parameters)")
        self.cfl, self.limiter = float(cfl), limiter
        self.pressure_of = model.pressure_law(self.params)  # rho -> (p, p'), or None
        self.diffusivity = sum(get_effect(e).diffusivity({**model.fixed(), **self.params}) for e in model.effects
                               if get_effect(e).diffusivity is not None)
        self.solid_np = grid.solid_mask(obstacles)
        self.solid = torch.as_tensor(self.solid_np)
        X, Y = grid.centres()
        self.X, self.Y = torch.as_tensor(X), torch.as_tensor(Y)
        # faces touching a solid cell (interior obstacles): mirrored states; a cell with a solid
        # neighbour along an axis reconstructs first order along that axis (only: a wall above a
        # cell does not blur the flow along it)
        s = torch.nn.functional.pad(self.solid[None, None].double(), (1, 1, 1, 1), value=0.0)[0, 0] > 0
        self.solid_padded = s  # one fluid cell around the grid (fields() reads the neighbours' solidity)
        self.near_solid = [(s[1:-1, :-2] | s[1:-1, 2:]) & ~self.solid, (s[:-2, 1:-1] | s[2:, 1:-1]) & ~self.solid]
        self.has_obstacles = bool(self.solid_np.any())
        self.solid_faces = [self.solid_face_masks(axis) for axis in (0, 1)] if self.has_obstacles else None
        # first order (LWR): v = v_e(rho) v0 everywhere, ghost cells included (direction padded by
        # its edge values); only the mass equation evolves
        self.first_order = bool(first_order)
        # simulator-only sources (data/unmodelled.py): forcing(t, W, X, Y, v_e(rho) v0, alpha) -> dU/dt
        if forcing is not None and self.first_order:
            raise ConfigError("a forcing acts on the second-order model; the first-order mode has none")
        self.forcing = forcing
        # exit capacity: {side: the largest outward mass flux through that side, rho m/s per metre}
        self.capacity = {side: float(v) if isinstance(v, numbers.Real) else v for side, v in (capacity or {}).items()}
        for side, cap in self.capacity.items():
            if side not in SIDES or not cap > 0:
                raise ConfigError(f"capacity needs a side ({', '.join(SIDES)}) and a positive flux, got {side}: {cap}")
        # distance to the nearest wall, for effects of the geometry (model/effects.py: wall_slowdown)
        self.wall_distance = torch.as_tensor(grid.wall_distance(self.boundaries, self.solid_np)) \
            if model.needs("wall_distance") else None
        d = model.direction(self.X, self.Y)
        self.direction_padded = torch.nn.functional.pad(torch.stack(d)[None], (2, 2, 2, 2), mode="replicate")[0]
        self.start_anomaly = None  # (A_x, A_y) of the state a run starts from (remember_start)

    def remember_start(self, W: torch.Tensor) -> None:
        """Keep the start state's departure from the diagram along the walking direction,
        A = (v.v0 - v_e(rho)) v0 (zero in solid cells), for the effects that read it
        (speed_memory); nothing when none does."""
        if not self.model.needs("start_anomaly"):
            return
        direction = self.direction_padded[:, 2:-2, 2:-2]
        speed = equilibrium_speed(W[0], self.params["c"], self.model.v_max, self.model.rho_jam)
        along = W[1] * direction[0] + W[2] * direction[1] - speed  # v0 is a unit vector
        A = torch.stack([along * direction[0], along * direction[1]])
        A = torch.where(self.solid[None], torch.zeros_like(A), A)
        self.start_anomaly = (A[0], A[1])

    # ------------------------------------------------------------ ghost cells
    def side_series(self, series: dict) -> dict:
        """{side: BoundarySeries} for every side whose kind is fed by a measured series."""
        out = {}
        for side in SIDES:
            if not get_boundary(self.boundaries[side]).needs_series:
                continue
            if side not in series:
                raise ConfigError(f"boundary '{side}' is '{self.boundaries[side]}', which needs a measured series "
                                 f"for that side (series={{'{side}': BoundarySeries(...)}})")
            out[side] = series[side]
        return out

    def ghost_positions(self, side: str) -> np.ndarray:
        """Where along ``side`` its ghost cells sit: the y centres on an x side; on a y side the x
        centres of the x-padded rows (pad fills the y ghosts after the x ghosts, corners included)."""
        g = self.grid
        if side_axis(side) == 0:
            return g.y[0] + (np.arange(g.ny) + 0.5) * g.dy
        return g.x[0] + (np.arange(-2, g.nx + 2) + 0.5) * g.dx

    def given_state(self, side: str, dtype) -> torch.Tensor | None:
        """The measured state along ``side`` at the current stage time, at its ghost positions:
        linear between samples, held beyond them (BoundarySeries.at)."""
        if side not in self.series:
            return None
        times, table = self.series_table[side]
        k = sample_before(times, float(self.time))
        if k + 1 == len(times):
            return table[k].to(dtype)
        w = (self.time - times[k]) / (times[k + 1] - times[k])
        w = float(np.clip(w, 0.0, 1.0)) if isinstance(w, numbers.Real) else w.clamp(0.0, 1.0)
        return ((1 - w) * table[k] + w * table[k + 1]).to(dtype)

    def series_speed(self, t: float) -> float:
        """The fastest given boundary state over the samples that a step from ``t`` can read: the
        one at or before t and the next two (a step is far shorter than a sample interval; the
        stage states are linear between samples, so their speed is at most the samples')."""
        fastest = 0.0
        for times, speeds in self.series_speeds.values():
            k = sample_before(times, t)
            fastest = max(fastest, float(speeds[k:k + 3].max()))
        return fastest

    def pad(self, W: torch.Tensor) -> torch.Tensor:
        """Primitive W (3, ny, nx) -> (3, ny+4, nx+4) with two ghost layers per side, each from its
        boundary kind (model/boundaries.py): x sides first, then y sides over the padded rows."""
        W = torch.cat([self.ghost_layers(W, "x_min"), W, self.ghost_layers(W, "x_max")], dim=2)
        return torch.cat([self.ghost_layers(W, "y_min"), W, self.ghost_layers(W, "y_max")], dim=1)

    def ghost_layers(self, W: torch.Tensor, side: str) -> torch.Tensor:
        """The two ghost layers beyond ``side``, in array order, from the kind's ``ghost`` operator
        (which sees the two real layers ordered inward and returns its layers ordered outward)."""
        axis = side_axis(side)
        dim = 2 if axis == 0 else 1
        at_max = side.endswith("max")
        inward = W.narrow(dim, W.shape[dim] - 2, 2).flip(dim) if at_max else W.narrow(dim, 0, 2)
        strip = inward.transpose(1, 2) if dim == 2 else inward  # the normal direction on dim 1
        ghost = get_boundary(self.boundaries[side]).ghost(strip, 1 + axis, self.given_state(side, W.dtype))
        ghost = ghost.transpose(1, 2) if dim == 2 else ghost
        return ghost if at_max else ghost.flip(dim)

    @staticmethod
    def primitive(U):
        rho = U[0]
        safe = rho.clamp_min(RHO_TINY)
        return torch.stack([rho, U[1] / safe, U[2] / safe])

    @staticmethod
    def conservative(W):
        return torch.stack([W[0], W[0] * W[1], W[0] * W[2]])

    # ------------------------------------------------------------ fluxes
    def _face_flux(self, WL, WR, axis: int):
        """Rusanov flux across faces normal to ``axis`` from left/right primitive states."""
        n = 1 + axis
        UL, UR = self.conservative(WL), self.conservative(WR)
        FL = UL * WL[n]
        FR = UR * WR[n]
        law = self.pressure_of(WL[0]) if self.pressure_of is not None else None
        if self.first_order:  # the LWR characteristic speed q'(rho) = (v_e + rho v_e') v0_n bounds |v_n| too
            s = torch.maximum(self.lwr_speed(WL, n), self.lwr_speed(WR, n))
        elif law is None:
            s = torch.maximum(WL[n].abs(), WR[n].abs())
        else:
            pl, al = law
            pr, ar = self.pressure_of(WR[0])
            FL = torch.cat([FL[:n], (FL[n] + pl)[None], FL[n + 1:]])  # p in the normal momentum flux
            FR = torch.cat([FR[:n], (FR[n] + pr)[None], FR[n + 1:]])
            s = torch.maximum(WL[n].abs() + al.clamp_min(0).sqrt(), WR[n].abs() + ar.clamp_min(0).sqrt())
        return 0.5 * (FL + FR) - 0.5 * s * (UR - UL)

    def lwr_speed(self, W, n: int):
        """A bound on |q'(rho)| along component n for q = rho v_e(rho) v0_n: q' = (v_e + rho v_e') v0_n
        with v_e' = -v_max c exp(-c (1 - rho) / rho) / rho^2 and |v0_n| <= 1 (negative in a jam:
        waves run upstream)."""
        rho = W[0].clamp(RHO_FLOOR, 1.0)
        c = self.params["c"]
        decay = torch.exp(-c * (1.0 - rho) / rho)
        ve = self.model.v_max * (1.0 - decay)
        slope = -self.model.v_max * c * decay / rho
        return torch.maximum((ve + slope).abs(), W[n].abs())

    def _directional(self, Wp, axis: int):
        """-(F_{i+1/2} - F_{i-1/2}) / h along one axis. Wp is padded (3, ny+4, nx+4).

        Along the axis there are N real cells (padded indices 2..N+1). Limited slopes are needed on
        cells 1..N+2 (``centre``); face f lies between centre cells f and f+1, f = 0..N.
        """
        Wa, dim = (Wp[:, 2:-2, :], 2) if axis == 0 else (Wp[:, :, 2:-2], 1)
        N = Wa.shape[dim] - 4
        d = torch.diff(Wa, dim=dim)
        slope = _limited_slope(d.narrow(dim, 0, N + 2), d.narrow(dim, 1, N + 2), self.limiter)
        if self.has_obstacles:
            first_order = self.solid_faces[axis]["first_order"]
            slope = torch.where(first_order.narrow(dim - 1, 1, N + 2)[None], torch.zeros_like(slope), slope)
        centre = Wa.narrow(dim, 1, N + 2)
        WL = (centre + 0.5 * slope).narrow(dim, 0, N + 1)
        WR = (centre - 0.5 * slope).narrow(dim, 1, N + 1)
        F = self._face_flux(WL, WR, axis)
        if self.has_obstacles:
            F = self._solid_faces(F, centre, axis, dim)
        F = self.limit_capacity(F, axis, dim, N)
        h = self.grid.dx if axis == 0 else self.grid.dy
        face = self.grid.dy if axis == 0 else self.grid.dx  # length of a face normal to this axis
        # net mass outflow rate through the two domain sides normal to this axis
        self._outflow = self._outflow + face * float(F[0].narrow(dim - 1, N, 1).sum() - F[0].narrow(dim - 1, 0, 1).sum())
        return -(F.narrow(dim, 1, N) - F.narrow(dim, 0, N)) / h

    def limit_capacity(self, F, axis: int, dim: int, N: int):
        """Scale each boundary face's fluxes so that the outward mass flux through a side with a
        capacity stays at most that capacity (a constricted exit passes at most J persons/(m s))."""
        for side, cap in self.capacity.items():
            if side_axis(side) != axis:
                continue
            at_max = side.endswith("max")
            k = N if at_max else 0
            face_flux = F.narrow(dim, k, 1)
            outward = face_flux[0] if at_max else -face_flux[0]
            scale = torch.where(outward > cap, cap / outward.clamp_min(1e-300), torch.ones_like(outward))
            F = torch.cat([F.narrow(dim, 0, k), face_flux * scale[None], F.narrow(dim, k + 1, F.shape[dim] - k - 1)], dim=dim)
        return F

    def solid_face_masks(self, axis: int) -> dict:
        """The faces normal to ``axis`` (domain edges included) with a solid cell on the left
        only, on the right only, and on both sides; and the slope masks of :meth:`_directional`
        (cells next to a solid cell along the axis: first order), computed once."""
        dim = 2 if axis == 0 else 1
        padw = (1, 1, 0, 0) if axis == 0 else (0, 0, 1, 1)
        sp = torch.nn.functional.pad(self.solid[None].double(), padw)[0] > 0  # one extra cell per side
        m = sp.shape[dim - 1]
        sL, sR = sp.narrow(dim - 1, 0, m - 1), sp.narrow(dim - 1, 1, m - 1)
        slope_pad = (2, 2, 0, 0) if axis == 0 else (0, 0, 2, 2)
        near = torch.nn.functional.pad(self.near_solid[axis][None].double(), slope_pad)[0] > 0
        interior_mixed = (sL ^ sR).narrow(dim - 1, 1, m - 3)  # a fluid cell beside a solid one
        masks = {"left": (sL & ~sR)[None], "right": (sR & ~sL)[None], "both": (sL & sR)[None],
                 "any": (sL | sR)[None], "mixed": bool(interior_mixed.any()), "first_order": near}
        masks["lines"] = {k: full_lines(masks[k][0], dim - 1) for k in ("left", "right", "both")}
        return masks

    def _solid_faces(self, F, centre, axis, dim):
        """Replace fluxes on faces touching solid cells with reflecting-wall (mirror) fluxes.
        Along an axis where no fluid cell borders a solid one (rows of wall cells spanning the
        domain, seen along x) every face of a solid cell is zeroed: the fluid cells see no
        change, and a mirror flux at a domain edge carries no mass either."""
        masks = self.solid_faces[axis]
        if not masks["mixed"]:
            return torch.where(masks["any"], torch.zeros_like(F), F)
        m = masks["both"].shape[dim] + 1  # cells with one extra per side
        Wc = centre.narrow(dim, 1, centre.shape[dim] - 2)  # real cells (3, ..)
        Wpad = torch.cat([Wc.narrow(dim, 0, 1), Wc, Wc.narrow(dim, Wc.shape[dim] - 1, 1)], dim=dim)
        WLc, WRc = Wpad.narrow(dim, 0, m - 1), Wpad.narrow(dim, 1, m - 1)
        lines = masks["lines"]
        if all(v is not None for v in lines.values()):  # whole lines of faces (a strip's separator row):
            # the mirror fluxes on those lines only, not on every face
            left, right = lines["left"], lines["right"]
            F = F.index_copy(dim, left, self.wall_flux(WRc.index_select(dim, left), axis, solid_left=True))
            F = F.index_copy(dim, right, self.wall_flux(WLc.index_select(dim, right), axis, solid_left=False))
            both = lines["both"]
            return F.index_copy(dim, both, torch.zeros_like(F.index_select(dim, both))) if len(both) else F
        F_leftsolid = self.wall_flux(WRc, axis, solid_left=True)
        F_rightsolid = self.wall_flux(WLc, axis, solid_left=False)
        Fw = torch.where(masks["left"], F_leftsolid, F)
        Fw = torch.where(masks["right"], F_rightsolid, Fw)
        return torch.where(masks["both"], torch.zeros_like(Fw), Fw)

    def wall_flux(self, W, axis: int, solid_left: bool):
        """The Rusanov flux between the fluid state W and its mirror image across a wall face
        (:meth:`_face_flux` of (mirror, W) or (W, mirror)), in closed form: the mass and tangential
        fluxes cancel exactly, and the normal momentum flux is rho v_n^2 + p -+ s rho v_n (the
        wall on the left: -), with s the Rusanov speed of W (the mirror has the same). The same
        numbers as the general flux to the last bit (the cancelled terms are exact), for a fifth
        of its operations."""
        n = 1 + axis
        rho, vn = W[0], W[n]
        momentum = rho * vn
        law = self.pressure_of(rho) if self.pressure_of is not None else None
        if self.first_order:
            s = self.lwr_speed(W, n)
        elif law is None:
            s = vn.abs()
        else:
            s = vn.abs() + law[1].clamp_min(0).sqrt()
        normal = momentum * vn if law is None else momentum * vn + law[0]
        normal = normal - s * momentum if solid_left else normal + s * momentum
        zero = torch.zeros_like(primal_of(rho))
        return torch.stack([zero, normal, zero] if n == 1 else [zero, zero, normal])

    def state(self, U: torch.Tensor) -> torch.Tensor:
        """Primitive (rho, vx, vy) of U; in first-order mode the velocity is v_e(rho) v0."""
        W = self.primitive(U)
        return self.equilibrium(W, self.direction_padded[:, 2:-2, 2:-2]) if self.first_order else W

    def equilibrium(self, W: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
        speed = equilibrium_speed(W[0], self.params["c"], self.model.v_max, self.model.rho_jam)
        return torch.stack([W[0], speed * direction[0], speed * direction[1]])

    def rhs(self, U: torch.Tensor) -> torch.Tensor:
        self._outflow = 0.0
        W = self.state(U)
        Wp = self.pad(W)
        if self.first_order:  # the ghost cells' velocity follows their density too
            Wp = self.equilibrium(Wp, self.direction_padded)
        dU = self._directional(Wp, 0) + self._directional(Wp, 1)
        if self.first_order:
            dU = torch.cat([dU[:1], torch.zeros_like(dU[1:])])
            return torch.where(self.solid[None], torch.zeros_like(dU), dU)
        sx, sy = self.model.source(self.fields(W, Wp), self.params, skip_pressure=True)
        src = torch.stack([torch.zeros_like(sx), W[0] * sx, W[0] * sy])
        out = dU + src
        if self.forcing is not None:
            target = self.equilibrium(W, self.direction_padded[:, 2:-2, 2:-2])[1:]
            out = out + self.forcing(float(self.time), W, self.X, self.Y, target, float(self.params["alpha"]))
        return torch.where(self.solid[None], torch.zeros_like(out), out)

    def fields(self, W, Wp):
        """The effects' view of the grid state: central differences over the ghost-padded state,
        with solid neighbours replaced by the cell itself (zero gradient next to obstacles)."""
        m = self.model
        c = Wp[:, 1:-1, 1:-1]  # one ghost layer around the real cells
        E, Wn, N, S = c[:, 1:-1, 2:], c[:, 1:-1, :-2], c[:, 2:, 1:-1], c[:, :-2, 1:-1]
        if self.has_obstacles:  # a solid neighbour reads as the cell itself
            solid = self.solid_padded
            E = torch.where(solid[1:-1, 2:][None], W, E)
            Wn = torch.where(solid[1:-1, :-2][None], W, Wn)
            N = torch.where(solid[2:, 1:-1][None], W, N)
            S = torch.where(solid[:-2, 1:-1][None], W, S)
        g = self.grid
        kw = {}
        if m.needs("grad_rho"):
            kw["rho_x"] = (E[0] - Wn[0]) / (2 * g.dx)
            kw["rho_y"] = (N[0] - S[0]) / (2 * g.dy)
        if m.needs("lap_v"):
            lap = (E[1:] - 2 * W[1:] + Wn[1:]) / g.dx ** 2 + (N[1:] - 2 * W[1:] + S[1:]) / g.dy ** 2
            kw["lap_vx"], kw["lap_vy"] = lap[0], lap[1]
        if self.wall_distance is not None:
            kw["wall_distance"] = self.wall_distance
        if self.start_anomaly is not None:
            kw["start_anomaly"] = self.start_anomaly
        return m.fields(W[0], W[1], W[2], self.X, self.Y, self.params, **kw)

    def stable_dt(self, U) -> torch.Tensor:
        """The largest stable step, a 0-d tensor: a function of the state and the parameters, so
        that a dual parameter differentiates it too. Each bound is chosen by its value."""
        W = self.state(U)
        vx, vy = W[1].abs(), W[2].abs()
        law = self.pressure_of(W[0]) if self.pressure_of is not None else None
        if self.first_order:
            vx, vy = self.lwr_speed(W, 1), self.lwr_speed(W, 2)
        elif law is not None:
            a = law[1].clamp_min(0).sqrt()
            vx, vy = vx + a, vy + a
        speed = (vx / self.grid.dx + vy / self.grid.dy).max()
        given = self.series_speed(float(self.time))
        if float(speed) < given:  # the fastest given boundary state bounds the step
            speed = torch.tensor(given, dtype=U.dtype, device=U.device)
        dt = self.cfl / speed.clamp_min(1e-8)
        if self.first_order:
            return dt
        # resolves the relaxation exp(-alpha t) (0.1/alpha at cfl 0.4)
        dt = smaller(dt, 0.25 * self.cfl / (self.params["alpha"] + 1e-12))
        if self.diffusivity > 0:
            dt = smaller(dt, self.cfl * 0.25 / (self.diffusivity * (1 / self.grid.dx ** 2 + 1 / self.grid.dy ** 2)))
        return dt

    def step(self, U, dt):
        """Shu–Osher SSP-RK3. Also accumulates the mass that left through the domain sides,
        with the scheme's own stage weights (1/6, 1/6, 2/3), so mass balances to round-off."""
        t0 = self.time
        U1 = U + dt * self.rhs(U)
        b0 = self._outflow
        self.time = t0 + dt  # the stages' times: t, t + dt, t + dt / 2
        U2 = 0.75 * U + 0.25 * (U1 + dt * self.rhs(U1))
        b1 = self._outflow
        self.time = t0 + 0.5 * dt
        out = U / 3.0 + 2.0 / 3.0 * (U2 + dt * self.rhs(U2))
        self.time = t0 + dt
        self.mass_out += float(dt) * (b0 + b1 + 4.0 * self._outflow) / 6.0
        return out

    def snapshot(self, U: torch.Tensor, snaps: list, tangents: list):
        """Append the primitive state of U (and its tangent, when U carries one)."""
        W = self.state(U)
        snaps.append(primal_of(W).detach().cpu().numpy().copy())
        tangent = tangent_of(W)
        tangents.append(None if tangent is None else tangent.detach().cpu().numpy().copy())

    def run(self, rho0, v0x, v0y, times) -> Solution:
        """Integrate from t = times[0] and return snapshots at every entry of ``times``.
        The initial fields are arrays or (dual) tensors."""
        times = np.asarray(times, float)
        device = self.solid.device  # the solver's: the default device when it was built
        W = torch.stack([a if isinstance(a, Dual) else torch.as_tensor(a, dtype=torch.float64, device=device)
                         for a in (rho0, v0x, v0y)])
        W = torch.where(self.solid[None], torch.zeros_like(W), W)
        self.remember_start(W)
        U = self.conservative(W)
        t, steps = torch.tensor(float(times[0]), dtype=torch.float64, device=device), 0
        self.time = t
        self.mass_out = 0.0
        snaps, tangents = [], []
        self.snapshot(U, snaps, tangents)
        outflow = [0.0]
        rmin, rmax = float(U[0][~self.solid].min()), float(U[0][~self.solid].max())
        for target in times[1:]:
            while float(t) < target - 1e-12:
                dt = last_or_stable(self.stable_dt(U), target - t)  # the last step ends on the snapshot's time
                U = self.step(U, dt)
                t = t + dt
                self.time = t
                steps += 1
                r = U[0][~self.solid]
                rmin, rmax = min(rmin, float(r.min())), max(rmax, float(r.max()))
                if not torch.isfinite(U).all():
                    raise FloatingPointError(f"solver state became non-finite at t = {float(t):.3f} s")
            self.snapshot(U, snaps, tangents)
            outflow.append(self.mass_out)
        carried = [t for t in tangents if t is not None]  # a state before the first step may carry none yet
        tangents = np.stack([np.zeros((len(carried[0]), *s.shape)) if t is None else t for s, t in zip(snaps, tangents)],
                            axis=1) if carried else None
        sol = Solution(self.grid, times, np.stack(snaps), self.solid_np, rmin, rmax, steps, np.array(outflow),
                       tangents=tangents)
        if rmin < 0.0 or rmax > 1.0:
            msg = (f"density left [0, 1] during the simulation (min {rmin:.3f}, max {rmax:.3f}): the model as "
                   f"written concentrates compressive data; shorten the horizon, smooth the initial data or "
                   f"declare a viscosity")
            sol.warnings.append(msg)
            warnings.warn(msg, stacklevel=2)
        return sol


def full_lines(mask: torch.Tensor, dim: int) -> torch.Tensor | None:
    """The indices along ``dim`` of the lines of ``mask`` (2-d) that are True from end to end,
    when the True entries are exactly those lines; else None."""
    whole = mask.all(dim=1 - dim)
    lines = torch.nonzero(whole).flatten()
    rebuilt = torch.zeros_like(mask)
    rebuilt.index_fill_(dim, lines, True)
    return lines if bool((rebuilt == mask).all()) else None


def sample_before(times: np.ndarray, t: float) -> int:
    """The index of the last sample at or before ``t`` (the first before the series, the last after it)."""
    return int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))


def last_or_stable(stable, remaining):
    """The step to take: the time left to the snapshot when the stable step reaches it (to a
    relative 1e-9, which also catches a stable step that divides the interval exactly), else the
    stable step. The remainder's tangent is minus the tangents of the steps before it, so the
    snapshot's time carries no derivative; taking the stable step on such a tie would give the
    snapshot time the derivative of the step size (a stable step of 0.01 s at alpha = 10 divides
    a 0.25 s slice: the fits that stalled there had a gradient of the wrong sign in alpha)."""
    return remaining if float(remaining) <= float(stable) * (1.0 + 1e-9) else stable


def smaller(a, b):
    """The smaller of two step sizes by value, as it is (a tensor keeps its derivative)."""
    return a if float(a) <= float(b) else b


# ---------------------------------------------------------------- refinement check
def restrict(states: np.ndarray) -> np.ndarray:
    """Average 2x2 blocks of a fine-grid array (..., 2ny, 2nx) onto the coarse grid (..., ny, nx)."""
    s = states
    return 0.25 * (s[..., 0::2, 0::2] + s[..., 1::2, 0::2] + s[..., 0::2, 1::2] + s[..., 1::2, 1::2])


def refinement_difference(coarse: Solution, fine: Solution) -> dict[str, float]:
    """RMS difference of rho, vx, vy between n and 2n cells over all snapshots (fluid cells)."""
    diff = coarse.states - restrict(fine.states)
    fluid = ~coarse.solid
    out = {}
    for k, name in enumerate(("rho", "vx", "vy")):
        out[name] = float(np.sqrt(np.mean(diff[:, k][:, fluid] ** 2)))
    return out
