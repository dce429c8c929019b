"""Figures of a run (saved as PNG beside the run and logged to MLflow)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from crowd_pinn.model import equilibrium_speed  # noqa: E402

__all__ = ["DENSITY_LABEL", "WEIDMANN", "collocation_snapshots", "convergence", "density_snapshots", "fundamental_diagram", "initial_density", "weidmann"]

# the model's density is a share of the jam density (rho = 1 at rho_jam), hence no unit of its own
DENSITY_LABEL = "rho (share of the jam density, 1)"


def convergence(history, truth, path: Path, names=("alpha", "c")):
    """alpha-hat and c-hat against iterations, true values dashed (the paper's Fig. 2)."""
    it = [r["iteration"] for r in history.rows]
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.6))
    for ax, name in zip(np.atleast_1d(axes), names):
        ax.plot(it, [r[name] for r in history.rows], label=f"{name} (PINN)")
        if truth and name in truth:
            ax.axhline(truth[name], color="k", ls="--", label=f"{name}* = {truth[name]:g}")
        ax.set_xlabel("iteration")
        ax.set_ylabel(name)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


WEIDMANN = {"v_free": 1.34, "gamma": 1.913, "rho_max": 5.4}  # Weidmann (1993), persons/m^2 and m/s


def weidmann(rho_p: np.ndarray) -> np.ndarray:
    """Weidmann's fundamental diagram v = v_free (1 - exp(-gamma (1/rho - 1/rho_max))) (persons/m^2):
    the model's v_e with v_max = 1.34 m/s and c = gamma / rho_max = 0.354 when rho = rho_p / 5.4."""
    w = WEIDMANN
    r = np.clip(rho_p, 1e-3, None)
    return np.clip(w["v_free"] * (1 - np.exp(-w["gamma"] * (1 / r - 1 / w["rho_max"]))), 0, None)


def fundamental_diagram(values, truth, v_max, path: Path, observations=None, rho_max=None):
    """v_e(rho) identified against true (the paper's Fig. 3). With measured data (``rho_max`` set,
    persons/m^2 at rho = 1) in physical units over the measured speed-density scatter, with
    Weidmann's (1993) classic diagram for comparison."""
    scale = float(rho_max) if rho_max else 1.0
    rho = torch.linspace(0.01, 1.0, 200, dtype=torch.float64)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    if observations is not None and rho_max:
        speed = np.hypot(observations[:, 4], observations[:, 5])
        ax.scatter(observations[:, 3] * scale, speed, s=2, alpha=0.15, color="tab:gray", label="measured cells")
        ax.plot(rho.numpy() * scale, weidmann(rho.numpy() * scale), "k:", label="Weidmann (1993)")
    ax.plot(rho * scale, equilibrium_speed(rho, values["c"], v_max), label=f"identified, c = {values['c']:.4f}")
    if truth and "c" in truth:
        ax.plot(rho * scale, equilibrium_speed(rho, truth["c"], v_max), "k--", label=f"true, c = {truth['c']:g}")
    ax.set_xlabel("density (persons/m²)" if rho_max else "rho (normalized)")
    ax.set_ylabel("speed (m/s)" if rho_max else "v_e (m/s)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def initial_density(initial: np.ndarray, predicted: np.ndarray, path: Path):
    """Initial density: reference, PINN reconstruction and absolute error (the paper's Fig. 4)."""
    x, y = initial[:, 1], initial[:, 2]
    ref, pred = initial[:, 3], predicted[:, 0]
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.6))
    lo, hi = float(min(ref.min(), pred.min())), float(max(ref.max(), pred.max()))
    err = np.abs(pred - ref)
    for ax, z, title, lv in zip(axes, (ref, pred, err), ("reference rho(t0)", "PINN rho(t0)", "|error|"),
                                (np.linspace(lo, hi, 31), np.linspace(lo, hi, 31), 30)):
        sc = ax.tricontourf(x, y, z, levels=lv, cmap="viridis")
        fig.colorbar(sc, ax=ax, label=DENSITY_LABEL)
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def density_snapshots(solution, times, path: Path, title: str = ""):
    """Density maps of a solver solution at the given times, one PNG."""
    g = solution.grid
    fig, axes = plt.subplots(1, len(times), figsize=(4.2 * len(times), 2.8), squeeze=False)
    vmax = 1.0  # the physical range; concentrations above 1 saturate (the title gives the range)
    for ax, t in zip(axes[0], times):
        k = int(np.argmin(np.abs(solution.times - t)))
        rho = np.where(solution.solid, np.nan, solution.states[k, 0])
        im = ax.imshow(rho, origin="lower", extent=(*g.x, *g.y), vmin=0, vmax=vmax, cmap="viridis")
        ax.set_title(f"t = {solution.times[k]:.1f} s")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.colorbar(im, ax=axes[0].tolist(), label=DENSITY_LABEL)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def collocation_snapshots(snapshots, domain, path: Path):
    """The collocation points of an adaptive sampler at its last resamplings, projected on x-y
    (colour: t), one panel per resampling."""
    fig, axes = plt.subplots(1, len(snapshots), figsize=(4.2 * len(snapshots), 3.2), squeeze=False)
    for ax, (draw, P) in zip(axes[0], snapshots):
        sc = ax.scatter(P[:, 0], P[:, 1], c=P[:, 2], s=3, cmap="viridis", vmin=domain["t"][0], vmax=domain["t"][1])
        ax.set_title(f"draw {draw}")
        ax.set_xlim(*domain["x"])
        ax.set_ylim(*domain["y"])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.colorbar(sc, ax=axes[0].tolist(), label="t (s)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
