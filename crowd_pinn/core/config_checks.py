"""Checks of single config values: each returns the value in its proper type, or raises
:class:`ConfigError` with one sentence naming the key, the value and how to set it.

Hydra hands over what the command line said: ``sampler.n_collocation=abc`` arrives as the string
'abc', ``trainer.seed=1.5`` as a float. Nothing is rounded or cast silently: an integer key takes
an integer (or an integral float such as 1e3), a number key takes a number.
"""
from __future__ import annotations

import inspect
import math

from crowd_pinn.core.errors import ConfigError

__all__ = ["integer", "positive_int", "non_negative_int", "number", "positive_float", "fraction",
           "check_arguments", "keyword_parameters"]


def integer(value, key: str) -> int:
    """An integer; an integral float (1e3) is taken, 100.7 or 'abc' is refused."""
    if isinstance(value, bool):
        raise ConfigError(f"{key} must be an integer, got {value!r}; set it on the command line, e.g. {key}=100")
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        return int(value)
    raise ConfigError(f"{key} must be an integer, got {value!r}; set it on the command line, e.g. {key}=100")


def positive_int(value, key: str) -> int:
    n = integer(value, key)
    if n <= 0:
        raise ConfigError(f"{key} must be a positive integer, got {value!r}; set it on the command line, e.g. {key}=100")
    return n


def non_negative_int(value, key: str) -> int:
    n = integer(value, key)
    if n < 0:
        raise ConfigError(f"{key} must be an integer >= 0, got {value!r}")
    return n


def number(value, key: str) -> float:
    """A finite number (an int or a float; not a string, not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{key} must be a finite number, got {value!r}; set it on the command line, e.g. {key}=0.1")
    return float(value)


def positive_float(value, key: str) -> float:
    x = number(value, key)
    if x <= 0:
        raise ConfigError(f"{key} must be positive, got {value!r}")
    return x


def fraction(value, key: str, upper: float = 1.0) -> float:
    x = number(value, key)
    if not 0 <= x <= upper:
        raise ConfigError(f"{key} must lie in [0, {upper:g}], got {value!r}")
    return x


def keyword_parameters(fn) -> tuple[dict, bool]:
    """({name: inspect.Parameter}, open) of what ``fn`` takes by keyword. For a class whose
    ``__init__`` hands ``**kw`` on to its base class (the optimizers), the bases' parameters are
    followed up the MRO, so they count as its own; ``open`` is True where a ``**kw`` is left that no
    known signature closes (a plain function with ``**kwargs``: anything may be meant)."""
    try:
        chain = [c.__init__ for c in fn.__mro__ if "__init__" in vars(c) and c is not object] if inspect.isclass(fn) else [fn]
        if not chain:
            return {}, False
        params = {}
        for f in chain:
            sig = inspect.signature(f).parameters
            params.update({k: p for k, p in sig.items() if k not in params and k != "self"
                           and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)})
            if not any(p.kind is p.VAR_KEYWORD for p in sig.values()):
                return params, False
        return params, not inspect.isclass(fn)
    except (TypeError, ValueError):
        return {}, True


def check_arguments(fn, kwargs: dict, prefix: str) -> dict:
    """Type-check ``kwargs`` against the defaults of ``fn``'s signature (with a class's bases, see
    keyword_parameters): a parameter whose default is an int takes an integer, one whose default is
    a float takes a number. Returns the kwargs with integral floats turned into ints. Parameters
    without a typed default pass as they are."""
    params, _ = keyword_parameters(fn)
    out = dict(kwargs)
    for name, value in kwargs.items():
        p = params.get(name)
        if p is None or value is None:
            continue
        kind = _declared_type(p)
        key = f"{prefix}.{name}"
        if kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{key} must be true or false, got {value!r}")
        elif kind is int:
            out[name] = integer(value, key)
        elif kind is float:
            out[name] = number(value, key)
    return out


def _declared_type(p: inspect.Parameter):
    """bool, int or float from the annotation (a string under postponed evaluation) or else the
    default's type; None when neither says."""
    names = {"bool": bool, "int": int, "float": float, bool: bool, int: int, float: float}
    if p.annotation is not inspect.Parameter.empty:
        return names.get(p.annotation)
    if p.default is inspect.Parameter.empty or p.default is None:
        return None
    return type(p.default) if type(p.default) in (bool, int, float) else None
