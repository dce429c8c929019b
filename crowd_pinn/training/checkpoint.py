"""Checkpoints: everything a run needs to continue exactly where it stopped — the weights and the
unknown parameters, the collocation points and the sampler's draw count, every optimizer's state,
torch's RNG state and the loss weighting's own (loss=ntk draws rows), the iteration and the metric history.

Written atomically (a temporary file, then os.replace), so a crash while saving leaves the previous
checkpoint intact; read with ``torch.load(weights_only=True)``: tensors and plain containers only,
nothing is unpickled.
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from crowd_pinn.core.errors import CrowdPinnError

__all__ = ["FORMAT", "CheckpointError", "capture", "load", "requeued_checkpoint", "restore", "save"]

FORMAT = 1


class CheckpointError(CrowdPinnError):
    pass


def capture(problem, stages, iteration: int, history_rows: list) -> dict:
    return {"format": FORMAT, "iteration": int(iteration),
            "net": problem.net.state_dict(), "raw": {k: v.detach().clone() for k, v in problem.raw.items()},
            "X_col": problem.X_col, "X_bc": dict(problem.X_bc), "draws": int(problem.sampler.draws),
            "optimizers": [opt.state_dict() for opt, _ in stages], "rng": torch.get_rng_state(),
            "history": [dict(r) for r in history_rows], "loss_weights": dict(problem.weights),
            "weighting": problem.weighting.state_dict()}


def save(path: Path, state: dict):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load(path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"trainer.resume={path}: no such checkpoint file; pass the checkpoint.pt of an earlier run")
    try:
        state = torch.load(p, weights_only=True, map_location="cpu")
    except Exception as e:  # a truncated file, or one that needs unpickling arbitrary objects
        raise CheckpointError(f"trainer.resume={path}: not a crowd_pinn checkpoint ({type(e).__name__}); "
                              "pass the checkpoint.pt an earlier run wrote") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"trainer.resume={path}: not a crowd_pinn checkpoint of format {FORMAT}")
    return state


def restore(problem, stages, state: dict):
    """Put ``state`` back into the problem and optimizers; returns (iteration, history rows)."""
    try:
        problem.net.load_state_dict(state["net"])
    except RuntimeError as e:
        raise CheckpointError("trainer.resume: the checkpoint's network does not match this config's model "
                              f"({str(e).splitlines()[0]}); resume with the run's own config") from None
    if set(state["raw"]) != set(problem.raw):
        raise CheckpointError(f"trainer.resume: the checkpoint identifies {sorted(state['raw'])}, this config "
                              f"{sorted(problem.raw)}; resume with the run's own identify.effects")
    if len(state["optimizers"]) != len(stages):
        raise CheckpointError("trainer.resume: the checkpoint has a different number of optimizer stages; "
                              "resume with the run's own optimizer config")
    with torch.no_grad():
        for k, v in state["raw"].items():
            problem.raw[k].copy_(v)
    # loaded on the CPU (map_location): the points go to the problem's device, whatever the saving run's
    problem.X_col = state["X_col"].to(device=problem.device, dtype=problem.dtype)
    problem.X_bc = {k: v.to(device=problem.device, dtype=problem.dtype) for k, v in state["X_bc"].items()}
    problem.sampler.draws = state["draws"]
    problem.weights.update(state.get("loss_weights", {}))  # in place: the optimizers hold this dict
    for (opt, _), s in zip(stages, state["optimizers"]):
        opt.load_state_dict(s)
    problem.weighting.load_state_dict(state.get("weighting", {}))
    torch.set_rng_state(state["rng"])
    return state["iteration"], state["history"]


def requeued_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint a requeued batch job continues from: its own run directory's
    ``checkpoint.pt``, where SLURM says this is a restart (SLURM_RESTART_COUNT >= 1: the job was
    requeued after its time-limit warning or a preemption, and comes back to the same folder)."""
    try:
        restarts = int(os.environ.get("SLURM_RESTART_COUNT", "0"))
    except ValueError:
        restarts = 0
    path = Path(run_dir) / "checkpoint.pt"
    return path if restarts >= 1 and path.is_file() else None
