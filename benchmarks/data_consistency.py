"""The data floor (an oracle): is the reference data set consistent with the model it claims, and
how well could any optimizer identify (alpha, c) from it? A check independent of the PINN: central
finite differences of the solver's snapshots give v_t + (v . grad) v and f1 = rho_t + div(rho v);
a nonlinear least-squares fit of v_t + (v . grad) v = alpha (v_e(rho; c) v0 - v) over all interior
cells then recovers (alpha, c). A fit far from the truth would mean the data (not the PINN) carry a
bias; its error is the floor below which no optimizer of the PINN can be trusted to go. The source
term is the one of crowd_pinn.model.physics.CrowdModel (physics written once).

``--at corners`` runs the same fit on the fields as the PINN's observations see them: the solver's
own observation operator (``Solution.sample``: bilinear in space between cell averages, linear in
time) evaluated at the interior cell corners, where it averages 2 x 2 cells. The difference to the
cell-value fit is the bias the observation operator adds (its smoothing of order dx^2 f'').

``--data hidden_viscosity`` (any data config of conf/data, with ``--set`` overrides) fits the
declared effects' parameters too: the floor of an effect's parameter in its own data.

    python benchmarks/data_consistency.py [--grid 200 100] [--snapshot-dt 0.05] [--at cells|corners]
                                          [--data NAME] [--set truth.mu=0.2 ...] [--out FILE.json]

``--out`` adds the fit as one row of a result file (a row of the same settings is replaced);
docs/optimizers.md's DATA_FLOOR block shows benchmarks/results/data_floor.json, written by the
reference (``--out``), ``--at corners --out`` and ``--snapshot-dt 0.05 --out``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from scipy.optimize import least_squares

from crowd_pinn.model import CrowdModel
from crowd_pinn.data.synthetic import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_block  # noqa: E402  (benchmarks/docs_blocks.py)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf" / "data" / "synthetic.yaml"


def corner_fields(sol):
    """(states (T, 3, ny-1, nx-1), X, Y) from sol.sample at the interior cell corners."""
    grid = sol.grid
    X, Y = np.meshgrid(grid.x[0] + grid.dx * np.arange(1, grid.nx), grid.y[0] + grid.dy * np.arange(1, grid.ny))
    at = lambda t: sol.sample(np.full(X.size, t), X.ravel(), Y.ravel()).reshape(*X.shape, 3)
    return np.moveaxis(np.stack([at(t) for t in sol.times]), -1, 1), X, Y


def fit_source(model, states, X, Y, dt, dx, dy, start):
    """The model's parameters (alpha, c and the declared effects') by least squares of
    v_t + (v . grad) v - S(params) over the interior points of gridded fields ``states``
    (T, 3, ny, nx), all derivatives central (grad rho and lap v too, for the effects that need
    them), from ``start``. Returns {name: value}, the RMS of the mass residual f1, and the momentum
    residual as a function of the parameter vector (in model.parameter_names order)."""
    rho, vx, vy = states[:, 0], states[:, 1], states[:, 2]
    d_t = lambda f: (f[2:] - f[:-2]) / (2 * dt)
    d_x = lambda f: (f[:, :, 2:] - f[:, :, :-2]) / (2 * dx)
    d_y = lambda f: (f[:, 2:, :] - f[:, :-2, :]) / (2 * dy)
    inner = (slice(1, -1), slice(1, -1), slice(1, -1))
    lap = lambda f: ((f[:, :, 2:] - 2 * f[:, :, 1:-1] + f[:, :, :-2])[:, 1:-1, :] / dx ** 2
                     + (f[:, 2:, :] - 2 * f[:, 1:-1, :] + f[:, :-2, :])[:, :, 1:-1] / dy ** 2)[1:-1]
    adv = lambda f: d_t(f)[:, 1:-1, 1:-1] + vx[inner] * d_x(f)[1:-1, 1:-1, :] + vy[inner] * d_y(f)[1:-1, :, 1:-1]
    ax, ay = adv(vx).ravel(), adv(vy).ravel()
    f1 = d_t(rho)[:, 1:-1, 1:-1] + d_x(rho * vx)[1:-1, 1:-1, :] + d_y(rho * vy)[1:-1, :, 1:-1]
    flat = lambda f: torch.from_numpy(np.ascontiguousarray(f).ravel())
    r, u, w = (flat(f[inner]) for f in (rho, vx, vy))
    rho_x, rho_y = flat(d_x(rho)[1:-1, 1:-1, :]), flat(d_y(rho)[1:-1, :, 1:-1])
    lap_vx, lap_vy = flat(lap(vx)), flat(lap(vy))
    XX, YY = (torch.from_numpy(np.broadcast_to(g[1:-1, 1:-1], rho[inner].shape).ravel().copy()) for g in (X, Y))
    names = model.parameter_names

    def residual(p):
        with torch.no_grad():
            pp = {k: torch.tensor(v) for k, v in zip(names, p)}
            sx, sy = model.source(model.fields(r, u, w, XX, YY, pp, rho_x, rho_y, lap_vx, lap_vy), pp)
        return np.concatenate([ax - sx.numpy(), ay - sy.numpy()])

    fitted = least_squares(residual, [start[k] for k in names]).x
    return dict(zip(names, fitted)), float(np.sqrt(np.mean(f1 ** 2))), residual


def data_config(name: str, overrides) -> dict:
    """conf/data/NAME.yaml over the reference (synthetic.yaml), as its defaults list composes it,
    with OmegaConf dot-list overrides (truth.mu=0.2)."""
    cfg = OmegaConf.load(CONF)
    if name != "synthetic":
        path = CONF.parent / f"{name}.yaml"
        if not path.is_file():
            raise SystemExit(f"data_consistency: no data config {path}; valid: "
                             f"{', '.join(sorted(q.stem for q in CONF.parent.glob('*.yaml')))}")
        own = OmegaConf.load(path)
        own.pop("defaults", None)
        cfg = OmegaConf.merge(cfg, own)
    return OmegaConf.to_container(OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, nargs=2, default=None)
    ap.add_argument("--snapshot-dt", type=float, default=None, help="snapshot spacing (default: the scenario's)")
    ap.add_argument("--at", choices=("cells", "corners"), default="cells",
                    help="the cell values, or the observation operator's values at the cell corners")
    ap.add_argument("--data", default="synthetic", help="a data config of conf/data (hidden_viscosity: the "
                    "effect's parameter is fitted too)")
    ap.add_argument("--set", nargs="*", default=[], help="overrides of the data config, OmegaConf dot-list entries with YAML values, e.g. truth.mu=0.2 "
                    "(a mapping needs spaces: 'initial.ridges=[{amplitude: 0.4, y: 3, ...}]')")
    ap.add_argument("--out", type=Path, default=None, help="add the fit as a row of this JSON result file")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "optimizers.md")
    a = ap.parse_args()
    cfg = data_config(a.data, a.set)
    if a.snapshot_dt:
        cfg["snapshot_dt"] = a.snapshot_dt
    nx, ny = a.grid or cfg["grid"]
    sc, sol = simulate(cfg, nx, ny)
    if a.at == "cells":
        states, (X, Y) = sol.states, sol.grid.centres()
    else:
        states, X, Y = corner_fields(sol)
    model = CrowdModel(sc.v_max, tuple(sc.v0), effects=list(cfg.get("effects", [])))
    truth = sc.truth
    start = {k: 1.0 if k in ("alpha", "c") else 0.5 * truth[k] for k in model.parameter_names}
    fitted, rms_f1, residual = fit_source(model, states, X, Y, sol.times[1] - sol.times[0], sol.grid.dx,
                                          sol.grid.dy, start)
    rms_f2 = np.sqrt(np.mean(residual([truth[k] for k in model.parameter_names]) ** 2))
    found = ", ".join(f"{k} = {v:.5f} ({100 * (v / truth[k] - 1):+.4f} %)" for k, v in fitted.items())
    print(f"{a.data}, grid {nx}x{ny}, snapshots every {sol.times[1] - sol.times[0]:.3g} s, at the {a.at}: "
          f"{found}; RMS f1 = {rms_f1:.2e}, RMS f2 at the truth = {rms_f2:.2e}")
    if a.out:
        row = {"data": a.data, "set": a.set, "grid": [nx, ny], "snapshot_dt": round(float(sol.times[1] - sol.times[0]), 6),
               "at": a.at, "fitted": fitted, "truth": {k: truth[k] for k in fitted},
               "rms_f1": float(rms_f1), "rms_f2_truth": float(rms_f2)}
        add_row(a.out, row)
        if a.out.resolve() == (ROOT / "benchmarks" / "results" / "data_floor.json").resolve():
            replace_block(a.docs, "DATA_FLOOR", table(json.loads(a.out.read_text())))


def add_row(path: Path, row: dict) -> None:
    """Adds a fit to a result file, replacing an earlier fit of the same settings."""
    same = ("data", "set", "grid", "snapshot_dt", "at")
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []
    rows = [r for r in rows if any(r[k] != row[k] for k in same)] + [row]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"rows": rows}, indent=1) + "\n")


def table(result: dict) -> str:
    """The DATA_FLOOR block: each fit's values and signed errors against the data's truth."""
    lines = ["| data | grid | snapshots every | fields at | fitted (signed error) | RMS f1 |", "|---|---|---|---|---|---|"]
    for r in result["rows"]:
        found = ", ".join(f"{k} = {v:.5f} ({100 * (v / r['truth'][k] - 1):+.4f} %)" for k, v in r["fitted"].items())
        data = r["data"] + "".join(f" {s}" for s in r["set"])
        lines.append(f"| {data} | {r['grid'][0]} x {r['grid'][1]} | {r['snapshot_dt']:g} s | {r['at']} | {found} | "
                     f"{r['rms_f1']:.2e} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
