"""Independent fits side by side: this process and worker processes.

A forecast table has fits that do not wait on each other: the configured-start fit of every
ladder step (the chain of warm starts needs only the steps before it), and the block-bootstrap
replicates. With ``forecast.workers`` = N > 1 they run on N processes at once: this one and N - 1
spawned workers, each at ``forecast.threads`` torch threads. The workers take the calls in the
order given; this process, when it waits for a result, runs a call that no worker has begun
itself (taken from the end of the queue, so the two ends meet), so neither side idles while work
is left. Each result comes back to the call it belongs to, so a table is the same whatever the
number of workers (the fits are deterministic). One process is the default for a job that shares
its cores (a study runs its jobs side by side).
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Callable

__all__ = ["SERIAL", "Task", "Workers"]


def start_worker(threads: int, device: str) -> None:
    import torch

    torch.set_num_threads(int(threads))
    if torch.device(device).type != "cpu":  # the device the command runs its solver on (the CPU needs no mode)
        torch.set_default_device(device)


class Task:
    """One call, run by a worker or, if none has begun it when its result is wanted (or when
    :meth:`take` is called), here."""

    def __init__(self, fn: Callable, args: tuple, kwargs: dict, future: Future | None = None):
        self.fn, self.args, self.kwargs, self.future = fn, args, kwargs, future
        self.done, self.value = False, None

    def take(self) -> bool:
        """Run the call here if no worker has begun it; True when it ran here."""
        if self.done or (self.future is not None and not self.future.cancel()):
            return False
        self.value, self.done = self.fn(*self.args, **self.kwargs), True
        return True

    def result(self):
        if not self.done and not self.take():
            self.value, self.done = self.future.result(), True
        return self.value


class Workers:
    """``submit(fn, *args, **kwargs)`` gives a :class:`Task`; ``run(calls)`` with calls
    [(function, args, kwargs)] gives their results in order. ``workers`` <= 1 runs everything
    here, when its result is wanted; more opens ``workers`` - 1 spawned processes on first use,
    closed on exit, on the default device of the moment they open (``with torch.device(...)``)."""

    def __init__(self, workers: int = 1, threads: int = 1):
        self.workers, self.threads, self.pool = int(workers), int(threads), None

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None

    def submit(self, fn: Callable, *args, **kwargs) -> Task:
        if self.workers <= 1:
            return Task(fn, args, kwargs)
        if self.pool is None:  # spawn: a forked torch can hang in its thread pool
            import torch

            self.pool = ProcessPoolExecutor(self.workers - 1, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=start_worker, initargs=(self.threads, str(torch.get_default_device())))
        return Task(fn, args, kwargs, self.pool.submit(fn, *args, **kwargs))

    def run(self, calls: list[tuple[Callable, tuple, dict]]) -> list:
        if self.workers <= 1 or len(calls) <= 1:
            return [fn(*args, **kwargs) for fn, args, kwargs in calls]
        tasks = [self.submit(fn, *args, **kwargs) for fn, args, kwargs in calls]
        for task in reversed(tasks):  # this process works from the end while the workers take the front
            task.take()
        return [task.result() for task in tasks]


SERIAL = Workers(1)
