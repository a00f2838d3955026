"""Small validators for values read from TOML tables or passed from Python.

Each takes the ``source`` (file name) and the dotted ``key`` so that its error names both.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import ConfigError

_MISSING = object()


def check_keys(table: Mapping, allowed: Sequence[str], source: str, section: str) -> None:
    """Raise unless every key of ``table`` is in ``allowed``."""
    for key in table:
        if key not in allowed:
            where = f"{section}.{key}" if section else key
            raise ConfigError(f"unknown key; expected one of: {', '.join(sorted(allowed))}",
                              source, where)


def require_table(value: Any, source: str, key: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ConfigError(f"expected a table, got {type(value).__name__} {value!r}", source, key)
    return value


def as_float(value: Any, source: str, key: str, *, positive: bool = False,
             nonnegative: bool = False) -> float:
    """A finite real number (ints accepted, booleans refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"expected a number, got {type(value).__name__} {value!r}", source, key)
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"expected a finite number, got {value}", source, key)
    if positive and value <= 0:
        raise ConfigError(f"expected a number > 0, got {value}", source, key)
    if nonnegative and value < 0:
        raise ConfigError(f"expected a number >= 0, got {value}", source, key)
    return value


def as_int(value: Any, source: str, key: str, *, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"expected an integer, got {type(value).__name__} {value!r}", source, key)
    value = int(value)
    if minimum is not None and value < minimum:
        raise ConfigError(f"expected an integer >= {minimum}, got {value}", source, key)
    return value


def as_bool(value: Any, source: str, key: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"expected true or false, got {value!r}", source, key)
    return bool(value)


def as_str(value: Any, source: str, key: str, *, choices: Sequence[str] | None = None) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"expected a string, got {type(value).__name__} {value!r}", source, key)
    if choices is not None and value not in choices:
        raise ConfigError(f"expected one of {', '.join(map(repr, choices))}, got {value!r}",
                          source, key)
    return value


def as_vector(value: Any, source: str, key: str, size: int | None = None, *,
              positive: bool = False, nonnegative: bool = False) -> np.ndarray:
    """A 1-D array of finite floats; a scalar is accepted when ``size`` is 1."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        value = [value]
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"expected a list of numbers, got {type(value).__name__} {value!r}",
                          source, key)
    if size is not None and len(value) != size:
        raise ConfigError(f"expected a vector of length {size}, got length {len(value)}",
                          source, key)
    out = np.array([as_float(v, source, key, positive=positive, nonnegative=nonnegative)
                    for v in value], dtype=float)
    return out


def env_number(name: str, default: float, kind: type = float, *, positive: bool = False,
               minimum: float | None = None):
    """The number in environment variable ``name`` (``default`` when unset or empty); an
    InputError names the variable and what was expected when it is not such a number."""
    import os
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = kind(text) if kind is float else int(text, 10)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise ConfigError(f"expected {what}, got {text!r}", "environment", name) from None
    if kind is float and not math.isfinite(value):
        raise ConfigError(f"expected a finite number, got {text!r}", "environment", name)
    if positive and value <= 0:
        raise ConfigError(f"expected a number > 0, got {text!r}", "environment", name)
    if minimum is not None and value < minimum:
        raise ConfigError(f"expected a number >= {minimum}, got {text!r}", "environment", name)
    return value
