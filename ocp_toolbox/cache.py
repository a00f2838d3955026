"""The one place where the toolbox keeps what it builds once per process.

Building CasADi functions for a model, or a transcription for a mesh, costs far more than using
them, so they are kept. Every such store is a :class:`Cache` created here (:func:`cache`), keyed
by a *content digest* of what determines the result (:func:`digest`), never by ``id()``: two
equal models share their functions and a changed model never sees stale ones.

A :class:`Cache` is thread-safe. Two threads asking for the same missing key build it once (the
second waits); different keys build in parallel. What is cached must be immutable once built, or
carry its own locking: per-solve work buffers belong in per-call workspaces (Crocoddyl's
model/data split), not in a cached object.

``ocp_toolbox.cache.clear()`` empties every cache (benchmarks time cold builds with it).
"""
from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np

__all__ = ["Cache", "cache", "clear", "digest", "caches"]


class Cache:
    """A thread-safe LRU map ``key -> value`` whose values are built on first use.

    Parameters
    ----------
    name : str
        Shown by :func:`caches` (what is cached).
    maxsize : int or None
        Entries kept; the least recently used is dropped beyond it. ``None``: unbounded.
    """

    def __init__(self, name: str, maxsize: int | None = 64):
        self.name = name
        self.maxsize = maxsize
        self._data: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()
        self._building: dict[Hashable, threading.Lock] = {}

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The value for ``key``, calling ``build()`` once if it is missing."""
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
            key_lock = self._building.setdefault(key, threading.Lock())
        with key_lock:
            with self._lock:
                if key in self._data:
                    self._data.move_to_end(key)
                    return self._data[key]
            value = build()          # outside the cache lock: builds of other keys go on
            with self._lock:
                self._data[key] = value
                self._building.pop(key, None)
                if self.maxsize is not None:
                    while len(self._data) > self.maxsize:
                        self._data.popitem(last=False)
        return value

    def peek(self, key: Hashable, default: Any = None) -> Any:
        """The cached value, or ``default``; builds nothing."""
        with self._lock:
            return self._data.get(key, default)

    def put(self, key: Hashable, value: Any) -> None:
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            if self.maxsize is not None:
                while len(self._data) > self.maxsize:
                    self._data.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._data

    def __repr__(self) -> str:
        return f"Cache({self.name!r}, {len(self)} entries, maxsize={self.maxsize})"


_CACHES: dict[str, Cache] = {}
_REGISTRY_LOCK = threading.Lock()


def cache(name: str, maxsize: int | None = 64) -> Cache:
    """The process-wide cache called ``name`` (created on first use)."""
    with _REGISTRY_LOCK:
        if name not in _CACHES:
            _CACHES[name] = Cache(name, maxsize)
        return _CACHES[name]


def caches() -> dict[str, Cache]:
    """Every cache of the process, by name."""
    with _REGISTRY_LOCK:
        return dict(_CACHES)


def clear() -> None:
    """Empty every cache (the next use rebuilds)."""
    for c in caches().values():
        c.clear()


def _feed(h, obj) -> None:
    if obj is None or isinstance(obj, (bool, int, float, complex, str)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, bytes):
        h.update(b"bytes:" + obj + b";")
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"nd:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    elif isinstance(obj, (np.integer, np.floating, np.bool_)):
        _feed(h, obj.item())
    elif isinstance(obj, (list, tuple)):
        h.update(f"{type(obj).__name__}[{len(obj)}](".encode())
        for item in obj:
            _feed(h, item)
        h.update(b")")
    elif isinstance(obj, dict):
        h.update(f"dict[{len(obj)}](".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
        h.update(b")")
    elif isinstance(obj, (set, frozenset)):
        _feed(h, sorted(obj, key=repr))
    else:
        raise TypeError(f"digest: cannot hash {type(obj).__name__} by content")


def digest(*parts: Any, size: int = 20) -> str:
    """A hex digest of ``parts`` by content (numbers, strings, bytes, arrays, and nested
    lists, tuples, dicts of them); equal content gives an equal digest across processes."""
    h = hashlib.sha256()
    for p in parts:
        _feed(h, p)
    return h.hexdigest()[:size]
