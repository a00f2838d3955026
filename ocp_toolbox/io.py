"""Atomic file output: results are written to a temporary file and renamed into place, so that
an interrupted run never leaves a half-written file behind."""
from __future__ import annotations

import csv
import errno
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np


#: the temporary files of the writes in progress (removed by :func:`discard_pending`)
_PENDING: set[str] = set()


def discard_pending() -> None:
    """Remove the temporary files of the writes in progress: for a process about to end with
    ``os._exit`` (a second Ctrl-C), whose ``finally`` clauses will not run."""
    for tmp in list(_PENDING):
        try:
            os.unlink(tmp)
        except OSError:
            pass
    _PENDING.clear()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: Path | str, suffix: str | None = None):
    """Yield a temporary path next to ``path``; on success it replaces ``path``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix,
                                   dir=path.parent)
    except OSError as exc:          # named by the file it was for, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    _PENDING.add(tmp)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())       # mkstemp makes 0600; results are ordinary files
        yield Path(tmp)
        os.replace(tmp, path)
        _PENDING.discard(tmp)
    except BaseException as exc:
        _PENDING.discard(tmp)
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename == tmp:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


def write_text(path: Path | str, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def json_safe(value):
    """``value`` as JSON takes it: NumPy scalars as Python numbers, non-finite floats as None
    (JSON has no NaN), containers copied (a Solution's ``--json``, a tracking result's)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def write_json(path: Path | str, data: Any) -> None:
    write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


def write_csv(path: Path | str, rows: list[dict], fields=None) -> None:
    """``rows`` (dicts) as CSV, atomically: the columns ``fields`` (default: the union of the
    rows' keys, in first-seen order), quoted where needed, None as an empty field."""
    keys = list(fields) if fields is not None else \
        (list(dict.fromkeys(k for r in rows for k in r)) or ["empty"])
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    write_text(path, buf.getvalue())


def number_or_text(text: str):
    """A cell of a CSV file as an int, else a float, else the text itself."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_csv(path: Path | str, text: tuple[str, ...] = ()) -> list[dict]:
    """The rows of a CSV file that :func:`write_csv` wrote: empty cells None (as it writes
    None), the columns ``text`` as they are, every other cell a number where it reads as one
    (:func:`number_or_text`)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return [{k: None if v == "" else v if k in text else number_or_text(v)
                 for k, v in r.items()} for r in csv.DictReader(fh)]


def save_figure(fig, path: Path | str, **kwargs) -> None:
    """``fig.savefig`` through a temporary file (the format follows ``path``'s suffix)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, **kwargs)


def check_output_path(path: Path | str, suffixes: tuple[str, ...] | None = None, *,
                      key: str | None = None, directory: bool = False) -> Path:
    """Check, before any computation, that ``path`` can be written; return it as a Path.

    ``suffixes`` (lower case, with the dot) restricts the file ending. With ``directory=True``
    the path is a results directory: it may exist (as a directory) or be created below its
    nearest existing ancestor, which must be a writable directory. Otherwise it names a file:
    not a directory nor a special file (a device, a pipe), inside a directory that exists and is
    writable, with a name short enough for the file system (the temporary file of
    :func:`atomic_path` adds 10 characters and the ending). Raises an
    :class:`~ocp_toolbox.errors.InputError` naming the path and ``key`` (the flag or dotted key
    that gave it)."""
    from .errors import InputError
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"expected a path, got {type(path).__name__} {path!r}", None,
                         key or "path")
    text = os.fspath(path)
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"expected a path, got {text!r}", None, key or "path")
    if "\x00" in text:
        raise InputError("a path cannot contain a NUL character", repr(text), key)

    def fail(message: str):
        raise InputError(message, text, key)

    p = Path(text)
    try:
        if directory:
            _check_directory(p, fail)
            return p
        _check_file(p, suffixes, fail)
    except OSError as exc:   # a name too long, a loop of symbolic links, ...
        if exc.errno == errno.ENAMETOOLONG:
            fail("a name in the path is too long for the file system")
        fail(f"cannot write here: {exc.strerror or exc}")
    return p


def _nearest_existing(p: Path) -> Path:
    probe = p
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    return probe


def _name_max(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        return 255


def _check_directory(p: Path, fail) -> None:
    if p.exists() and not p.is_dir():
        fail("is a file, expected a directory" if p.is_file() else
             "is not a directory (a special file)")
    probe = _nearest_existing(p)
    if not probe.is_dir():
        fail(f"{probe} is a file, so no directory can be created under it")
    for part in p.relative_to(probe).parts if probe != p else ():
        if len(os.fsencode(part)) > _name_max(probe):
            fail(f"the name {part[:40]!r}... is too long for the file system")
    if not os.access(probe, os.W_OK | os.X_OK):
        fail(f"cannot write in {probe} (permission denied)")


def _check_file(p: Path, suffixes, fail) -> None:
    if p.is_dir():
        fail("is a directory, expected a file name")
    if p.exists() and not p.is_file():
        fail("is not a regular file (a device, a pipe or a socket); expected a file name")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        ending = f"unknown file ending {p.suffix!r}" if p.suffix else "no file ending"
        fail(f"{ending}; expected one of {', '.join(suffixes)}")
    parent = p.parent
    if not parent.exists():
        above = _nearest_existing(parent)
        if not above.is_dir():
            fail(f"{above} is a file, so nothing can be written under it")
        fail(f"directory {parent} does not exist")
    if not parent.is_dir():
        fail(f"{parent} is a file, so nothing can be written under it" if parent.is_file()
             else f"{parent} is not a directory")
    extra = 10 + len(os.fsencode(p.suffix))     # atomic_path's ".{name}.XXXXXXXX{suffix}"
    if len(os.fsencode(p.name)) + extra > _name_max(parent):
        fail(f"the file name is too long for the file system ({len(os.fsencode(p.name))} "
             f"bytes, at most {_name_max(parent) - extra} here)")
    if not os.access(parent, os.W_OK | os.X_OK):
        fail(f"cannot write in {parent} (permission denied)")
    if p.exists() and not os.access(p, os.W_OK):
        fail("cannot overwrite it (permission denied)")


#: the figure formats matplotlib writes without extra packages
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff",
                   ".webp")
