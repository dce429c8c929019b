"""The fits of one diagnosis: each a tracked child run under the command's and a folder of the run
directory, keyed so that a rerun of the same data and config loads it (diagnosis.reuse), and run
beside each other where the diagnosis has a second process (diagnosis.workers).

Why processes: the network is small, so a second torch thread buys little (a natgrad fit of the
diagnosis: 1.4-1.5x faster on 2 threads than on 1), while two one-thread fits on 2 cores each run
at their solo speed (docs/diagnosis.md). The fits that do not wait on each other are the refit and
its control, and the refit test's base fits from other seeds, which need only the data. A fit
started in a second process (``ChildFits.start``) is spawned, not forked (torch's thread pools do
not survive a fork), runs at its share of the threads, writes net.pt and result.json into its
folder and its child run as any fit does, and is loaded from its folder when its result is asked
for. This process's fits take the same share while a fit started elsewhere has not been waited
for, and all the threads after (the bias twin). With one process, ``start`` only defers the fit
to that moment, so a diagnosis runs the same fits either way, and a fit run at the same thread
count gets the same values (tests/test_diagnosis.py).
"""
from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import traceback
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from crowd_pinn.core.config_checks import positive_int
from crowd_pinn.core.errors import ConfigError, CrowdPinnError
from crowd_pinn.core.runtime import configure
from crowd_pinn.training.build import RunData, build_problem, build_stages, iteration_budget
from crowd_pinn.training.tracked_fit import FitPlan, tracked_fit

__all__ = ["ChildFits", "Pending", "ThreadSplit", "VERDICT_KEYS", "check_finite", "check_workers", "fit_config",
           "fit_in_process", "fit_key", "load_state", "saved_state", "seed_fit_names", "split_threads"]

log = logging.getLogger("crowd_pinn")

# diagnosis keys that cannot change a fit (the refit's verdict, the report, whether the bias twin
# runs after the rest, how many processes run the fits, the selector, how many twins and injected
# twins there are: each adds or chooses fits, none changes one): a rerun that changes one of them,
# e.g. diagnosis.refit_z, reuses the fits
VERDICT_KEYS = ("reuse", "refit_z", "refit_seeds", "refit_max_unexplained", "floor_excess", "unexplained_warn",
                "region_share", "map_times", "bias_correction", "workers", "twins", "detection", "selector")
MESSAGE_CHARS = 20_000  # a failed fit's traceback, cut to what a pipe takes without blocking the child


def fit_key(c: dict, data: RunData, name: str) -> str:
    """A fingerprint of one fit: its config (all but the keys that cannot change the fit) and the
    bytes of its data (training, held-out and initial rows). diagnosis.reuse loads a saved fit only
    when this matches, so a rerun on other data into the same directory fits again."""
    cfg = {k: v for k, v in c.items() if k not in ("tracking", "hydra")}
    cfg["trainer"] = {k: v for k, v in cfg["trainer"].items() if k not in ("progress", "threads", "resume")}
    cfg["diagnosis"] = {k: v for k, v in cfg["diagnosis"].items() if k not in VERDICT_KEYS}
    if name != "bias_twin" and isinstance(cfg["diagnosis"].get("fit"), dict):  # the last fit: its budget moves no other
        cfg["diagnosis"]["fit"] = {k: v for k, v in cfg["diagnosis"]["fit"].items() if k != "bias_twin"}
    h = hashlib.sha256(json.dumps({"name": name, "config": cfg}, sort_keys=True, default=str).encode())
    for rows in (data.train, data.heldout, data.initial):
        h.update(np.ascontiguousarray(rows, dtype=np.float64).tobytes() if rows is not None else b"none")
    return h.hexdigest()


def seed_fit_names(seed: int, count: int) -> list[str]:
    """The names (and run folders) of the refit test's base fits from the ``count`` seeds after ``seed``."""
    return [f"base_seed{seed + k}" for k in range(1, count + 1)]


def fit_config(c: dict, name: str) -> tuple[dict, int, int]:
    """(config, iterations, log_every) of the fit ``name`` (base, twin, augmented). Where the
    configured optimizer is the one diagnosis.fit names, diagnosis.fit.settings replace its keys and
    diagnosis.fit.<name> is the fit's iteration count; another optimizer keeps its own settings and
    budget (200 natgrad steps are not 200 Adam steps)."""
    fit = c["diagnosis"].get("fit") or {}
    if fit.get("optimizer") != c["optimizer"].get("name"):
        return (c, *iteration_budget(c))
    c = {**c, "optimizer": {**c["optimizer"], **(fit.get("settings") or {})}}
    iterations, log_every = iteration_budget(c)
    if fit.get(name) is not None:
        iterations = positive_int(fit[name], f"diagnosis.fit.{name}")
    return c, iterations, log_every


class ThreadSplit(NamedTuple):
    """How a diagnosis's torch threads are shared, resolved once by the command: ``processes``
    running fits at once (this one included), ``per_process`` threads each while they do, and the
    diagnosis's ``threads`` in all (this process's fits take them once no fit runs elsewhere)."""

    processes: int
    per_process: int
    threads: int


def check_workers(workers) -> int:
    """diagnosis.workers: a whole number of processes, 1 or more (one sentence otherwise)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"diagnosis.workers must be a whole number of processes running fits at once (1 or more), "
                          f"got {workers!r}")
    return workers


def split_threads(threads: int, workers) -> ThreadSplit:
    """The :class:`ThreadSplit` of ``threads`` torch threads over at most diagnosis.workers
    processes: never more threads in all than the diagnosis was given, so a one-thread diagnosis
    (a study's job, a busy machine) stays one process."""
    processes = max(1, min(check_workers(workers), int(threads)))
    return ThreadSplit(processes, max(1, int(threads) // processes), int(threads))


def check_finite(name: str, budget: str, problem):
    """One sentence where a fit ended with a parameter that is not finite: the residual regression
    and the twin cannot start from it (scipy would stop with a traceback)."""
    diverged = {k: v for k, v in problem.values().items() if not np.isfinite(v)}
    if diverged:
        raise ConfigError(f"the {name} fit diverged ({', '.join(f'{k} = {v}' for k, v in diverged.items())}); "
                          f"give it more iterations (diagnosis.fit.{budget}) or change diagnosis.fit.settings")


class Pending:
    """A fit that ``ChildFits.start`` began: ``result()`` is its problem. Deferred (one process),
    it runs when first asked for; in a second process, asking waits for that process and loads
    the fit from its folder."""

    def __init__(self, name: str, run=None, process=None, outbox=None, load=None):
        self.name, self.run, self.process, self.outbox, self.load = name, run, process, outbox, load
        self.problem, self.used = None, False

    @property
    def started(self) -> bool:
        """Whether the fit runs or ran whether or not its result is asked for (a second process)."""
        return self.process is not None

    def result(self):
        self.used = True
        if self.problem is None:
            self.problem = self.run()[0] if self.process is None else (self.wait() or self.load())
        return self.problem

    def wait(self):
        """Wait for the second process; its failure raised here as the fit's own would be."""
        if self.process is None or self.outbox is None:
            return None
        self.process.join()
        outbox, self.outbox = self.outbox, None
        kind, text = outbox.get() if not outbox.empty() else ("error", f"its process ended with code "
                                                                           f"{self.process.exitcode}")
        if kind == "interrupted":
            raise KeyboardInterrupt(f"the {self.name} fit was interrupted")
        if kind == "sentence":
            raise ConfigError(text)
        if kind == "error":
            raise RuntimeError(f"the {self.name} fit failed in its own process (diagnosis.workers): {text}")
        return None

    def stop(self):
        """End a fit still running in a second process: SIGTERM, which its tracked run turns into an
        interrupt and a KILLED run; a process that does not end in a minute is killed."""
        if self.process is None or not self.process.is_alive():
            return
        self.process.terminate()  # SIGTERM
        self.process.join(60)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


class ChildFits:
    """The fits of one diagnosis, each a tracked run under the parent and a folder of the run
    directory; a fit of the same data and config is reused (diagnosis.reuse). ``processes`` > 1
    lets ``start`` run fits in that many processes in all (this one included), ``split`` (the
    command's :class:`ThreadSplit`; default: one process with torch's threads now) sharing the
    diagnosis's threads between them while they run. Used as a context
    manager: on leaving, fits still running in other processes are waited for, or stopped when
    the diagnosis itself stopped with an error."""

    def __init__(self, c, composed, out_dir: Path, client, exp_id, parent_id, seed, split: ThreadSplit | None = None):
        self.c, self.composed, self.out, self.seed = c, composed, out_dir, seed
        self.client, self.exp, self.parent = client, exp_id, parent_id
        split = split or ThreadSplit(1, torch.get_num_threads(), torch.get_num_threads())
        self.processes, self.per_process, self.threads = split
        self.background = []

    @property
    def parallel(self) -> bool:
        return self.processes > 1

    def __enter__(self):
        return self

    def __exit__(self, kind, error, tb):
        for pending in self.background:
            pending.stop() if kind is not None else settle(pending)
        return False

    def __call__(self, name: str, data: RunData, c=None, warm=None, seed: int | None = None, budget: str | None = None):
        """The fit ``name`` of the problem ``warm``'s network (or a fresh one), from ``seed``
        (default: the run's), with the iterations of the fit ``budget`` (default: ``name``) in
        diagnosis.fit. Returns (its problem, result.json's record)."""
        if self.parallel:
            # one thread while a fit may still run in another process, all of them once every fit
            # started there has been waited for: set by the order of the loop, not by timing, so a
            # diagnosis's fits run at the same thread counts every time
            torch.set_num_threads(self.per_process if self.in_flight() else self.threads)
        return self.run(name, data, c, warm.net.state_dict() if warm is not None else None, seed, budget)

    def run(self, name: str, data: RunData, c=None, warm_net: dict | None = None, seed: int | None = None,
            budget: str | None = None):
        """As calling, with the warm start given as a network's state dict (what a process is sent)."""
        c, iterations, log_every = fit_config(c or self.c, budget or name)
        problem = build_problem(c, data, self.seed if seed is None else seed)
        if warm_net is not None:
            problem.net.load_state_dict(warm_net)
        folder = self.out / name
        folder.mkdir(parents=True, exist_ok=True)
        key = fit_key(c, data, name)
        reused = self.reuse(name, folder, key, problem) if c["diagnosis"].get("reuse") else None
        if reused is not None:
            log.info(f"[{name}] reusing the fit in {folder} (diagnosis.reuse=true)")
            check_finite(name, budget or name, problem)  # a saved fit that diverged, loaded again
            return problem, reused
        stages = build_stages(c, problem, iterations)
        log.info(f"[{name}] fitting {', '.join(problem.model.parameter_names)} on {data.source}")
        plan = FitPlan(iterations, log_every, bool(c["trainer"].get("progress", True)),
                       c["trainer"].get("checkpoint_every", 0), c["trainer"].get("max_wall_s"),
                       figures=bool(c["trainer"].get("figures", True)))
        result = tracked_fit(c, self.composed, data, problem, stages, plan, folder, self.client, self.exp, name,
                             {"mlflow.parentRunId": self.parent, "diagnosis.role": name})
        torch.save({"net": problem.net.state_dict(), "raw": {k: v.detach() for k, v in problem.raw.items()},
                    "key": key}, folder / "net.pt")
        check_finite(name, budget or name, problem)
        return problem, result

    def start(self, name: str, data: RunData, c=None, warm=None, seed: int | None = None,
              budget: str | None = None) -> Pending:
        """The fit ``name`` (as calling) begun in another process where the diagnosis has one
        free, or deferred to when its result is asked for. A saved fit that diagnosis.reuse would
        load is deferred: loading it is quicker than starting a process."""
        run = lambda: self(name, data, c, warm, seed, budget)  # noqa: E731
        if not self.parallel or self.saved(name, data, c, budget):
            return Pending(name, run=run)
        while len(self.in_flight()) >= self.processes - 1:
            settle(self.in_flight()[0])  # the oldest frees its process
        context = multiprocessing.get_context("spawn")
        outbox = context.SimpleQueue()
        spec = {"config": self.c, "composed": self.composed, "out": self.out, "exp": self.exp, "parent": self.parent,
                "seed": self.seed, "name": name, "data": data, "fit_config": c, "fit_seed": seed, "budget": budget,
                "warm_net": warm.net.state_dict() if warm is not None else None,
                "threads": self.per_process, "log_files": log_files()}
        process = context.Process(target=fit_in_process, args=(spec, outbox), name=f"crowd-pinn {name}")
        torch.set_num_threads(self.per_process)  # this process's share while the other runs
        process.start()
        log.info(f"[{name}] started in a second process (diagnosis.workers={self.processes})")
        pending = Pending(name, process=process, outbox=outbox,
                          load=lambda: self.load(name, data, c, seed, budget))
        self.background.append(pending)
        return pending

    def in_flight(self) -> list[Pending]:
        """The fits started in other processes that have not been waited for, oldest first."""
        return [p for p in self.background if p.outbox is not None]

    def saved(self, name: str, data: RunData, c=None, budget: str | None = None) -> bool:
        """Whether diagnosis.reuse would load the fit ``name`` from its folder."""
        c, _, _ = fit_config(c or self.c, budget or name)
        return bool(c["diagnosis"].get("reuse")) and saved_state(self.out / name, fit_key(c, data, name)) is not None

    def load(self, name: str, data: RunData, c=None, seed: int | None = None, budget: str | None = None):
        """The problem of a fit another process has just written into its folder."""
        c, _, _ = fit_config(c or self.c, budget or name)
        problem = build_problem(c, data, self.seed if seed is None else seed)
        if self.reuse(name, self.out / name, fit_key(c, data, name), problem) is None:
            raise RuntimeError(f"the {name} fit's process ended without writing {self.out / name / 'net.pt'}")
        log.info(f"[{name}] done in its own process; loaded from {self.out / name}")
        check_finite(name, budget or name, problem)
        return problem

    @staticmethod
    def reuse(name: str, folder: Path, key: str, problem) -> dict | None:
        """The saved result of this fit, with its network and parameters loaded into ``problem``,
        or None when there is none or it was made from other data or another config."""
        state = saved_state(folder)
        if state is None:
            return None
        if state.get("key") != key:
            log.info(f"[{name}] the fit in {folder} was made from other data or another config; fitting again")
            return None
        if set(state["raw"]) != set(problem.raw):
            return None
        load_state(problem, state)
        return json.loads((folder / "result.json").read_text())


def saved_state(folder: Path, key: str | None = None) -> dict | None:
    """The saved fit in ``folder`` (net.pt's network, parameters and key, beside its result.json),
    or None when there is none or, given ``key``, it was made from other data or another config."""
    if not ((folder / "net.pt").exists() and (folder / "result.json").exists()):
        return None
    state = torch.load(folder / "net.pt", weights_only=True)
    return state if key is None or state.get("key") == key else None


def load_state(problem, state: dict):
    """A saved fit's network and parameters (net.pt's "net" and "raw") into ``problem``."""
    problem.net.load_state_dict(state["net"])
    with torch.no_grad():
        for k, v in state["raw"].items():
            problem.raw[k].copy_(v)


def settle(pending: Pending):
    """Wait for a fit in another process that nobody may ask for (a seed fit with no refit to
    test): a failure the fit would say in one sentence is logged, and said again if it is asked
    for (its folder holds the diverged fit)."""
    try:
        pending.wait()
    except CrowdPinnError as e:
        log.warning(f"[{pending.name}] {e}")


def log_files() -> list[str]:
    """The files this process logs to (Hydra's job log), for a fit's process to append to."""
    handlers = logging.getLogger().handlers + log.handlers
    return [h.baseFilename for h in handlers if isinstance(h, logging.FileHandler)]


def fit_in_process(spec: dict, outbox):
    """A second process's body: one fit of ``spec`` (ChildFits.start) at its thread count, logging
    to the parent's log files and the console, without a progress bar (two would garble each
    other); what ended it goes to ``outbox`` as (kind, text)."""
    configure(int(spec["threads"]), "tuned")
    form = logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    for handler in [logging.StreamHandler()] + [logging.FileHandler(f) for f in spec["log_files"]]:
        handler.setFormatter(form)
        log.addHandler(handler)
    log.setLevel(logging.INFO)
    from mlflow.tracking import MlflowClient

    c = spec["config"]
    fits = ChildFits(c, spec["composed"], spec["out"], MlflowClient(c["tracking"]["uri"]), spec["exp"],
                     spec["parent"], spec["seed"])
    fc = spec["fit_config"] or c
    fc = {**fc, "trainer": {**fc["trainer"], "progress": False}}
    try:
        fits.run(spec["name"], spec["data"], fc, spec["warm_net"], spec["fit_seed"], spec["budget"])
        outbox.put(("done", ""))
    except KeyboardInterrupt:
        outbox.put(("interrupted", ""))
    except CrowdPinnError as e:
        outbox.put(("sentence", str(e)))
    except BaseException:  # noqa: BLE001 - whatever stopped the fit goes back to the diagnosis
        outbox.put(("error", traceback.format_exc()[-MESSAGE_CHARS:]))
