"""The values of study files, parsed and checked: backend names, starts, nodes rules, sweeps of
T, continuation steps. Shared by the one study-file loader (:mod:`.spec`, every kind) and the
golden-file spec (:mod:`.regression`).

Backend names: a name registered in :data:`ocp_toolbox.backends.BACKENDS`, or a backend known
to the toolbox whose optional extra is not installed (:func:`optional_backends`): its cases are
recorded as ``unavailable`` with the ``pip install`` that brings it. Any other name (a
misspelling such as ``"chfee"``) is a ConfigError naming the key and the choices.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

from ..errors import ConfigError
from ..validate import as_float, as_int, as_str, check_keys, require_table

NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]*$")

#: backends the toolbox knows whose code comes with an optional extra: name -> extra. Merged
#: with ``ocp_toolbox.backends.OPTIONAL_BACKENDS`` when the registry declares one; a name that
#: is registered (the extra is installed) is not optional.
OPTIONAL_BACKENDS: dict[str, str] = {}


def optional_backends() -> dict[str, str]:
    """Known backends that are not installed: name -> the extra that installs them."""
    from .. import backends
    out = dict(getattr(backends, "OPTIONAL_BACKENDS", {}))
    out.update(OPTIONAL_BACKENDS)
    return {name: extra for name, extra in out.items() if name not in backends.BACKENDS}


def unavailable_message(name: str) -> str:
    """Why a known backend's cases are ``unavailable``, and how to install it."""
    extra = optional_backends().get(name)
    if extra is None:
        return f"backend {name!r} is not installed"
    return (f"backend {name!r} needs the optional extra [{extra}]: pip install "
            f"'ocp-toolbox[{extra}]'")


def base_backend(label: str) -> str:
    """The registered backend of a study's backend label: ``"chfe@paper"`` is a *variant* of
    ``chfe`` (its options in ``[options."chfe@paper"]``), shown as its own row."""
    return label.split("@", 1)[0]


def check_backend(name, src: str, key: str) -> str:
    """A backend name that is registered or known-optional, or a variant ``NAME@TAG`` of one
    (TAG: letters, digits, ``_`` and ``-``); else a ConfigError with the choices."""
    from ..backends import BACKENDS
    name = as_str(name, src, key)
    base, at, tag = name.partition("@")
    if at and not re.fullmatch(r"[A-Za-z0-9_-]+", tag):      # "chfe@" too: an empty TAG
        raise ConfigError(f"a backend variant is NAME@TAG, TAG letters, digits, _ or -; got "
                          f"{name!r}", src, key)
    if base in BACKENDS or base in optional_backends():
        return name
    name = base
    known = list(BACKENDS) + [f"{b} (extra [{e}])" for b, e in optional_backends().items()]
    raise ConfigError(f"unknown backend {name!r}; expected one of: {', '.join(known)}", src, key)


@dataclass(frozen=True)
class NodesRule:
    """``nodes`` as a function of T: a fixed integer, or ceil(per_second · T) clipped to
    [min, max]."""

    fixed: int | None = None
    per_second: float | None = None
    min: int = 1
    max: int | None = None
    #: instead of a resolution, the PI tolerance the backend chooses its resolution for
    pi_tol: float | None = None

    def __call__(self, T: float) -> int | None:
        if self.pi_tol is not None:
            return None
        if self.fixed is not None:
            return self.fixed
        n = max(self.min, math.ceil(self.per_second * T - 1e-9))
        return n if self.max is None else min(n, self.max)

    def describe(self, name: str = "N") -> str:
        if self.pi_tol is not None:
            return f"pi_tol = {self.pi_tol:g}"
        if self.fixed is not None:
            return f"{name} = {self.fixed}"
        text = f"{name} = ceil({self.per_second:g}·T)"
        if self.min > 1:
            text = f"{name} = max({self.min}, ceil({self.per_second:g}·T))"
        if self.max is not None:
            text += f", at most {self.max}"
        return text

    def key(self):
        if self.pi_tol is not None:
            return ["pi_tol", self.pi_tol]
        return None if self.fixed is not None else [self.per_second, self.min, self.max]


@dataclass(frozen=True)
class Continuation:
    """Step control of continuation in T; ``per_backend`` overrides it for some backends."""

    max_step: float | None = None
    min_step: float | None = None
    per_backend: tuple = ()         # ((backend, Continuation), ...)

    def for_backend(self, backend: str) -> "Continuation":
        for name in (backend, base_backend(backend)):
            for b, c in self.per_backend:
                if b == name:
                    return c
        return Continuation(self.max_step, self.min_step)


def backends(value, src, key: str = "backends") -> list[str]:
    """``"all"`` (every registered backend) or a list of known backend names."""
    from ..backends import BACKENDS
    if value == "all":
        return list(BACKENDS)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError('expected "all" or a non-empty list of backend names', src, key)
    out = []
    for i, b in enumerate(value):
        b = check_backend(b, src, f"{key}[{i}]")
        if b in out:
            raise ConfigError(f"backend {b!r} listed twice", src, f"{key}[{i}]")
        out.append(b)
    return out


def starts(value, src) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError('expected a non-empty list of "cold", "continuation", "warm:BACKEND"',
                          src, "starts")
    out = []
    for i, s in enumerate(value):
        s = as_str(s, src, f"starts[{i}]")
        ok = s in ("cold", "continuation") or (s.startswith("warm:")
                                                and NAME_RE.match(s[5:] or "-"))
        if not ok:
            raise ConfigError(f'expected "cold", "continuation" or "warm:BACKEND", got {s!r}',
                              src, f"starts[{i}]")
        if s.startswith("warm:"):
            check_backend(s[5:], src, f"starts[{i}]")
        if s in out:
            raise ConfigError(f"start {s!r} listed twice", src, f"starts[{i}]")
        out.append(s)
    return out


def stop_after(value, src) -> dict:
    key = "stop_after_failures"
    if isinstance(value, Mapping):
        out = {}
        for b, v in value.items():
            if b != "default":
                check_backend(b, src, f"{key}.{b}")
            out[b] = as_int(v, src, f"{key}.{b}", minimum=0)
        return out
    return {"default": as_int(value, src, key, minimum=0)}


def continuation(value, src, key, default: Continuation) -> Continuation:
    """``{max_step, min_step}`` plus optional ``{BACKEND = {max_step, min_step}}`` tables."""
    table = dict(require_table(value, src, key))
    per = dict(default.per_backend)
    for b in [k for k, v in table.items() if isinstance(v, Mapping)]:
        check_backend(b, src, f"{key}.{b}")
        base = per.get(b, Continuation(default.max_step, default.min_step))
        per[b] = continuation(table.pop(b), src, f"{key}.{b}", base)
    check_keys(table, ["max_step", "min_step"], src, key)
    mx = default.max_step
    mn = default.min_step
    if "max_step" in table:
        mx = as_float(table["max_step"], src, f"{key}.max_step", positive=True)
    if "min_step" in table:
        mn = as_float(table["min_step"], src, f"{key}.min_step", positive=True)
    if mx is not None and mn is not None and mn > mx:
        raise ConfigError(f"expected min_step <= max_step, got {mn} > {mx}", src,
                          f"{key}.min_step")
    return Continuation(mx, mn, tuple(sorted(per.items())))


def values(value, src, key) -> tuple[float, ...]:
    """A number, a list of numbers, a range table {start, stop, step} (stop included), or a list
    mixing numbers and range tables."""
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError("expected at least one value", src, key)
    out: list[float] = []
    for i, item in enumerate(items):
        k = f"{key}[{i}]" if isinstance(value, list) else key
        if isinstance(item, Mapping):
            check_keys(item, ["start", "stop", "step"], src, k)
            for part in ("start", "stop", "step"):
                if part not in item:
                    raise ConfigError("missing key of a range {start, stop, step}", src,
                                      f"{k}.{part}")
            a = as_float(item["start"], src, f"{k}.start")
            b = as_float(item["stop"], src, f"{k}.stop")
            h = as_float(item["step"], src, f"{k}.step", positive=True)
            if b < a:
                raise ConfigError(f"expected stop >= start, got {b} < {a}", src, f"{k}.stop")
            count = int(math.floor((b - a) / h + 1e-9))
            if count > 100000:
                raise ConfigError(f"range has {count + 1} values; expected at most 100001",
                                  src, k)
            out.extend(round(a + j * h, 10) for j in range(count + 1))
        else:
            out.append(as_float(item, src, k))
    for i, v in enumerate(out):
        if v <= 0:
            raise ConfigError(f"expected horizons T > 0, got {v}", src, key)
    if len(set(out)) != len(out):
        raise ConfigError("the values repeat", src, key)
    return tuple(out)


def nodes(value, src, key):
    """An integer, a list of integers (a sweep), or {per_second, min, max}."""
    if isinstance(value, Mapping):
        check_keys(value, ["per_second", "min", "max"], src, key)
        if "per_second" not in value:
            raise ConfigError("missing key of a nodes rule {per_second, min, max}", src,
                              f"{key}.per_second")
        ps = as_float(value["per_second"], src, f"{key}.per_second", positive=True)
        mn = as_int(value.get("min", 1), src, f"{key}.min", minimum=1)
        mx = None
        if "max" in value:
            mx = as_int(value["max"], src, f"{key}.max", minimum=mn)
        return NodesRule(None, ps, mn, mx)
    if isinstance(value, list):
        if not value:
            raise ConfigError("expected at least one integer", src, key)
        vals = tuple(as_int(v, src, f"{key}[{i}]", minimum=1) for i, v in enumerate(value))
        if len(set(vals)) != len(vals):
            raise ConfigError("the values repeat", src, key)
        return vals
    return NodesRule(fixed=as_int(value, src, key, minimum=1))



def pi_tols(value, src, key) -> tuple[float, ...]:
    """``pi_tol`` of a [[problem]]: a number or a list of numbers (a sweep), each a relative PI
    tolerance (:func:`ocp_toolbox.backends.accuracy.check_pi_tol`)."""
    from ..backends.accuracy import check_pi_tol
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError("expected a number or a non-empty list of numbers", src, key)
    out = tuple(check_pi_tol(v, src, f"{key}[{i}]" if isinstance(value, list) else key)
                for i, v in enumerate(items))
    if len(set(out)) != len(out):
        raise ConfigError("the values repeat", src, key)
    return out
