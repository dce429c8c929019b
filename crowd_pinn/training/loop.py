"""The training loop: optimizer steps on the problem's residual closure, with a progress bar,
collocation resampling and a metric history recorded every ``log_every`` iterations."""
from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from crowd_pinn.training import checkpoint as ckpt
from crowd_pinn.core.errors import CrowdPinnError, Interrupted
from crowd_pinn.training.metrics import rel_errors

__all__ = ["BAR_REFRESH_S", "History", "NonFiniteLoss", "fit"]

BAR_REFRESH_S = 0.5  # the progress bar redraws (and reads loss and parameters) at most this often


class NonFiniteLoss(CrowdPinnError):
    pass


@dataclass
class History:
    rows: list[dict] = field(default_factory=list)

    def add(self, row: dict):
        self.rows.append(row)

    def column(self, key):
        return [r[key] for r in self.rows if key in r]


class _Interrupts:
    """SIGINT, SIGTERM and SIGUSR2 (a batch system's warning before the time limit) set a flag that
    the loop reads between steps, so a checkpoint is never taken in the middle of a step (a line
    search leaves trial weights in place while it runs)."""

    def __init__(self):
        self.signum, self.old = None, {}

    def __enter__(self):
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR2):
            try:
                self.old[s] = signal.signal(s, self._flag)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def _flag(self, signum, frame):
        self.signum = signum

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)


def fit(problem, stages, iterations: int, log_every: int = 100, truth=None, progress=True, on_log=None,
        checkpoint: Path | None = None, checkpoint_every: int = 0, start: tuple | None = None,
        stop_after: int | None = None, max_wall_s: float | None = None):
    """Run ``stages`` [(optimizer, n_iterations)] in turn for ``iterations`` in total.

    Returns (History, final terms dict). Stops with :class:`NonFiniteLoss` naming the iteration and
    the term when a loss term turns NaN or infinite (the last checkpoint, from finite weights, is
    kept). Writes ``checkpoint`` every ``checkpoint_every`` iterations and when SIGINT or SIGTERM
    or SIGUSR2 arrive (then raises :class:`Interrupted`, a KeyboardInterrupt). ``start`` = (iteration, history rows) continues a run
    whose state :func:`checkpoint.restore` has put back. ``stop_after`` ends the fit early, with a
    checkpoint, after that many iterations in all; ``max_wall_s`` ends it, with a checkpoint, once
    the fit has run that many wall seconds (a time-boxed run, e.g. for time-to-accuracy).
    """
    if max_wall_s is not None and float(max_wall_s) <= 0:
        raise CrowdPinnError(f"trainer.max_wall_s must be positive (or null), got {max_wall_s}")
    hist = History()
    it = 0
    if start is not None:
        it, hist.rows = start[0], list(start[1])
    bar = tqdm(total=iterations, initial=it, disable=not progress, dynamic_ncols=True, mininterval=BAR_REFRESH_S)
    terms, loss, t0, shown = {}, float("nan"), time.perf_counter(), -math.inf
    wall0 = hist.rows[-1].get("wall_s", 0.0) if hist.rows else 0.0
    save = lambda: checkpoint is not None and ckpt.save(checkpoint, ckpt.capture(problem, stages, it, hist.rows))
    try:
        with _Interrupts() as irq:
            start = 0
            for opt, n in stages:
                for _ in range(max(it - start, 0), n):
                    if opt.resample_ok and problem.sampler.due(it):
                        problem.resample()
                    problem.weighting.update(problem, it)
                    loss, terms = opt.step(problem.residuals)
                    bad = [k for k, v in terms.items() if not math.isfinite(v)]
                    if bad or not math.isfinite(loss):
                        kept = f"; the last checkpoint is kept at {checkpoint}" if checkpoint and checkpoint.exists() else ""
                        raise NonFiniteLoss(f"the loss term '{(bad or ['total'])[0]}' became non-finite at iteration "
                                            f"{it + 1}; lower optimizer.lr or check the data for extreme values{kept}")
                    it += 1
                    timed_out = max_wall_s is not None and time.perf_counter() - t0 >= float(max_wall_s)
                    if it % log_every == 0 or it == iterations or it == 1 or timed_out:
                        vals = problem.values()
                        row = {"iteration": it, "loss": loss, **{f"loss_{k}": v for k, v in terms.items()},
                               **{f"weight_{k}": v for k, v in problem.weights.items()},
                               **vals, **rel_errors(vals, truth), "wall_s": wall0 + time.perf_counter() - t0}
                        hist.add(row)
                        if on_log:
                            on_log(row)
                    if progress and time.monotonic() - shown >= BAR_REFRESH_S:  # the bar's values, never stale
                        bar.set_postfix(loss=f"{loss:.3e}", **{k: f"{v:.4f}" for k, v in problem.values().items()},
                                        refresh=False)
                        shown = time.monotonic()
                    bar.update(1)
                    if checkpoint_every and it % checkpoint_every == 0:
                        save()
                    if irq.signum is not None:
                        save()
                        raise Interrupted(irq.signum, f"{signal.Signals(irq.signum).name} at iteration {it}"
                                          + (f"; checkpoint {checkpoint}" if checkpoint else ""))
                    if timed_out or (stop_after is not None and it >= stop_after):
                        save()
                        return hist, terms
                start += n
    finally:
        bar.close()
    return hist, terms
