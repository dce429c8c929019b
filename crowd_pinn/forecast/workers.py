"""Independent fits side by side in worker processes.

A forecast table has fits that do not wait on each other: the two starts of a ladder step (the
configured start and the last kept step's values) and the block-bootstrap replicates. With
``forecast.workers`` > 1 they run in that many spawned processes, each at ``forecast.threads``
torch threads; the results come back in the order the calls were given, so a table is the same
whatever the number of workers (the fits are deterministic). One process is the default for a
job that shares its cores (a study runs its jobs side by side).
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from typing import Callable

__all__ = ["Workers"]


def start_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(int(threads))


class Workers:
    """``run(calls)`` with calls [(function, args, kwargs)]: their results in order, run here
    (``workers`` <= 1) or in a pool of spawned processes opened on first use and closed on exit."""

    def __init__(self, workers: int = 1, threads: int = 1):
        self.workers, self.threads, self.pool = int(workers), int(threads), None

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None

    def run(self, calls: list[tuple[Callable, tuple, dict]]) -> list:
        if self.workers <= 1 or len(calls) <= 1:
            return [fn(*args, **kwargs) for fn, args, kwargs in calls]
        if self.pool is None:  # spawn: a forked torch can hang in its thread pool
            self.pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=start_worker, initargs=(self.threads,))
        futures = [self.pool.submit(fn, *args, **kwargs) for fn, args, kwargs in calls]
        return [f.result() for f in futures]


SERIAL = Workers(1)
