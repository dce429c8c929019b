"""Directories a command writes, and the rule that protects everything else: a command replaces
only files it wrote itself.

A command that writes a directory (``crowd-pinn-simulate +out=DIR``, ``crowd-pinn-convert
+out=DIR``, the synthetic-data cache) leaves a manifest in it, ``.crowd_pinn-manifest.json``,
listing the files it wrote. A later command may replace exactly those files. A directory that
holds anything and has no manifest belongs to the user: it is refused in one sentence, before a
single byte is written there. Nothing is ever removed but a file the manifest lists.

Each file is written to a temporary name in the target directory and moved into place with
``os.replace``, so a crash leaves either the old file or the new one, never half of one; the
manifest is written last.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable

from crowd_pinn.core.errors import ConfigError

__all__ = ["MANIFEST", "OwnedDir", "check_writable", "claim_run_dir", "owned_files", "write_manifest"]

MANIFEST = ".crowd_pinn-manifest.json"


def owned_files(directory: Path) -> list[str] | None:
    """The file names the manifest of ``directory`` lists, or None where it has no manifest."""
    path = Path(directory) / MANIFEST
    if not path.is_file():
        return None
    try:
        names = json.loads(path.read_text(encoding="utf-8")).get("files", [])
    except (ValueError, AttributeError, UnicodeDecodeError):
        raise ConfigError(f"{path}: the manifest is unreadable; delete that directory yourself or choose "
                          "another +out") from None
    return [n for n in names if isinstance(n, str) and "/" not in n and n not in ("", ".", "..")]


def check_writable(directory, key: str = "+out") -> Path:
    """``directory`` as a Path when a command may write there: new, empty, or written by crowd_pinn
    (it has the manifest). Else one sentence naming the directory, the key and the fix."""
    d = Path(directory).expanduser()
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{key}={directory}: {d} is a file, not a directory; choose a new directory for {key}")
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
        self.dir = check_writable(directory, key)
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
    previous = owned_files(d)
    hydra_own = {".hydra", MANIFEST} | ({hydra_log} if hydra_log else set())
    foreign = sorted(p.name for p in d.iterdir() if p.name not in hydra_own and p.name not in (previous or []))
    if previous is None and foreign:
        raise ConfigError(f"hydra.run.dir={directory}: {d.resolve()} already holds files that crowd_pinn did not "
                          f"write ({', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}), and a run never "
                          "replaces those; choose a new directory for hydra.run.dir (nothing was written)")
    write_manifest(d, command, (previous or []) + list(files))
    return d


def write_manifest(directory: Path, command: str, names: list[str]):
    """The manifest of ``directory``, atomically: who wrote it and the files it may replace."""
    tmp = directory / f".tmp-{os.getpid()}-{MANIFEST}"
    tmp.write_text(json.dumps({"written_by": command, "files": list(dict.fromkeys(names))}, indent=1),
                   encoding="utf-8")
    os.replace(tmp, directory / MANIFEST)
