"""The OmegaConf resolvers the shipped configs use, registered before any config is resolved."""
from __future__ import annotations

import os

from omegaconf import OmegaConf

__all__ = ["register_resolvers"]


def register_resolvers():
    """``${cwd:}``: the launch directory, absolute (the default MLflow store lives there)."""
    if not OmegaConf.has_resolver("cwd"):
        OmegaConf.register_new_resolver("cwd", lambda: os.getcwd())
