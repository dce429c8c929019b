"""Turn a composed config into the objects of one run: data, model, network, sampler, problem,
optimizer stages. Everything named in the config is looked up in a registry."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import torch

from crowd_pinn.data.dataset import Dataset
from crowd_pinn.core.config_checks import non_negative_int, positive_float, positive_int
from crowd_pinn.core.errors import ConfigError
from crowd_pinn.pinn.networks import NETWORKS
from crowd_pinn.data.noise import NOISE
from crowd_pinn.data.observe import OBSERVATIONS, observed_share
from crowd_pinn.optim.weighting import WEIGHTINGS
from crowd_pinn.optim.base import build_optimizer
from crowd_pinn.model import EFFECTS, CrowdModel, get_effect, simulation_only, wall_distance_function
from crowd_pinn.pinn.problem import PinnProblem
from crowd_pinn.core.runtime import resolve_device
from crowd_pinn.pinn.samplers import SAMPLERS
from crowd_pinn.data.sources import open_source

__all__ = ["MIN_HELDOUT_ROWS", "MIN_TRAINING_ROWS", "RunData", "build_problem", "build_stages", "check_command", "check_trainer", "declared_model", "iteration_budget", "load_data", "refuse_simulation_only",
           "thin_data_warnings"]

log = logging.getLogger(__name__)


@dataclass
class RunData:
    dataset: Dataset
    train: np.ndarray
    heldout: np.ndarray
    initial: np.ndarray
    source: str
    notes: list
    warnings: list = field(default_factory=list)

    def log_notes(self, log):
        """The data's notes to the log as info, its warnings (thin data) as warnings."""
        for note in self.notes:
            log.info(note)
        for warning in self.warnings:
            log.warning(warning)


def check_command(c: dict) -> None:
    """crowd-pinn-train's values that need no data (its trainer's), checked before the run folder."""
    check_trainer(c["trainer"])


def check_trainer(tr: dict) -> dict:
    """The trainer group with every value checked and in its type (one sentence per bad key)."""
    out = dict(tr)
    out["seed"] = non_negative_int(tr.get("seed", 0), "trainer.seed")
    out["checkpoint_every"] = non_negative_int(tr.get("checkpoint_every") or 0, "trainer.checkpoint_every")
    if tr.get("threads") is not None:
        out["threads"] = positive_int(tr["threads"], "trainer.threads")
    if tr.get("max_wall_s") is not None:
        out["max_wall_s"] = positive_float(tr["max_wall_s"], "trainer.max_wall_s")
    for key in ("progress", "figures"):
        if not isinstance(tr.get(key, True), bool):
            raise ConfigError(f"trainer.{key} must be true or false, got {tr.get(key)!r}")
    return out


def iteration_budget(c: dict) -> tuple[int, int]:
    """(iterations, log_every): trainer's, or the optimizer's own when it carries them (the
    second-order methods take few, slow steps)."""
    it = positive_int(c["trainer"].get("iterations"), "trainer.iterations")
    if c["optimizer"].get("iterations") is not None:
        it = positive_int(c["optimizer"]["iterations"], "optimizer.iterations")
    every = positive_int(c["trainer"].get("log_every"), "trainer.log_every")
    if c["optimizer"].get("log_every") is not None:
        every = positive_int(c["optimizer"]["log_every"], "optimizer.log_every")
    return it, every


def load_data(cfg: dict, seed: int) -> RunData:
    d = cfg["data"]
    if d.get("runs"):
        raise ConfigError(f"data.runs = {list(d['runs'])}: a fit over several runs with shared parameters is "
                          "crowd-pinn-forecast's (calibration by simulation); the PINN fits the one run data.run, "
                          "so leave data.runs unset here")
    ds, source, notes = open_source(d)
    rng = np.random.default_rng(seed)
    obs = ds.observations
    heldout = ds.heldout
    window = d.get("heldout_window")
    if window:  # hold out a whole later time window (measured data: forecast, not interpolate)
        ta, tb = (float(v) for v in window)
        inside = (obs[:, 0] >= ta) & (obs[:, 0] <= tb)
        if not inside.any() or inside.all():
            raise ConfigError(f"data.heldout_window {list(window)} must contain some observations but not all; "
                              f"the data span t = {obs[:, 0].min():.3g} to {obs[:, 0].max():.3g} s")
        heldout, obs = obs[inside], obs[~inside]
        notes.append(f"held out the {int(inside.sum())} observations with {ta:g} <= t <= {tb:g} s (data.heldout_window)")
    elif heldout is None:
        frac = float(d.get("heldout_fraction", 0.1))
        if not 0 <= frac < 1:
            raise ConfigError(f"data.heldout_fraction must lie in [0, 1), got {frac}")
        perm = rng.permutation(len(obs))
        n_h = max(1, int(round(frac * len(obs)))) if frac > 0 and len(obs) > 1 else 0
        heldout, obs = obs[perm[:n_h]], obs[perm[n_h:]]
        notes.append(f"held out {n_h} of the observations at random (data.heldout_fraction={frac})")
    n = d.get("n_observations")
    if n is not None:
        n = positive_int(n, "data.n_observations")
        if n < len(obs):
            obs = obs[np.sort(rng.choice(len(obs), n, replace=False))]
    warnings = thin_data_warnings(len(obs), len(heldout), source)
    initial = ds.initial
    if initial is None:
        t0, t1 = ds.scenario.domain["t"]
        times = np.unique(obs[:, 0])
        window = float(d.get("initial_window", 0.02)) * (t1 - t0)
        initial = obs[obs[:, 0] <= max(times[0], t0) + window]
        notes.append(f"no initial.csv: the IC term uses the {len(initial)} observations with t <= "
                     f"{max(times[0], t0) + window:.3g} s")
    return RunData(ds, obs, heldout, initial, source, notes, warnings)


MIN_TRAINING_ROWS = 100  # (alpha, c) and a network of thousands of weights: far fewer rows fit nothing
MIN_HELDOUT_ROWS = 10    # fewer held-out rows give an RMSE that says little


def thin_data_warnings(n_train: int, n_heldout: int, source: str) -> list[str]:
    """What a run should say about a data set too small to trust its numbers."""
    out = []
    if n_train < MIN_TRAINING_ROWS:
        out.append(f"{source}: only {n_train} training observation(s); with fewer than {MIN_TRAINING_ROWS} the "
                   "identified parameters mean little")
    if n_heldout == 0:
        out.append(f"{source}: no observations are held out, so the run reports no held-out RMSE; set "
                   "data.heldout_fraction (e.g. 0.1) or data.heldout_window")
    elif n_heldout < MIN_HELDOUT_ROWS:
        out.append(f"{source}: only {n_heldout} held-out observation(s); the held-out RMSE is a rough estimate")
    return out


def refuse_simulation_only(effects, key: str) -> None:
    """One sentence for an effect the PINN cannot fit (it reads a simulation's start state)."""
    named = [e for e in effects if e in EFFECTS.names() and simulation_only(e)]
    if named:
        raise ConfigError(f"{key}: {named[0]} reads the start state of a simulation, which a PINN fit has not; use it in "
                          f"crowd-pinn-forecast's models or the loop on measured data (diagnosis.fitter=simulation)")


def declared_model(ident: dict, sc, effects=None) -> CrowdModel:
    """The model to fit: identify.effects (or ``effects``), identify.constants (values for the
    effects' constants, e.g. gamma) and identify.train_constants (constants to train)."""
    effects = list(ident.get("effects") or []) if effects is None else list(effects)
    refuse_simulation_only(effects, "identify.effects")
    try:
        return CrowdModel(sc.v_max, sc.v0, effects, dict(ident.get("constants") or {}),
                          tuple(ident.get("train_constants") or ()),
                          wall_distance=wall_distance_function(sc.domain, sc.boundaries, sc.obstacles))
    except KeyError as e:
        raise ConfigError(f"identify: {e.args[0]}") from None


def build_problem(cfg: dict, data: RunData, seed: int) -> PinnProblem:
    sc = data.dataset.scenario
    model = declared_model(cfg["identify"], sc)
    lo = [sc.domain["x"][0], sc.domain["y"][0], sc.domain["t"][0]]
    hi = [sc.domain["x"][1], sc.domain["y"][1], sc.domain["t"][1]]
    torch.manual_seed(seed)
    net = NETWORKS.build(cfg["model"], lo=lo, hi=hi)
    name = cfg["optimizer"].get("dtype") or cfg["trainer"].get("dtype", "float32")
    if name not in ("float32", "float64"):
        raise ConfigError(f"dtype '{name}' is unknown; set trainer.dtype (or optimizer.dtype) to float32 or float64")
    dtype = {"float32": torch.float32, "float64": torch.float64}[name]
    device = resolve_device(cfg["trainer"].get("device", "auto"))
    net = net.to(device=device, dtype=dtype)
    sampler = SAMPLERS.build(cfg["sampler"], seed=seed)
    noise = NOISE.build(cfg["noise"])
    train = noise(data.train, np.random.default_rng([seed, 1]))
    train, mask = OBSERVATIONS.build(cfg.get("observe") or {"name": "full"})(train, np.random.default_rng([seed, 2]))
    init = dict(cfg["identify"]["init"])
    for e in model.effects:  # effect parameters start from the effect's own small default
        eff = get_effect(e)
        for k in eff.parameters:
            if k in model.parameter_names and k not in init:
                init[k] = model.constants.get(k, eff.constants.get(k, eff.init.get(k)))
    for name in model.parameter_names:
        if name not in init:
            raise ConfigError(f"identify.init has no initial value for '{name}'; add identify.init.{name}=VALUE")
        if not float(init[name]) > 0:
            raise ConfigError(f"identify.init.{name} must be positive (parameters are positive), got {init[name]}")
    return PinnProblem(net, model, train, data.initial, sampler, sc.domain, sc.boundaries,
                       dict(cfg["loss"]["weights"]), init, sc.obstacles, dtype, obs_mask=mask, device=device,
                       weighting=WEIGHTINGS.build(cfg["loss"]), observed_share=observed_share(mask, len(data.train)),
                       series=data.dataset.series)


def build_stages(cfg: dict, problem: PinnProblem, iterations: int):
    """One optimizer, or ``optimizer.stages``: a list of optimizer configs each with ``iterations``
    (the last stage gets the rest of trainer.iterations)."""
    ocfg = dict(cfg["optimizer"])
    stage_cfgs = ocfg.get("stages") or [ocfg]
    stages, used = [], 0
    for i, s in enumerate(stage_cfgs):
        s = dict(s)
        n = s.pop("iterations", None)
        n = iterations - used if (i == len(stage_cfgs) - 1 or n is None) else min(int(n), iterations - used)
        if n < 0:
            raise ConfigError("optimizer.stages ask for more iterations than trainer.iterations")
        stages.append((build_optimizer(s, problem, n), n))
        used += n
    return stages
