"""Directories a command writes, and the rule that protects everything else: a command replaces
only files it wrote itself.

A command that writes a directory (``crowd-pinn-simulate +out=DIR``, ``crowd-pinn-convert
+out=DIR``, the synthetic-data cache) leaves a manifest in it, ``.crowd_pinn-manifest.json``,
listing the files it wrote. A later command may replace exactly those files. A directory that
holds anything and has no manifest belongs to the user: it is refused in one sentence, before a
single byte is written there. Nothing is ever removed but a file the manifest lists.

The manifest also says what the directory is for: a data set (simulate, convert, the cache), a
command's run (train, diagnose, forecast) or a report. A command writes only into a directory made
for its own purpose, so ``crowd-pinn-simulate +out=<a training run's folder>`` is refused, and a
run directory is reused only by the command that made it.

A run directory is claimed with an exclusive lock (``.crowd_pinn-lock``, ``flock``) that the
command holds until it exits: a second command that lands in the same folder at the same time is
refused before it writes a file, and the lock goes with the process however it ends.

Each file is written to a temporary name in the target directory and moved into place with
``os.replace``, so a crash leaves either the old file or the new one, never half of one; the
manifest is written last.
"""
from __future__ import annotations

import atexit
import json
import logging
import os
from pathlib import Path
from typing import Callable

from crowd_pinn.core.errors import ConfigError

__all__ = ["LOCK", "MANIFEST", "OwnedDir", "check_writable", "claim_run_dir", "manifest_writer", "other_command",
           "owned_files", "purpose_of", "write_manifest"]

MANIFEST = ".crowd_pinn-manifest.json"
LOCK = ".crowd_pinn-lock"
# what a command's directory is for; any other command (the synthetic-data cache included) writes data sets
RUN_COMMANDS = ("crowd-pinn-train", "crowd-pinn-diagnose", "crowd-pinn-forecast")
REPORT_COMMANDS = ("crowd-pinn-report",)
_held_locks: dict[str, object] = {}  # run directory -> its lock file, open for this process's life


def purpose_of(command: str) -> str:
    """'run', 'report' or 'dataset': what a directory written by ``command`` holds."""
    return "run" if command in RUN_COMMANDS else "report" if command in REPORT_COMMANDS else "dataset"


def _read_manifest(directory: Path) -> dict | None:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict):
            raise ValueError
    except (ValueError, UnicodeDecodeError):
        raise ConfigError(f"{path}: the manifest is unreadable; delete that directory yourself or choose "
                          "another +out") from None
    return manifest


def manifest_writer(directory) -> str | None:
    """The command whose manifest ``directory`` holds, or None where it has none."""
    manifest = _read_manifest(Path(directory))
    return None if manifest is None else str(manifest.get("written_by", ""))


def _other_purpose(directory: Path, command: str, key: str) -> str | None:
    """One sentence when ``directory`` was written by a command of another purpose than ``command``
    (a training run's folder given to simulate), else None."""
    writer = manifest_writer(directory)
    if writer is None or purpose_of(writer) == purpose_of(command):
        return None
    what = {"run": "the run directory of", "report": "the report of", "dataset": "a data set written by"}
    return (f"{key}={directory}: {Path(directory).resolve()} is {what[purpose_of(writer)]} {writer}, and "
            f"{command} never writes into another command's folder; choose a new or empty directory for "
            f"{key} (nothing was written)")


def owned_files(directory: Path) -> list[str] | None:
    """The file names the manifest of ``directory`` lists, or None where it has no manifest."""
    manifest = _read_manifest(Path(directory))
    if manifest is None:
        return None
    names = manifest.get("files", [])
    names = names if isinstance(names, list) else []
    return [n for n in names if isinstance(n, str) and "/" not in n and n not in ("", ".", "..")]


def check_writable(directory, key: str = "+out", command: str = "crowd-pinn-simulate") -> Path:
    """``directory`` as a Path when ``command`` may write there: new, empty, or written by a crowd_pinn
    command of the same purpose (its manifest says so). Else one sentence naming the directory, the
    key and the fix."""
    d = Path(directory).expanduser()
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{key}={directory}: {d} is a file, not a directory; choose a new directory for {key}")
    other = _other_purpose(d, command, key) if d.is_dir() else None
    if other:
        raise ConfigError(other)
    if d.is_dir() and owned_files(d) is None and any(d.iterdir()):
        raise ConfigError(f"{key}={directory}: {d.resolve()} already holds files that crowd_pinn did not write, "
                          f"and a command never replaces those; choose a new or empty directory for {key} "
                          "(nothing was written)")
    return d


class OwnedDir:
    """Write files into a directory that :func:`check_writable` accepts; ``close`` writes the
    manifest and removes the files of the previous manifest that were not written again (a stale
    ``heldout.csv`` would otherwise be read as part of the new data set)."""

    def __init__(self, directory, command: str, key: str = "+out"):
        self.dir = check_writable(directory, key, command)
        self.command = command
        self.previous = owned_files(self.dir) or []
        self.written: list[str] = []
        self.dir.mkdir(parents=True, exist_ok=True)

    def write(self, name: str, writer: Callable[[Path], None]) -> Path:
        """Call ``writer(path)`` on a temporary file with the same suffix, then move it to ``name``."""
        target = self.dir / name
        tmp = self.dir / f".tmp-{os.getpid()}-{name}"
        try:
            writer(tmp)
            os.replace(tmp, target)
        finally:
            if tmp.exists():
                tmp.unlink()
        if name not in self.written:
            self.written.append(name)
        self._write_manifest(self.previous + self.written)  # a crash from here on still knows our files
        return target

    def close(self) -> Path:
        for name in self.previous:
            if name not in self.written and (self.dir / name).is_file():
                (self.dir / name).unlink()
        self._write_manifest(self.written)
        return self.dir

    def _write_manifest(self, names: list[str]):
        write_manifest(self.dir, self.command, names)


def claim_run_dir(directory, command: str, files: list[str], hydra_log: str | None = None) -> Path:
    """Make a run directory (hydra.run.dir) this command's before it writes ``files`` there: it may
    hold only what Hydra itself put there first (``.hydra/`` and the job's log) and what a crowd_pinn
    manifest lists; a directory with anyone else's files is refused before anything is written.
    The manifest then lists ``files`` (a resumed or reused run adds to its own)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    other = other_command(d, command)
    if other:
        raise ConfigError(other)
    previous = owned_files(d)
    hydra_own = {".hydra", MANIFEST, LOCK} | ({hydra_log} if hydra_log else set())
    foreign = sorted(p.name for p in d.iterdir() if p.name not in hydra_own and p.name not in (previous or []))
    if previous is None and foreign:
        raise ConfigError(f"hydra.run.dir={directory}: {d.resolve()} already holds files that crowd_pinn did not "
                          f"write ({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}), and a run never "
                          "replaces those; choose a new directory for hydra.run.dir (nothing was written)")
    _lock(d, command)  # after the checks: a refused folder gets no lock file
    write_manifest(d, command, (previous or []) + list(files))
    logging.getLogger("crowd_pinn").info(f"run directory: {d.resolve()}")
    return d


def other_command(directory: Path, command: str) -> str | None:
    """One sentence when the run directory ``directory`` is another command's (its manifest names
    it), else None: a run directory is reused only by the command that made it."""
    writer = manifest_writer(directory) if Path(directory).is_dir() else None
    if writer is None or writer == command:
        return None
    return (f"hydra.run.dir={directory}: {Path(directory).resolve()} is the folder of {writer}, and {command} never "
            "writes into another command's folder; choose a new directory for hydra.run.dir (nothing was written)")


def _lock(directory: Path, command: str):
    """Hold ``directory``'s lock until this process exits, or refuse in one sentence when another
    live process holds it (a second launch that landed in the same folder)."""
    import fcntl

    key = str(directory.resolve())
    if key in _held_locks:
        return
    handle = open(directory / LOCK, "a+", encoding="utf-8")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise ConfigError(f"the run directory {directory.resolve()} is in use by {holder}; two commands never "
                          "write into one folder: set hydra.run.dir to a new directory (nothing was written)") from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{command} (pid {os.getpid()} on {os.uname().nodename})")
    handle.flush()
    _held_locks[key] = handle
    atexit.register(handle.close)  # the lock goes with the process; closing it at exit says so


def write_manifest(directory: Path, command: str, names: list[str]):
    """The manifest of ``directory``, atomically: who wrote it and the files it may replace."""
    tmp = directory / f".tmp-{os.getpid()}-{MANIFEST}"
    tmp.write_text(json.dumps({"written_by": command, "purpose": purpose_of(command),
                               "files": list(dict.fromkeys(names))}, indent=1),
                   encoding="utf-8")
    os.replace(tmp, directory / MANIFEST)
