"""The performance tables of docs/performance.md, measured on this machine.

    python benchmarks/performance.py [--sections peak,step,solver,memory,overhead,accuracy]
                                     [--threads 1 2] [--budget 240] [--device cpu|cuda|auto]
                                     [--docs docs/performance.md]

``--device`` (default cpu) is where the step and accuracy sections run, both the project and the
naive baseline; the tables have a device column.

Every time is a ratio against a baseline timed in the same process on the same data (absolute
seconds on shared machines are noise); CPU time / wall time is printed beside each, so contention
from other jobs shows (a ratio well below the thread count means the cores were shared).

- peak: float32 matmul throughput (2048^3) at each thread count: the physical limit.
- step: seconds per iteration of the reference problem (the composed default config: its data,
  collocation, boundary and initial points) for three variants, each against the naive baseline:
    naive    one nn.Sequential on inputs normalized to [-1, 1], autograd.grad(create_graph=True) of
             each output for the input derivatives, the same four loss terms, torch.optim.Adam;
    reverse  crowd_pinn's step with nested reverse-mode derivatives;
    ours     crowd_pinn's step: forward-mode tangents through the MLP in the values' pass, the data
             and initial terms without tangents (pinn/problem.py);
    compiled ours with torch.compile of the residual closure (--compile).
  For 3x64 (the reference), 3x128 and 5x64; each allocator setting (core/runtime.py) in its own process.
  The floating-point work per iteration is counted by torch's profiler (matmuls), against the peak.
- solver: cell updates per second of the finite-volume solver at the data grid and at twice it.
- memory: peak resident memory of a process that builds the reference problem and runs 50 steps.
- overhead: the wall time of trainer.fit (progress bar, resampling, metric history, MLflow) against
  a bare loop of the same optimizer steps, in the same process.
- accuracy: each optimizer of the registry on the reference data, time-boxed to --budget wall
  seconds: iterations and seconds to 1 % and 0.1 % on both alpha and c; then the best optimizer on
  data with 20 % Gaussian noise.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_blocks import replace_blocks  # noqa: E402  (benchmarks/docs_blocks.py)

ARCHS = {"3x64": (3, 64), "3x128": (3, 128), "5x64": (5, 64)}


# ----------------------------------------------------------------------------- building
def compose(overrides=()):
    from hydra import compose as hcompose, initialize_config_dir
    from omegaconf import OmegaConf

    from crowd_pinn.cli.entry import config_dir
    CONF_DIR = config_dir()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return OmegaConf.to_container(hcompose("train", overrides=list(overrides)), resolve=True)


def bench_device() -> str:
    """The device of this benchmark (--device, passed to the workers in the environment)."""
    return os.environ.get("CROWD_PINN_BENCH_DEVICE", "cpu")


def reference_problem(arch="3x64"):
    from crowd_pinn.training.build import build_problem, build_stages, iteration_budget, load_data
    d, w = ARCHS[arch]
    c = compose([f"model.depth={d}", f"model.width={w}", "trainer.progress=false", f"trainer.device={bench_device()}"])
    data = load_data(c, 0)
    prob = build_problem(c, data, 0)
    stages = build_stages(c, prob, iteration_budget(c)[0])
    return c, data, prob, stages


def naive_step_fn(prob, arch="3x64"):
    """The common style, on the same points and the same loss L = sum_k mean(r_k^2)."""
    import torch
    from torch import nn
    d, w = ARCHS[arch]
    torch.manual_seed(0)
    layers, n_in = [], 3
    for _ in range(d):
        layers += [nn.Linear(n_in, w), nn.Tanh()]
        n_in = w
    dt = prob.X_obs.dtype
    dev = prob.device  # the baseline runs where crowd_pinn's step runs
    net = nn.Sequential(*layers, nn.Linear(n_in, 3)).to(device=dev, dtype=dt)
    lo, hi = torch.tensor(prob.lo, dtype=dt, device=dev), torch.tensor(prob.hi, dtype=dt, device=dev)
    f = lambda X: net(2 * (X - lo) / (hi - lo) - 1)
    la = nn.Parameter(torch.tensor(float(prob.raw["alpha"]), dtype=dt, device=dev))
    lc = nn.Parameter(torch.tensor(float(prob.raw["c"]), dtype=dt, device=dev))
    opt = torch.optim.Adam(list(net.parameters()) + [la, lc], lr=1e-3)
    v_max = prob.model.v_max
    Xo, Uo, Xi, Ui = prob.X_obs, prob.u_obs, prob.X_ic, prob.u_ic
    walls = [s for s, k in prob.boundaries.items() if k == "wall"]
    opens = [s for s, k in prob.boundaries.items() if k == "open"]

    def loss_fn():
        Xc = prob.X_col.clone().requires_grad_(True)
        u = f(Xc)
        g = [torch.autograd.grad(u[:, i].sum(), Xc, create_graph=True)[0] for i in range(3)]
        rho, vx, vy = u[:, 0], u[:, 1], u[:, 2]
        a, c = la.exp(), lc.exp()
        r = rho.clamp(1e-3, 1.0)
        ve = v_max * (1 - torch.exp(-c * (1 - r) / r))
        f1 = g[0][:, 2] + g[0][:, 0] * vx + rho * g[1][:, 0] + g[0][:, 1] * vy + rho * g[2][:, 1]
        f2 = g[1][:, 2] + vx * g[1][:, 0] + vy * g[1][:, 1] - a * (ve - vx)
        f3 = g[2][:, 2] + vx * g[2][:, 0] + vy * g[2][:, 1] + a * vy
        bc = []
        for s in walls:
            axis = 0 if s.startswith("x") else 1
            bc.append(f(prob.X_bc[s])[:, 1 + axis])
        for s in opens:
            axis = 0 if s.startswith("x") else 1
            Xb = prob.X_bc[s].clone().requires_grad_(True)
            ub = f(Xb)
            bc += [torch.autograd.grad(ub[:, i].sum(), Xb, create_graph=True)[0][:, axis] for i in range(3)]
        return ((f(Xo) - Uo).pow(2).mean() + torch.stack([f1, f2, f3], 1).pow(2).mean()
                + (f(Xi) - Ui).pow(2).mean() + torch.cat(bc).pow(2).mean())

    def step():
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    step.log_params = (la, lc)  # log alpha, log c: the accuracy section reads them
    return step, net, loss_fn


def same_weights_losses(prob, net, loss_fn) -> tuple[float, float]:
    """Copy crowd_pinn's weights into the naive network; return (naive loss, crowd_pinn's loss)."""
    import torch

    from crowd_pinn.pinn import weighted_loss
    with torch.no_grad():
        lin = [m for m in prob.net.modules() if isinstance(m, torch.nn.Linear)]
        for a, b in zip(lin, [m for m in net if isinstance(m, torch.nn.Linear)]):
            b.weight.copy_(a.weight)
            b.bias.copy_(a.bias)
    return float(loss_fn()), float(weighted_loss(prob.residuals(), {k: 1.0 for k in prob.weights})[0])


def values_only_fn(prob, arch="3x64"):
    """A bound for any eager implementation: the same number of network rows (values at the
    observations, initial and boundary points, values + 3 tangents at the collocation points, as
    4 rows each) through a plain nn.Sequential, forward and backward of a sum of squares, no
    derivative structure at all."""
    import torch
    from torch import nn
    d, w = ARCHS[arch]
    layers, n_in = [], 3
    for _ in range(d):
        layers += [nn.Linear(n_in, w), nn.Tanh()]
        n_in = w
    net = nn.Sequential(*layers, nn.Linear(n_in, 3)).to(prob.X_obs.dtype)
    n = len(prob.X_obs) + len(prob.X_ic) + 4 * len(prob.X_col) + sum(len(v) for v in prob.X_bc.values())
    X = torch.rand(n, 3, dtype=prob.X_obs.dtype)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def step():
        opt.zero_grad()
        net(X).pow(2).mean().backward()
        opt.step()
    return step


def ours_step_fn(prob, stages, variant="ours"):
    import torch

    import crowd_pinn.pinn.problem as pinn
    opt = stages[0][0]
    closure = prob.residuals
    if variant == "reverse":
        def closure():
            keep = pinn.supports_jet
            pinn.supports_jet = lambda net: False
            try:
                return prob.residuals()
            finally:
                pinn.supports_jet = keep
    elif variant == "compiled":
        compiled = torch.compile(prob.residuals, dynamic=False)
        closure = lambda: dict(compiled())
    return lambda: opt.step(closure)


def timeit(fns: dict, rounds=7, n=10):
    """Interleaved rounds of n steps per variant: min and median ms per step, CPU / wall."""
    for f in fns.values():
        for _ in range(3):
            f()
    times = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(n):
                f()
            w = time.perf_counter() - t0
            times[k].append(1e3 * w / n)
            cpu[k].append((time.process_time() - c0) / w)
    return {k: {"min_ms": min(v), "median_ms": float(np.median(v)), "cpu_per_wall": float(np.median(cpu[k]))}
            for k, v in times.items()}


def matmul_flops(fn) -> float:
    """Matmul floating-point operations of one call, counted by torch's profiler."""
    from torch.profiler import profile
    fn()
    with profile(with_flops=True) as p:
        fn()
    return float(sum(e.flops for e in p.key_averages() if e.flops))


# ----------------------------------------------------------------------------- workers
def worker_peak(threads):
    import torch
    torch.set_num_threads(threads)
    A, B = torch.randn(2048, 2048), torch.randn(2048, 2048)
    for _ in range(3):
        A @ B
    best = min(_t(lambda: A @ B) for _ in range(5))
    return {"threads": threads, "gflops": 2 * 2048 ** 3 / best / 1e9}


def _t(f):
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def worker_step(threads, allocator, arch, compile_):
    import torch

    from crowd_pinn.core.runtime import configure
    configure(threads, allocator)
    c, data, prob, stages = reference_problem(arch)
    naive, net, loss_fn = naive_step_fn(prob, arch)
    # the same numerics: with the same weights the naive loss is crowd_pinn's loss
    naive_loss, ours_loss = same_weights_losses(prob, net, loss_fn)
    fns = {"naive": naive, "reverse": ours_step_fn(prob, stages, "reverse"), "ours": ours_step_fn(prob, stages),
           "bound": values_only_fn(prob, arch)}
    if compile_:
        fns["compiled"] = ours_step_fn(prob, stages, "compiled")
    res = timeit(fns)
    flops = {k: matmul_flops(fns[k]) for k in ("naive", "ours")}
    return {"threads": threads, "allocator": allocator, "arch": arch, "device": str(prob.device), "times": res,
            "flops": flops,
            "loss_naive": naive_loss, "loss_ours": ours_loss,
            "points": {"obs": len(prob.X_obs), "ic": len(prob.X_ic), "col": len(prob.X_col),
                       "bc": sum(len(v) for v in prob.X_bc.values())}}


def worker_memory(variant, threads):
    from crowd_pinn.core.runtime import configure
    configure(threads, "tuned")
    c, data, prob, stages = reference_problem()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    step = naive_step_fn(prob)[0] if variant == "naive" else ours_step_fn(prob, stages)
    for _ in range(50):
        step()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"variant": variant, "peak_mib": peak / 1024, "built_mib": before / 1024}


def worker_overhead(threads, iterations=1000):
    """trainer.fit with progress bar, resampling, history and MLflow logging vs the bare steps."""
    from mlflow.tracking import MlflowClient

    from crowd_pinn.core.runtime import configure
    from crowd_pinn.tracking.store import MetricBuffer, ensure_experiment
    from crowd_pinn.training.loop import fit
    configure(threads, "tuned")
    c, data, prob, stages = reference_problem()
    opt = stages[0][0]
    for _ in range(20):
        opt.step(prob.residuals)
    with tempfile.TemporaryDirectory() as tmp:
        uri = f"sqlite:///{tmp}/mlflow.db"
        client = MlflowClient(uri)
        run_id = client.create_run(ensure_experiment(uri, "overhead")).info.run_id
        buf = MetricBuffer(client, run_id)
        walls = {"fit": [], "bare": []}
        for _ in range(2):
            t0 = time.perf_counter()
            for _ in range(iterations):
                opt.step(prob.residuals)
            walls["bare"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            fit(prob, [(opt, iterations)], iterations, 100, data.dataset.scenario.truth, progress=True,
                on_log=lambda r: buf.add(r, r["iteration"]))
            buf.flush()
            walls["fit"].append(time.perf_counter() - t0)
    fit_s, bare_s = min(walls["fit"]), min(walls["bare"])
    return {"iterations": iterations, "fit_s": fit_s, "bare_s": bare_s, "overhead": (fit_s - bare_s) / fit_s}


def worker_naive_fit(threads, budget, log_every=100):
    """The naive baseline trained like a user would (Adam, lr 1e-3, its own loss and points) from
    crowd_pinn's initial weights and parameters, time-boxed to ``budget`` wall seconds: the history of
    both relative errors every ``log_every`` iterations, the seconds counted from the first step."""
    from crowd_pinn.core.runtime import configure
    from crowd_pinn.training.metrics import relative_errors
    configure(threads, "tuned")
    c, data, prob, stages = reference_problem()
    step, net, loss_fn = naive_step_fn(prob)
    same_weights_losses(prob, net, loss_fn)  # the same start: crowd_pinn's initial network
    truth = data.dataset.scenario.truth
    log_alpha, log_c = step.log_params
    rows, t0, it = [], time.perf_counter(), 0
    while time.perf_counter() - t0 < budget:
        step()
        it += 1
        if it % log_every == 0:
            values = {"alpha": float(log_alpha.exp()), "c": float(log_c.exp())}
            err = relative_errors(values, truth)
            rows.append({"iteration": it, "wall_s": time.perf_counter() - t0,
                         "rel_error_alpha": err["alpha"], "rel_error_c": err["c"]})
    return {"iterations": it, "wall_s": time.perf_counter() - t0, "history": rows}


def worker_solver(threads):
    from crowd_pinn.data.synthetic import simulate
    c = compose()["data"]
    nx, ny = c["grid"]
    out = []
    for k in (1, 2):
        t0 = time.perf_counter()
        _, sol = simulate(c, k * nx, k * ny)
        w = time.perf_counter() - t0
        out.append({"grid": [k * nx, k * ny], "steps": sol.steps, "wall_s": w,
                    "cell_updates_per_s": k * nx * k * ny * sol.steps / w})
    return out


WORKERS = {"peak": worker_peak, "step": worker_step, "memory": worker_memory, "overhead": worker_overhead,
           "solver": worker_solver, "naive_fit": worker_naive_fit}


def call(worker, *args):
    """Run a worker in a fresh process (allocator settings and peak memory are per process)."""
    cmd = [sys.executable, __file__, "--worker", worker, "--args", json.dumps(args)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(f"worker {worker}{args} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- accuracy
def first_below(rows, tol):
    for r in rows:
        if float(r["rel_error_alpha"]) < tol and float(r["rel_error_c"]) < tol:
            return int(float(r["iteration"])), float(r["wall_s"])
    return None


def thresholds(hist) -> dict:
    """Iteration and seconds where both errors first fall below 1 %, 0.1 % and 0.01 %."""
    return {"to_1": first_below(hist, 0.01), "to_01": first_below(hist, 0.001), "to_001": first_below(hist, 1e-4)}


def naive_accuracy(budget, threads, out: Path) -> dict:
    """The naive baseline's row, from the same start on the same data (worker_naive_fit)."""
    saved = out / "naive" / "result.json"
    if saved.exists():
        res = json.loads(saved.read_text())
    else:
        res = call("naive_fit", threads, budget)
        saved.parent.mkdir(parents=True, exist_ok=True)
        saved.write_text(json.dumps(res))
    last = res["history"][-1] if res["history"] else {"rel_error_alpha": float("nan"), "rel_error_c": float("nan")}
    return {"label": "naive (PyTorch, Adam)", "optimizer": "naive", "device": bench_device(),
            "iterations": res["iterations"], "wall_s": res["wall_s"], "alpha_err": 100 * last["rel_error_alpha"],
            "c_err": 100 * last["rel_error_c"], **thresholds(res["history"]), "extra": ""}


def variant_override(entry: str) -> str:
    """A ``+key=value`` of an --optimizers entry as a command-line override: a bare key is the
    optimizer's (rows=512: optimizer.rows=512), a dotted one is the whole config's
    (loss.weights.bc=0)."""
    key = entry.split("=", 1)[0]
    return entry if "." in key else f"optimizer.{entry}"


def accuracy(budget, threads, optimizers, out: Path, noise_best=True):
    exe = str(Path(sys.executable).parent / "crowd-pinn-train")
    store = f"sqlite:///{out.resolve()}/mlflow.db"
    rows = []

    def one(name, extra, label):
        d = out / label.replace("+", "_").replace("=", "-")  # '=' in hydra.run.dir reads as an override
        if not (d / "result.json").exists():
            cmd = [exe, f"optimizer={name}", f"trainer.max_wall_s={budget}", f"trainer.threads={threads}",
                   f"trainer.device={bench_device()}",
                   "trainer.progress=false", f"hydra.run.dir={d}", f"tracking.uri={store}", *extra]
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if p.returncode != 0:
                why = (p.stderr.strip().splitlines() or ["?"])[-1][:200]
                r = {"label": label, "optimizer": name, "failed": why, "extra": " ".join(extra)}
                rows.append(r)
                print(json.dumps(r), flush=True)
                return r
        hist = list(csv.DictReader(open(d / "history.csv")))
        res = json.loads((d / "result.json").read_text())
        r = {"label": label, "optimizer": name, "device": bench_device(), "iterations": res["iterations"],
             "wall_s": res["wall_s"],
             "alpha_err": 100 * res["rel_error"]["alpha"], "c_err": 100 * res["rel_error"]["c"],
             **thresholds(hist), "extra": " ".join(extra)}
        rows.append(r)
        print(json.dumps(r), flush=True)
        return r

    for entry in optimizers:  # NAME or NAME+key=value+...: a variant of the run's config
        name, *extra = entry.split("+")
        one(name, [variant_override(e) for e in extra], entry)
    rows.append(naive_accuracy(budget, threads, out))
    print(json.dumps(rows[-1]), flush=True)
    if noise_best:
        ours = [r for r in rows if r["optimizer"] != "naive"]
        clean = [r for r in ours if r.get("to_01")] or [r for r in ours if "failed" not in r]
        best = min(clean, key=lambda r: (r.get("to_01") or (1e9, 1e9))[1])
        one(best["optimizer"], [*best["extra"].split(), "noise=gaussian", "noise.level=0.2"], f"{best['label']}_noise20")
        one("adam", ["noise=gaussian", "noise.level=0.2"], "adam_noise20")
    return rows


# ----------------------------------------------------------------------------- tables
def _fmt(x, f="{:.2f}"):
    return "–" if x is None else f.format(x)


def accuracy_table(rows) -> str:
    """Iterations / seconds to each accuracy, and the naive baseline's seconds over this row's."""
    naive = next((r for r in rows if r["optimizer"] == "naive"), None)
    keys = ("to_1", "to_01", "to_001")
    lines = ["| run | device | iterations in the budget | wall s | alpha err % | c err % | to 1 %: it. / s | "
             "to 0.1 %: it. / s | to 0.01 %: it. / s | naive s / this s (1 %, 0.1 %, 0.01 %) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    at = lambda v: "–" if not v else f"{v[0]} / {v[1]:.0f}"

    def ratio(r, k):
        if naive is None or not r.get(k):
            return "–"
        if not naive.get(k):
            return f"> {naive['wall_s'] / r[k][1]:.1f}"  # the baseline never got there in its budget
        return f"{naive[k][1] / r[k][1]:.1f}"
    for r in rows:
        if "failed" in r:
            lines.append(f"| {r['label']} | {r.get('device', 'cpu')} | failed: {r['failed']} | | | | | | | |")
            continue
        lines.append(f"| {r['label']} | {r.get('device', 'cpu')} | {r['iterations']} | {r['wall_s']:.0f} | "
                     f"{r['alpha_err']:.3f} | {r['c_err']:.3f} | " + " | ".join(at(r.get(k)) for k in keys)
                     + " | " + ", ".join(ratio(r, k) for k in keys) + " |")
    return "\n".join(lines) + "\n"


def tables(res: dict) -> dict[str, str]:
    out = {}
    peak = {p["threads"]: p["gflops"] for p in res.get("peak", [])}
    if peak:
        out["PEAK"] = ("| threads | matmul GFLOP/s (float32, 2048³) |\n|---|---|\n"
                       + "\n".join(f"| {t} | {g:.0f} |" for t, g in sorted(peak.items())) + "\n")
    if res.get("step"):
        lines = ["| network | device | threads | allocator | naive ms | reverse | ours | compiled | values-only bound | "
                 "ours: x naive | GFLOP / it (naive, ours) | ours GFLOP/s (% of peak) | floor ms | cpu/wall (naive, ours) |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in res["step"]:
            t = s["times"]
            n, o = t["naive"]["min_ms"], t["ours"]["min_ms"]
            comp = t.get("compiled", {}).get("min_ms")
            gf = s["flops"]["ours"] / 1e9
            pk = peak.get(s["threads"])
            rate = gf / (o / 1e3)
            lines.append(f"| {s['arch']} | {s.get('device', 'cpu')} | {s['threads']} | {s['allocator']} | {n:.2f} | "
                         f"{t['reverse']['min_ms']:.2f} | {o:.2f} | {_fmt(comp)} | "
                         f"{_fmt(t.get('bound', {}).get('min_ms'))} | **{n / o:.2f}** | "
                         f"{s['flops']['naive'] / 1e9:.3f}, {gf:.3f} | {rate:.0f}"
                         + (f" ({100 * rate / pk:.0f} %)" if pk else "") + f" | {_fmt(gf / pk * 1e3 if pk else None)} | "
                         f"{t['naive']['cpu_per_wall']:.2f}, {t['ours']['cpu_per_wall']:.2f} |")
        s0 = res["step"][0]
        out["STEP"] = "\n".join(lines) + (
            f"\n\nPoints per iteration: {s0['points']}. Same numerics: at equal weights the naive loss is "
            f"{s0['loss_naive']:.6e} and crowd_pinn's {s0['loss_ours']:.6e}. Times are the minimum over 7 "
            "interleaved rounds of 10 steps (ms per step).\n")
    if res.get("solver"):
        out["SOLVER"] = ("| grid | time steps | wall s | cell updates / s |\n|---|---|---|---|\n"
                         + "\n".join(f"| {g['grid'][0]} x {g['grid'][1]} | {g['steps']} | {g['wall_s']:.1f} | "
                                     f"{g['cell_updates_per_s']:.3g} |" for g in res["solver"]) + "\n")
    if res.get("memory"):
        out["MEMORY"] = ("| step | resident after building (MiB) | peak after 50 steps (MiB) |\n|---|---|---|\n"
                         + "\n".join(f"| {m['variant']} | {m['built_mib']:.0f} | {m['peak_mib']:.0f} |"
                                     for m in res["memory"]) + "\n")
    if res.get("overhead"):
        o = res["overhead"]
        out["OVERHEAD"] = (f"| iterations | bare steps (s) | trainer.fit (s) | overhead |\n|---|---|---|---|\n"
                           f"| {o['iterations']} | {o['bare_s']:.2f} | {o['fit_s']:.2f} | {100 * o['overhead']:.1f} % |\n")
    if res.get("accuracy"):
        out["ACCURACY"] = accuracy_table(res["accuracy"])

    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker")
    ap.add_argument("--args", default="[]")
    ap.add_argument("--sections", default="peak,step,solver,memory,overhead,accuracy")
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--archs", default="3x64,3x128,5x64")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile of the closure")
    ap.add_argument("--budget", type=float, default=240.0, help="wall seconds per optimizer (accuracy)")
    ap.add_argument("--optimizers", default="adam,lbfgs,adam_lbfgs,natgrad,lm,kfac,ekfac",
                    help="accuracy: NAME or NAME+key=value+... (a bare key is the optimizer's, natgrad+rows=512; "
                         "a dotted one the config's, natgrad+loss.weights.bc=0)")
    ap.add_argument("--out", type=Path, default=ROOT / "study" / "performance")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "performance.md")
    ap.add_argument("--no-noise", action="store_true", help="accuracy: skip the two runs on 20 %% noisy data")
    ap.add_argument("--device", default=None, help="cpu (default), cuda or auto: where step and accuracy run")
    a = ap.parse_args()
    if a.device:
        os.environ["CROWD_PINN_BENCH_DEVICE"] = a.device  # the workers inherit it
    if a.worker:
        print(json.dumps(WORKERS[a.worker](*json.loads(a.args))))
        return
    a.out.mkdir(parents=True, exist_ok=True)
    saved = a.out / "results.json"
    res = json.loads(saved.read_text()) if saved.exists() else {}
    sections = a.sections.split(",")
    if "peak" in sections:
        res["peak"] = [call("peak", t) for t in a.threads]
    if "step" in sections:
        res["step"] = []
        for t in a.threads:
            for alloc in ("default", "tuned"):
                for arch in a.archs.split(","):
                    if alloc == "default" and arch != "3x64":
                        continue
                    res["step"].append(call("step", t, alloc, arch, a.compile and arch == "3x64"))
                    print(json.dumps(res["step"][-1]["times"]), flush=True)
    if "solver" in sections:
        res["solver"] = call("solver", 1)
    if "memory" in sections:
        res["memory"] = [call("memory", v, 1) for v in ("naive", "ours")]
    if "overhead" in sections:
        res["overhead"] = call("overhead", max(a.threads))
    if "accuracy" in sections:
        res["accuracy"] = accuracy(a.budget, max(a.threads), a.optimizers.split(","), a.out, not a.no_noise)
    saved.write_text(json.dumps(res, indent=1))
    blocks = tables(res)
    for k, v in blocks.items():
        print(f"\n{k}\n{v}")
    replace_blocks(a.docs, blocks)


if __name__ == "__main__":
    main()
