"""Size guards: refuse at once a computation whose estimated memory or time is absurd.

A resolution of 10⁷ elements, 10⁹ integrator steps or a sample period of a nanosecond is almost
always a typing mistake. Rather than fail after minutes with a ``MemoryError`` (or never), the
code that sizes a computation estimates its memory and time first and calls
:func:`check_size`, which raises an :class:`~ocp_toolbox.errors.InputError` naming the file,
the key, the estimate and the limit it exceeds.

Limits (environment variables, read at each check):

``OCP_TOOLBOX_MAX_MEMORY``
    Estimated memory allowed for one computation, bytes with an optional K, M, G or T suffix
    (default ``4G``).
``OCP_TOOLBOX_MAX_SECONDS``
    Estimated time allowed for one computation, seconds (default 3600).
``OCP_TOOLBOX_ALLOW_LARGE=1``
    Turn the guards off, as the CLI's ``--allow-large`` and :func:`allow_large` do.

The estimates are deliberately rough (within a small factor): they separate "large" from
"absurd", not 3 GB from 4 GB.
"""
from __future__ import annotations

import contextvars
import os
from contextlib import contextmanager

from .errors import ConfigError, InputError

DEFAULT_MAX_MEMORY = 4 * 1024 ** 3
DEFAULT_MAX_SECONDS = 3600.0

_ALLOW = contextvars.ContextVar("ocp_toolbox_allow_large", default=False)
_SUFFIX = {"": 1, "K": 1024, "M": 1024 ** 2, "G": 1024 ** 3, "T": 1024 ** 4}


def parse_bytes(text: str, source: str = "environment", key: str = "OCP_TOOLBOX_MAX_MEMORY") -> float:
    """``"512M"`` -> 536870912.0; an InputError names ``key`` when the text is not a size."""
    s = str(text).strip().upper().removesuffix("B")
    unit = s[-1:] if s[-1:] in _SUFFIX and s[-1:] else ""
    number = s[:-1] if unit else s
    try:
        value = float(number) * _SUFFIX[unit]
    except ValueError:
        raise ConfigError(f"expected a size such as 4G, 512M or 1000000, got {text!r}",
                          source, key) from None
    if not value > 0 or value == float("inf"):
        raise ConfigError(f"expected a size > 0, got {text!r}", source, key)
    return value


def limits() -> tuple[float, float]:
    """(bytes, seconds) allowed now."""
    from .validate import env_number
    mem = os.environ.get("OCP_TOOLBOX_MAX_MEMORY")
    max_bytes = parse_bytes(mem) if mem not in (None, "") else DEFAULT_MAX_MEMORY
    max_s = env_number("OCP_TOOLBOX_MAX_SECONDS", DEFAULT_MAX_SECONDS, float, positive=True)
    return max_bytes, max_s


def large_allowed() -> bool:
    from .validate import env_flag
    if _ALLOW.get():
        return True
    return env_flag("OCP_TOOLBOX_ALLOW_LARGE", False)


@contextmanager
def allow_large(flag: bool = True):
    """Within the block, the guards let every size through (``--allow-large``)."""
    token = _ALLOW.set(bool(flag))
    try:
        yield
    finally:
        _ALLOW.reset(token)


def human_bytes(b: float) -> str:
    for unit, size in (("TiB", 1024 ** 4), ("GiB", 1024 ** 3), ("MiB", 1024 ** 2),
                       ("KiB", 1024)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b:.0f} B"


def human_seconds(s: float) -> str:
    if s >= 86400:
        return f"{s / 86400:.3g} days"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def check_size(what: str, *, memory: float = 0.0, seconds: float = 0.0,
               source: str | None = None, key: str | None = None) -> None:
    """Raise an InputError if ``what`` is estimated to need more than the limits allow.

    ``memory`` in bytes and ``seconds`` of computing, both estimates; ``source`` and ``key``
    name where the size was asked for (a file and a dotted key, or a CLI flag)."""
    if large_allowed():
        return
    max_bytes, max_s = limits()
    over = []
    if memory > max_bytes:
        over.append(f"about {human_bytes(memory)} of memory (limit {human_bytes(max_bytes)}, "
                    "OCP_TOOLBOX_MAX_MEMORY)")
    if seconds > max_s:
        over.append(f"about {human_seconds(seconds)} of computing (limit "
                    f"{human_seconds(max_s)}, OCP_TOOLBOX_MAX_SECONDS)")
    if over:
        raise InputError(f"{what} would need {' and '.join(over)}; refused before starting. "
                         "Use a smaller size, or --allow-large (OCP_TOOLBOX_ALLOW_LARGE=1) if "
                         "you mean it", source, key)
