"""The OmegaConf resolvers the shipped configs use, registered before any config is resolved."""
from __future__ import annotations

import os
import secrets

from omegaconf import OmegaConf

__all__ = ["register_resolvers", "unique_token"]


def unique_token() -> str:
    """Eight random hex digits: two launches in the same second (on one machine or on many nodes of
    a cluster) get different run folders; one in 4 billion pairs would share a token, and then the
    run directory's lock (core.owned_dir.claim_run_dir) refuses the second."""
    return secrets.token_hex(4)


def register_resolvers():
    """``${cwd:}``: the launch directory, absolute (the default MLflow store lives there).
    ``${uid:}``: :func:`unique_token`, cached per config like Hydra's ``${now:}``, so every
    resolution of one run's config (and a sweep's jobs, whose configs share the launcher's resolver
    cache, also after a SLURM requeue) names the same folder."""
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd())
    if not OmegaConf.has_resolver("uid"):
        OmegaConf.register_new_resolver("uid", unique_token, use_cache=True)
