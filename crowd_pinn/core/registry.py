"""A name-keyed registry: each config carries ``name:`` plus keyword arguments. It reads as a
mapping of names to entries (``in``, ``[]``, iteration over the sorted names); an unknown name fails
with the valid ones."""
from __future__ import annotations

import inspect
from typing import Any, Callable

from crowd_pinn.core.config_checks import check_arguments, keyword_parameters
from crowd_pinn.core.errors import ConfigError

__all__ = ["Registry"]


class Registry:
    """Entries by name; ``base``, where given, is the class every entry must derive from (checked
    when it registers, so a plug-in that misses part of the contract fails on import, not in a run)."""

    def __init__(self, kind: str, base: type | None = None):
        self.kind, self.base = kind, base
        self._items: dict[str, Callable] = {}

    def register(self, name: str):
        def deco(fn):
            if self.base is not None and not (inspect.isclass(fn) and issubclass(fn, self.base)):
                raise TypeError(f"the {self.kind} '{name}' must be a subclass of {self.base.__qualname__}")
            if inspect.isclass(fn) and inspect.isabstract(fn):
                missing = ", ".join(sorted(fn.__abstractmethods__))
                raise TypeError(f"the {self.kind} '{name}' does not implement {missing}")
            self._items[name] = fn
            return fn
        return deco

    def unregister(self, name: str):
        """Remove an entry (a test's temporary registration)."""
        self._items.pop(name, None)

    def names(self) -> list[str]:
        return sorted(self._items)

    def __iter__(self):
        return iter(self.names())

    def __contains__(self, name) -> bool:
        return name in self._items

    def __getitem__(self, name: str):
        return self.get(name)

    def get(self, name: str) -> Callable:
        if name not in self._items:
            raise ConfigError(f"unknown {self.kind} '{name}'; valid names: {', '.join(self.names())}")
        return self._items[name]

    def build(self, cfg: dict, **extra: Any):
        """Build from a config mapping {name: ..., **kwargs}."""
        cfg = dict(cfg)
        if "name" not in cfg:
            raise ConfigError(f"the {self.kind} config has no 'name'; valid names: {', '.join(self.names())}")
        name = cfg.pop("name")
        fn = self.get(name)
        params, open_ = keyword_parameters(fn)
        unknown = sorted(k for k in cfg if k not in params)
        if unknown and not open_:  # also a key that a base class's __init__ would refuse, deep in the build
            settings = sorted(k for k in params if k not in extra)
            raise ConfigError(f"{self.kind} '{name}' has no setting '{unknown[0]}'; its settings are "
                              f"{', '.join(settings) or 'none'} (remove the key or fix its spelling)")
        cfg = check_arguments(fn, cfg, self.kind)
        try:  # only a signature mismatch is the user's: a TypeError inside the constructor is a bug
            inspect.signature(fn).bind(**cfg, **extra)
        except TypeError as e:
            raise ConfigError(f"{self.kind} '{name}': {e}; fix the keys under '{self.kind}' in the config") from None
        return fn(**cfg, **extra)
