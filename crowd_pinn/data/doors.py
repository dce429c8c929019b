"""Boundary data from door sensors: what a site's sensors at the entrance and exit lines see, and
nothing from inside the box.

A door sensor logs each crossing of its line: when, where along the line, in which direction,
and the crosser's velocity there. From the trajectories, a crossing of the line x = a by a
pedestrian between frames f and f + 1 (positions p_f, p_f+1 on either side of the line) is

    t_e = (f + lambda) / fps,  s_e = y_f + lambda (y_f+1 - y_f),  lambda = (a - x_f) / (x_f+1 - x_f),
    v_e = (p_f+1 - p_f) fps,   sign_e = sign(x_f+1 - x_f)       (+1: along +x)

(a line y = a swaps the roles of x and y). The two bracketing frames are all it reads, so the
crossers' velocity comes from the line itself.

From the events, per time slice t and position s along the line (the cell centres):

    q(t, s)   = sum_e sign_e K_t(t - t_e) K_s(s - s_e) / M_t(t)      net flow, persons/(m s)
    v(t, s)   = sum_e w_e v_e / sum_e w_e,  w_e = K_t K_s            the crossers' mean velocity
    rho(t, s) = q / v_n                                              so that rho v_n = q

with Gaussian kernels in time and along the line (full widths at half maximum ``time_width``
and ``line_width``), a mirror image of every crossing across each wall at an end of the line
(no flow leaks through a wall), and M_t the share of the time kernel inside the logged window
(edge correction). The flow integrates to the hand count: the integral of q over the line and
the window is the net number of crossings.

Where crossers are too rare to give a velocity (sum of weights under ``min_rate`` per m and s),
the velocity is the free walking velocity and the density the flow over it.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.special import erf

from crowd_pinn.data.kernel import fwhm_to_sigma

__all__ = ["DOOR_REACH_M", "crossing_events", "door_series", "net_crossings"]

DOOR_REACH_M = 0.0  # how far inside the box a door sensor sees (its line only)


def crossing_events(states: pd.DataFrame, side: str, at: float, fps: float) -> pd.DataFrame:
    """Every crossing of the line of ``side`` (x = at for x sides, y = at for y sides) in
    ``states`` (columns frame, id, px, py, model coordinates): columns t, s, vn, vs, sign, id (vn
    along the line's normal axis, vs along the line)."""
    normal, along = ("px", "py") if side.startswith("x") else ("py", "px")
    s = states.sort_values(["id", "frame"])
    ids, frames = s["id"].to_numpy(), s["frame"].to_numpy()
    n, a = s[normal].to_numpy() - at, s[along].to_numpy()
    step = (ids[1:] == ids[:-1]) & (frames[1:] == frames[:-1] + 1)  # consecutive frames of one pedestrian
    beyond = n >= 0  # a position on the line counts as beyond it: one crossing, not two
    crossed = step & (beyond[1:] != beyond[:-1])
    k = np.nonzero(crossed)[0]
    lam = -n[k] / (n[k + 1] - n[k])
    dn, da = n[k + 1] - n[k], a[k + 1] - a[k]
    return pd.DataFrame({"t": (frames[k] + lam) / fps, "s": a[k] + lam * da, "vn": dn * fps, "vs": da * fps,
                         "sign": np.sign(dn), "id": ids[k]})


def net_crossings(events: pd.DataFrame) -> float:
    """The hand count: crossings along the normal's direction minus those against it."""
    return float(events["sign"].sum())


def time_weights(times: np.ndarray, t_events: np.ndarray, sigma: float, window: tuple[float, float]) -> np.ndarray:
    """(nt, E) K_t(t - t_e) / M_t(t): the Gaussian time kernel (integral 1), each slice's weights
    divided by the share of the kernel centred there that lies inside the logged window."""
    d = times[:, None] - t_events[None, :]
    K = np.exp(-0.5 * (d / sigma) ** 2) / (np.sqrt(2 * np.pi) * sigma)
    lo, hi = window
    inside = 0.5 * (erf((hi - times) / (np.sqrt(2) * sigma)) - erf((lo - times) / (np.sqrt(2) * sigma)))
    return K / np.maximum(inside, 1e-3)[:, None]


def line_weights(s_cells: np.ndarray, s_events: np.ndarray, sigma: float, walls: tuple) -> np.ndarray:
    """(L, E) K_s(s - s_e) with one mirror image of each crossing across every wall position in
    ``walls`` (the line's ends that are walls)."""
    out = np.zeros((len(s_cells), len(s_events)))
    for image in [s_events, *(2 * w - s_events for w in walls)]:
        d = s_cells[:, None] - image[None, :]
        out += np.exp(-0.5 * (d / sigma) ** 2) / (np.sqrt(2 * np.pi) * sigma)
    return out


def door_series(events: pd.DataFrame, times: np.ndarray, s_cells: np.ndarray, window: tuple[float, float],
                walls: tuple = (), time_width: float = 1.0, line_width: float = 0.5, free_speed: float = 1.34,
                min_rate: float = 0.05, walking: float = 1.0) -> dict:
    """The sensor's series at the slice ``times`` and positions ``s_cells`` (module docstring):
    {"flow": (nt, L) persons/(m s) along +normal, "vn", "vs": (nt, L) m/s, "density": (nt, L)
    persons/m^2}. ``walking`` is the normal direction (+1 or -1) the crowd walks; where crossers
    are too rare the velocity is ``free_speed`` along it."""
    st, ss = fwhm_to_sigma(time_width), fwhm_to_sigma(line_width)
    Kt = time_weights(np.asarray(times, float), events["t"].to_numpy(), st, window)  # (nt, E)
    Ks = line_weights(np.asarray(s_cells, float), events["s"].to_numpy(), ss, walls)  # (L, E)
    sign = events["sign"].to_numpy()
    flow = np.einsum("te,le,e->tl", Kt, Ks, sign)
    weight = np.einsum("te,le->tl", Kt, Ks)
    with np.errstate(invalid="ignore", divide="ignore"):
        vn = np.einsum("te,le,e->tl", Kt, Ks, events["vn"].to_numpy()) / weight
        vs = np.einsum("te,le,e->tl", Kt, Ks, events["vs"].to_numpy()) / weight
    rare = ~(weight >= min_rate)
    vn, vs = np.where(rare, walking * free_speed, vn), np.where(rare, 0.0, vs)
    # rho v_n = q, with v_n kept on the walking side of zero (a crowd standing on the line carries
    # no flow; its density is not seen by a counter)
    speed = np.maximum(walking * vn, 0.05)
    density = np.maximum(walking * flow, 0.0) / speed
    return {"flow": flow, "vn": vn, "vs": vs, "density": density}
