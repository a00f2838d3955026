"""Atomic file output: results are written to a temporary file and renamed into place, so that
an interrupted run never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: Path | str, suffix: str | None = None):
    """Yield a temporary path next to ``path``; on success it replaces ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix,
                               dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())       # mkstemp makes 0600; results are ordinary files
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text(path: Path | str, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: Path | str, data: Any) -> None:
    write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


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
    the path is a results directory: it may exist (as a directory) or be created. Otherwise it
    names a file: not a directory, inside a directory that exists and is writable. Raises an
    :class:`~ocp_toolbox.errors.InputError` naming the path (``key``: the flag or dotted key)."""
    from .errors import InputError
    p = Path(path)
    text = str(path)
    if not text.strip():
        raise InputError("expected a path, got an empty string", key or "path")
    if directory:
        probe = p
        while not probe.exists():
            if probe.parent == probe:
                break
            probe = probe.parent
        if probe.exists() and not probe.is_dir():
            raise InputError(f"{probe} is a file, so {text} cannot be a directory",
                             key or text)
        if not os.access(probe, os.W_OK | os.X_OK):
            raise InputError(f"cannot write in {probe} (permission denied)", key or text)
        return p
    if p.is_dir():
        raise InputError(f"{text} is a directory, expected a file name", key or text)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(f"unknown file ending {p.suffix or '(none)'!r} of {text}; expected one "
                         f"of {', '.join(suffixes)}", key or text)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        above = parent
        while not above.exists() and above.parent != above:
            above = above.parent
        if above.exists() and not above.is_dir():
            raise InputError(f"{above} is a file, so {text} cannot be written under it",
                             key or text)
        raise InputError(f"directory {parent} does not exist", key or text)
    if not parent.is_dir():
        raise InputError(f"{parent} is not a directory", key or text)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"cannot write in {parent} (permission denied)", key or text)
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"cannot overwrite {text} (permission denied)", key or text)
    return p


#: the figure formats matplotlib writes without extra packages
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff",
                   ".webp")
