"""Stopping a service the tests started, with every process it spawned (not a test)."""
from __future__ import annotations

import os
import signal
import subprocess
import time

__all__ = ["stop_process_group"]


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _reap(pid: int) -> None:
    try:  # our own child: collect it, or it stays in its group as a zombie
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        pass


def stop_process_group(pid: int, grace_s: float = 60.0) -> str:
    """SIGTERM to the process group led by ``pid`` (started with ``start_new_session=True``), sent again
    every 5 s for what the service spawns while it shuts down (MLflow's server starts job consumers
    lazily), and SIGKILL to whatever is left after ``grace_s``. Returns "" when SIGTERM alone ended the
    group, else the command lines SIGKILL had to end.

    Why the repeat and the grace: on a loaded CI machine a worker still importing MLflow when the first
    SIGTERM arrives can outlive a 30 s wait, and a group left running holds the test's port."""
    deadline, resend = time.time() + grace_s, 0.0
    while time.time() < deadline:
        _reap(pid)
        if not _group_alive(pid):
            return ""
        if time.time() >= resend:
            try:
                os.killpg(pid, signal.SIGTERM)
            except ProcessLookupError:
                return ""
            resend = time.time() + 5.0
        time.sleep(0.2)
    left = subprocess.run(["pgrep", "-a", "-g", str(pid)], capture_output=True, text=True).stdout
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        return ""
    for _ in range(50):
        _reap(pid)
        if not _group_alive(pid):
            break
        time.sleep(0.1)
    return left or f"process group {pid}"
