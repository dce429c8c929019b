"""Density and flux of measured trajectories from one Gaussian kernel, so that the converted fields
satisfy the mass balance of the trajectories themselves.

With pedestrians at x_i(t) moving with v_i(t) = dx_i/dt and a kernel K,

    rho(x, t) = sum_i K(x - x_i(t)),      q(x, t) = sum_i v_i(t) K(x - x_i(t)),

    rho_t = sum_i -v_i . grad K(x - x_i) = -div q        (exactly, for every kernel).

So a density and a flux taken from the *same* kernel obey rho_t + div q = 0 pointwise, and the
velocity field v = q / rho is the one the continuity equation of the model needs. A density
profile times a separately smoothed speed profile has no such identity: its continuity error was
the size of the signal on the HERMES corridor (issue 16).

Walls: a wall at y = w must carry no flux, but a Gaussian centred near it spills mass (and flux)
through it. Each pedestrian therefore gets a mirror image across every wall line (position
reflected, normal velocity negated): the normal flux then vanishes on the wall, the image moves
with the mirrored velocity (the identity above still holds), and the mass in the corridor is the
head count (up to images of images, which sit more than a corridor width away).

Time: each slice averages rho and q over its frames; v = <q> / <rho> where <rho> is at least
``min_density`` (persons/m^2), undefined (NaN) elsewhere: a velocity needs someone to carry it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["KernelFields", "fwhm_to_sigma", "kernel_fields", "kernel_sums"]


def fwhm_to_sigma(fwhm: float) -> float:
    """The standard deviation of a Gaussian with full width at half maximum ``fwhm`` (PedPy's
    gaussian_width)."""
    return float(fwhm) / (2.0 * np.sqrt(2.0 * np.log(2.0)))


def kernel_sums(px, py, vx, vy, tx, ty, sigma: float, walls=()) -> np.ndarray:
    """(3, M): sum_i K, sum_i vx_i K, sum_i vy_i K at the M targets (tx, ty), with K the 2-D
    Gaussian of standard deviation ``sigma`` (integral 1) and one mirror image of every pedestrian
    across each wall in ``walls`` ((axis, position): axis 0 a line x = position, 1 a line y = ...)."""
    images = [(px, py, vx, vy)]
    for axis, at in walls:
        if axis == 0:
            images.append((2 * at - px, py, -vx, vy))
        else:
            images.append((px, 2 * at - py, vx, -vy))
    out = np.zeros((3, len(tx)))
    norm = 1.0 / (2 * np.pi * sigma ** 2)
    for ix, iy, ivx, ivy in images:
        if len(ix) == 0:
            continue
        d2 = (tx[:, None] - ix[None, :]) ** 2 + (ty[:, None] - iy[None, :]) ** 2
        weight = norm * np.exp(-0.5 * d2 / sigma ** 2)  # (M, N)
        out[0] += weight.sum(axis=1)
        out[1] += weight @ ivx
        out[2] += weight @ ivy
    return out


@dataclass
class KernelFields:
    """Slice-averaged fields on the cell centres (``times`` (nt,), ``x`` (nx,), ``y`` (ny,)):
    ``density`` (nt, ny, nx) in persons/m^2, ``vx``/``vy`` in m/s (NaN where the density is under
    the threshold), and per open side the same quantities along the side line:
    ``sides[side] = (s, density (nt, L), vx, vy)``."""

    times: np.ndarray
    x: np.ndarray
    y: np.ndarray
    density: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    sides: dict


def side_points(side: str, x: np.ndarray, y: np.ndarray, box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, px, py): the positions along ``side`` of the box (x range, y range) at the cell centres."""
    (x0, x1), (y0, y1) = box
    if side.startswith("x"):
        at = x0 if side == "x_min" else x1
        return y, np.full_like(y, at), y
    at = y0 if side == "y_min" else y1
    return x, x, np.full_like(x, at)


def kernel_fields(frames: list, fps: float, slice_frames: int, x: np.ndarray, y: np.ndarray, box,
                  sigma: float, walls=(), open_sides=(), min_density: float = 0.05) -> KernelFields:
    """Fields from per-frame pedestrian states.

    ``frames``: [(frame number, px, py, vx, vy)] in the model's coordinates (every tracked
    pedestrian, inside the box or near it: those outside feed the kernel near the open ends);
    consecutive slices of ``slice_frames`` frames are averaged. ``box`` = ((x0, x1), (y0, y1)).
    """
    X, Y = np.meshgrid(x, y)
    targets = [(X.ravel(), Y.ravel())]
    sides = {side: side_points(side, x, y, box) for side in open_sides}
    targets += [(px, py) for _, px, py in sides.values()]
    tx = np.concatenate([t[0] for t in targets])
    ty = np.concatenate([t[1] for t in targets])
    times, sums = [], []
    for start in range(0, len(frames) - slice_frames + 1, slice_frames):
        chunk = frames[start:start + slice_frames]
        acc = sum(kernel_sums(px, py, vx, vy, tx, ty, sigma, walls) for _, px, py, vx, vy in chunk) / len(chunk)
        sums.append(acc)
        times.append(np.mean([f for f, *_ in chunk]) / fps)
    sums = np.stack(sums)  # (nt, 3, M)
    density = sums[:, 0]
    carried = density >= min_density
    with np.errstate(invalid="ignore", divide="ignore"):
        vel = np.where(carried[:, None], sums[:, 1:] / density[:, None], np.nan)
    n_cells = X.size
    grid = lambda a: a[..., :n_cells].reshape(a.shape[:-1] + X.shape)
    out_sides, at = {}, n_cells
    for side, (s, _, _) in sides.items():
        part = slice(at, at + len(s))
        out_sides[side] = (s, density[:, part], vel[:, 0, part], vel[:, 1, part])
        at += len(s)
    return KernelFields(np.array(times), x, y, grid(density), grid(vel[:, 0]), grid(vel[:, 1]), out_sides)
