"""Process settings for a training job: torch's intra-op threads and glibc's allocator.

Threads: trainer.threads, or when null one per job under a parallel launcher (joblib), else up to 2.
The network is small (3 x 64): intra-op threads beyond the physical cores only add fork-join cost,
and several jobs that each spin on all cores slow each other down about tenfold.

Allocator: a training step allocates and frees the same few-megabyte tensors every iteration.
glibc serves blocks above its mmap threshold with fresh mappings and trims the freed heap top back
to the system, so each step page-faults its working memory in again (about 1,900 minor faults per
reference step). ``allocator: tuned`` raises both thresholds to 1 GiB (mallopt), so freed blocks are
kept and reused; benchmarks/performance.py measures what it saves. Other C libraries: no change.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
from typing import TYPE_CHECKING

from crowd_pinn.core.errors import ConfigError

if TYPE_CHECKING:
    import torch

__all__ = ["busy_cores", "configure", "default_threads", "on_device", "resolve_device", "tune_allocator"]

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
_TUNED = False


def resolve_device(name, key: str = "trainer.device") -> "torch.device":
    """``key`` (trainer.device, forecast.device): auto (a CUDA GPU where torch sees one, else the
    CPU), cpu, cuda or cuda:N. A GPU that is not there is refused in one sentence, never silently
    replaced by the CPU."""
    import torch  # here, not at the top: a command checks its config before torch is loaded

    name = "auto" if name is None else str(name).strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or (name.startswith("cuda:") and name[5:].isdigit()):
        if not torch.cuda.is_available():
            raise ConfigError(f"{key}={name}: torch sees no CUDA GPU here (torch {torch.__version__}); "
                              f"use {key}=cpu or auto")
        index = int(name[5:]) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"{key}={name}: this machine has {torch.cuda.device_count()} CUDA device(s), "
                              f"numbered from 0; use cuda:0 to cuda:{torch.cuda.device_count() - 1}")
        return torch.device("cuda", index)
    raise ConfigError(f"{key}={name} is not a device; use auto, cpu, cuda or cuda:N")


def on_device(device):
    """A context in which torch makes new tensors on ``device`` (torch's default-device context):
    nothing on the CPU, where they land anyway, since that context intercepts every torch call
    (about 6 % more per operation on the solver's small arrays)."""
    import contextlib

    import torch

    device = torch.device(device)
    return contextlib.nullcontext() if device.type == "cpu" else device


def busy_cores(window_s: float = 0.25) -> float | None:
    """How many cores other processes keep busy now: the non-idle share of all CPUs over
    ``window_s`` seconds (/proc/stat, Linux), while this process sleeps; None elsewhere."""
    import time

    def sample():
        with open("/proc/stat") as f:
            ticks = [int(v) for v in f.readline().split()[1:]]
        return sum(ticks), ticks[3] + (ticks[4] if len(ticks) > 4 else 0)  # total, idle + iowait
    try:
        total0, idle0 = sample()
        time.sleep(window_s)
        total1, idle1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    if total1 <= total0:
        return None
    return (1 - (idle1 - idle0) / (total1 - total0)) * (os.cpu_count() or 1)


def default_threads(launcher_target: str = "", busy: float | None = None) -> int:
    """1 per job under a parallel launcher (joblib); else up to 2, less the cores other processes
    hold now (``busy``: :func:`busy_cores`): a 2-thread step beside one busy process on 2 cores ran
    75 ms against 57 ms at 1 thread (docs/performance.md)."""
    if "Joblib" in launcher_target:
        return 1
    cores = os.cpu_count() or 1
    wanted = max(1, min(2, cores))
    if busy is None:
        return wanted
    free = cores - int(busy + 0.5)
    return max(1, min(wanted, free))


def tune_allocator() -> bool:
    """Keep freed blocks in the heap (glibc mallopt); True where it took effect. Idempotent."""
    global _TUNED
    if _TUNED:
        return True
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        ok = libc.mallopt(M_MMAP_THRESHOLD, 1 << 30) == 1 and libc.mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1
    except (OSError, AttributeError):  # not glibc
        return False
    _TUNED = ok
    return ok


def configure(threads: int, allocator: str = "tuned") -> dict:
    """Apply the settings; returns what took effect."""
    if allocator not in ("tuned", "default"):
        raise ConfigError(f"trainer.allocator must be 'tuned' or 'default', got '{allocator}'")
    import torch

    torch.set_num_threads(int(threads))
    tuned = tune_allocator() if allocator == "tuned" else _TUNED
    return {"torch.threads": str(torch.get_num_threads()), "allocator": "tuned" if tuned else "default"}
