"""Figures of a diagnosis: residual maps, candidate ranking, parameter trajectories."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from crowd_pinn.diagnosis import attribution as A
from crowd_pinn.reporting.plots import plt

__all__ = ["detection_curves", "ranking", "residual_maps", "trajectories"]


def residual_maps(net, model, params, floor, sc, times, path: Path, title: str, nx: int = 80, ny: int = 40, nt: int = 40):
    """sqrt(e / 3), e = sum_c f_c^2 / s_c^2 (1 = the noise floor), as x-y maps at ``times`` and as an
    x-t map averaged over y."""
    (x0, x1), (y0, y1), (t0, t1) = sc.domain["x"], sc.domain["y"], sc.domain["t"]
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    Xg, Yg = np.meshgrid(xs, ys)
    level = lambda P: np.sqrt(A.energy(A.residual(model, A.evaluate_state(net, P), params), floor) / 3)
    fig, axes = plt.subplots(1, len(times) + 1, figsize=(4.2 * (len(times) + 1), 3.4))
    maps = [level(np.c_[Xg.ravel(), Yg.ravel(), np.full(Xg.size, t)]).reshape(Xg.shape) for t in times]
    ts = np.linspace(t0, t1, nt)
    Xt, Tt = np.meshgrid(xs, ts)
    yy = np.linspace(y0, y1, 8)
    xt = np.mean([level(np.c_[Xt.ravel(), np.full(Xt.size, y), Tt.ravel()]).reshape(Xt.shape) for y in yy], axis=0)
    vmax = max(float(np.percentile(np.concatenate([m.ravel() for m in maps] + [xt.ravel()]), 99)), 1.0)
    for ax, t, m in zip(axes, times, maps):
        im = ax.pcolormesh(xs, ys, m, shading="auto", vmin=0, vmax=vmax, cmap="magma")
        ax.set_title(f"t = {t:.2f} s")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    im = axes[-1].pcolormesh(xs, ts, xt, shading="auto", vmin=0, vmax=vmax, cmap="magma")
    axes[-1].set_title("x-t, mean over y")
    axes[-1].set_xlabel("x (m)")
    axes[-1].set_ylabel("t (s)")
    fig.colorbar(im, ax=axes, label="residual / noise floor", shrink=0.8)
    fig.suptitle(f"residual of the {title}")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def ranking(rows, rule, path: Path):
    """Explained fraction of each candidate on the data and on the null twin; for the score
    selector also each candidate's t against the critical t of its first round."""
    names = [r["effect"] for r in rows]
    y = np.arange(len(names))
    tests = [(r.get("score") or [None])[0] for r in rows]
    scored = rule.get("name") == "score" and all(t is not None for t in tests)
    fig, axes = plt.subplots(1, 2 if scored else 1, figsize=(11 if scored else 6, 0.5 * len(names) + 1.5),
                             squeeze=False)
    ax = axes[0, 0]
    ax.barh(y, [r["explained_fraction"] for r in rows], color=["tab:green" if r["significant"] else "tab:gray" for r in rows],
            label="on the data (green: significant)")
    ax.scatter([r["null_explained_fraction"] for r in rows], y, color="k", marker="|", s=200, label="on the null twin")
    if "min_explained" in rule:
        ax.axvline(float(rule["min_explained"]), color="tab:red", ls="--", lw=1, label="min_explained")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel("fraction of the base residual explained")
    ax.legend(loc="lower right", fontsize=8)
    if scored:
        from scipy import stats

        ax = axes[0, 1]
        twins = len(tests[0]["null_z"])
        critical = float(stats.t.isf(float(rule["false_alarm"]) / len(rows), twins - 1))
        ax.barh(y, [float(np.clip(t["t"], -1e6, 1e6)) for t in tests], color=["tab:green" if r["significant"] else "tab:gray" for r in rows])
        ax.axvline(critical, color="tab:red", ls="--", lw=1,
                   label=f"critical t ({twins} twins, false alarm {rule['false_alarm']:g})")
        ax.set_yticks(y, names)
        ax.invert_yaxis()
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel("t: the score on the data against the twins' (selection.py)")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def detection_curves(limits, path: Path):
    """Each effect's detection power against its magnitude (detection.py), the limit marked."""
    fig, axes = plt.subplots(1, len(limits), figsize=(3.2 * len(limits), 3.0), squeeze=False)
    for ax, lim in zip(axes[0], limits):
        ax.plot(lim["curve"]["magnitude"], lim["curve"]["power"], color="tab:blue")
        ax.axhline(lim["power_goal"], color="k", ls=":", lw=1)
        if np.isfinite(lim["limit"]):
            ax.axvline(lim["limit"], color="tab:red", ls="--", lw=1, label=f"limit {lim['limit']:.3g}")
            ax.axvspan(*lim["limit_range"], color="tab:red", alpha=0.1)
        ax.axvline(lim["injected"], color="tab:gray", lw=1, label=f"injected {lim['injected']:g}")
        ax.set_ylim(0, 1)
        ax.set_xlabel(f"{lim['parameter']} ({lim['unit']})" if lim["unit"] else lim["parameter"])
        ax.set_title(lim["effect"], fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    axes[0, 0].set_ylabel("probability of detection")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def trajectories(histories, truth, path: Path):
    """Every parameter against iterations, base fit then augmented fit (truth dashed when known)."""
    runs = []
    for h in histories:
        with open(h) as f:
            runs.append((Path(h).parent.name, list(csv.DictReader(f))))
    names = []
    for _, rows in runs:
        for k in rows[0]:
            if k not in names and not k.startswith(("loss", "rel_error", "iteration", "wall")):
                names.append(k)
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.2), squeeze=False)
    for ax, k in zip(axes[0], names):
        for role, rows in runs:
            pts = [(float(r["iteration"]), float(r[k])) for r in rows if r.get(k) not in (None, "")]
            if pts:
                ax.plot(*zip(*pts), label=role)
        if truth and k in truth:
            ax.axhline(truth[k], color="k", ls="--", lw=1, label="truth")
        ax.set_title(k)
        ax.set_xlabel("iteration")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
