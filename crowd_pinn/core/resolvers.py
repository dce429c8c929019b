"""The OmegaConf resolvers the shipped configs use, registered before any config is resolved."""
from __future__ import annotations

import hashlib
import os
import secrets

from omegaconf import OmegaConf

__all__ = ["MAX_DIR_NAME", "folder_name", "register_resolvers", "unique_token"]

MAX_DIR_NAME = 120  # a sweep job's folder name; file systems stop at 255 bytes


def unique_token() -> str:
    """Eight random hex digits: two launches in the same second (on one machine or on many nodes of
    a cluster) get different run folders; one in 4 billion pairs would share a token, and then the
    run directory's lock (core.owned_dir.claim_run_dir) refuses the second."""
    return secrets.token_hex(4)


def folder_name(text: str) -> str:
    """``text`` as a folder name of at most :data:`MAX_DIR_NAME` characters: a long override list
    (a sweep job's ``override_dirname``) keeps its start and a hash of the whole, so two jobs
    still get different folders."""
    text = str(text).replace("/", "_")
    if len(text) <= MAX_DIR_NAME:
        return text
    return f"{text[:MAX_DIR_NAME - 9]}-{hashlib.sha1(text.encode()).hexdigest()[:8]}"


def register_resolvers():
    """``${cwd:}``: the launch directory, absolute (the default MLflow store lives there).
    ``${uid:}``: :func:`unique_token`, cached per config like Hydra's ``${now:}``, so every
    resolution of one run's config (and a sweep's jobs, whose configs share the launcher's resolver
    cache, also after a SLURM requeue) names the same folder. ``${folder:TEXT}``:
    :func:`folder_name`."""
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd())
    if not OmegaConf.has_resolver("uid"):
        OmegaConf.register_new_resolver("uid", unique_token, use_cache=True)
    if not OmegaConf.has_resolver("folder"):
        OmegaConf.register_new_resolver("folder", folder_name)
