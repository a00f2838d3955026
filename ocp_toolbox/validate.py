"""Small validators for values read from TOML tables or passed from Python.

Each takes the ``source`` (file name) and the dotted ``key`` so that its error names both.

Plausible ranges
----------------
Beyond being finite, the numbers of a problem file must be plausible for a manipulator: a value
outside these ranges (SI units) is taken for a typing mistake and refused, before it can overflow
in a backend (T = 1e300 did) or make a solve meaningless. The bounds are far outside any real
arm, so they never get in the way of one:

* horizon ``boundary.T``: MIN_HORIZON <= T <= MAX_HORIZON (1e-3 s to 1e5 s, about 28 h);
* positions ``boundary.q0``, ``qT``, ``robot.locked``: magnitude <= MAX_POSITION (1e3 rad or m);
* velocities ``boundary.v0``, ``vT``: <= MAX_VELOCITY (1e4 rad/s or m/s);
* model parameters ``robot.theta``, ``inertia`` (kg m², N m) and ``viscous_friction``
  (N m s): <= MAX_PARAMETER (1e6);
* ``robot.omega``: <= MAX_FREQUENCY (1e4 1/s);
* ``robot.gravity``: <= MAX_GRAVITY (1e3 m/s², about 100 g);
* ``constraints.torque_max``: <= MAX_TORQUE (1e9 N m or N);
* ``solver.nodes``, ``--nodes``: <= MAX_NODES (1e9), an absolute bound; the size guards refuse
  far less when the estimated memory or time exceeds their limits.

URDF masses, inertias and lengths have their own bounds (:mod:`ocp_toolbox.models.urdf_check`);
other resolutions (steps, segments) are limited by the size guards (:mod:`ocp_toolbox.guards`),
which ``--allow-large`` turns off.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import ConfigError

_MISSING = object()

MIN_HORIZON = 1e-3
MAX_HORIZON = 1e5
MAX_POSITION = 1e3
MAX_VELOCITY = 1e4
MAX_PARAMETER = 1e6
MAX_FREQUENCY = 1e4
MAX_GRAVITY = 1e3
MAX_TORQUE = 1e9
MAX_NODES = 10 ** 9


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
             nonnegative: bool = False, bound: float | None = None, unit: str = "") -> float:
    """A finite real number (ints accepted, booleans refused); ``bound``: the largest plausible
    magnitude (in ``unit``), beyond which the value is refused as a typing mistake."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"expected a number, got {type(value).__name__} {value!r}", source, key)
    try:
        value = float(value)
    except OverflowError:          # a Python int beyond the float range
        raise ConfigError(f"expected a finite number, got an integer of {len(str(abs(value)))} "
                          "digits", source, key) from None
    if not math.isfinite(value):
        raise ConfigError(f"expected a finite number, got {value}", source, key)
    if positive and value <= 0:
        raise ConfigError(f"expected a number > 0, got {value}", source, key)
    if nonnegative and value < 0:
        raise ConfigError(f"expected a number >= 0, got {value}", source, key)
    if bound is not None and abs(value) > bound:
        unit = f" {unit}" if unit else ""
        raise ConfigError(f"expected a magnitude <= {bound:g}{unit} (the largest plausible value; "
                          f"a larger one is taken for a typing mistake), got {value:g}", source,
                          key)
    return value


def as_horizon(value: Any, source: str, key: str = "boundary.T") -> float:
    """A horizon T in [MIN_HORIZON, MAX_HORIZON] seconds."""
    T = as_float(value, source, key)
    if T <= 0:
        raise ConfigError(f"expected a horizon T > 0, got {T:g}", source, key)
    if not MIN_HORIZON <= T <= MAX_HORIZON:
        raise ConfigError(f"expected a horizon {MIN_HORIZON:g} s <= T <= {MAX_HORIZON:g} s "
                          f"(the plausible range; beyond it the arithmetic of the backends "
                          f"overflows or loses every digit), got {T:g}", source, key)
    return T


def as_int(value: Any, source: str, key: str, *, minimum: int | None = None,
           maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"expected an integer, got {type(value).__name__} {value!r}", source, key)
    value = int(value)
    if minimum is not None and value < minimum:
        raise ConfigError(f"expected an integer >= {minimum}, got {value}", source, key)
    if maximum is not None and value > maximum:
        raise ConfigError(f"expected an integer <= {maximum}, got {value}", source, key)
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
              positive: bool = False, nonnegative: bool = False, bound: float | None = None,
              unit: str = "") -> np.ndarray:
    """A 1-D array of finite floats; a scalar is accepted when ``size`` is 1. ``bound`` and
    ``unit`` as for :func:`as_float`, for every entry."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        value = [value]
    if isinstance(value, np.ndarray):
        if value.ndim > 1:
            raise ConfigError(f"expected a list of numbers, got an array of shape {value.shape}",
                              source, key)
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"expected a list of numbers, got {type(value).__name__} {value!r}",
                          source, key)
    if size is not None and len(value) != size:
        raise ConfigError(f"expected a vector of length {size}, got length {len(value)}",
                          source, key)
    out = np.array([as_float(v, source, key, positive=positive, nonnegative=nonnegative,
                             bound=bound, unit=unit) for v in value], dtype=float)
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


_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def env_flag(name: str, default: bool) -> bool:
    """The yes/no environment variable ``name`` (1/0, true/false, yes/no, on/off, any case;
    ``default`` when unset or empty); a ConfigError names the variable for any other word."""
    import os
    text = os.environ.get(name, "").strip().lower()
    if not text:
        return default
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise ConfigError(f"expected one of {', '.join(_TRUE + _FALSE)}, got "
                      f"{os.environ[name]!r}", "environment", name)

