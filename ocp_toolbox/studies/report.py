"""Keep the generated blocks of ``results/README.md`` in step with the studies' ``table.md``.

The README is prose written by hand around blocks that are copied from files written by the
studies::

    <!-- BEGIN results/pi_vs_T/table.md -->
    ...  (replaced by that file's text)
    <!-- END results/pi_vs_T/table.md -->

The path after BEGIN is relative to the repository root (:func:`repository_root`: the
nearest directory above the README that holds ``pyproject.toml``, else the README's parent's
parent), so that it reads like the path a user would open; ``README.md`` at the root and
``results/README.md`` both work. :func:`refresh` rewrites the blocks (atomically);
:func:`stale_blocks` lists the blocks that differ from their files (``ocp-toolbox report
--check``, used by the tests), so that no number in the README is typed by hand.
"""
from __future__ import annotations

import re
from pathlib import Path

from ..errors import ConfigError
from ..io import write_text

_BLOCK = re.compile(r"(<!-- BEGIN (?P<path>[^ ]+) -->\n)(?P<body>.*?)(<!-- END (?P=path) -->)",
                    re.S)


def repository_root(readme: Path) -> Path:
    """The directory the block paths of ``readme`` are relative to."""
    for d in readme.resolve().parents:
        if (d / "pyproject.toml").is_file():
            return d
    return readme.resolve().parent.parent


_BEGIN = re.compile(r"^<!-- BEGIN (?P<path>[^ ]+) -->$", re.M)     # a marker on its own line


def _render(readme: Path) -> tuple[str, str, list[str]]:
    text = readme.read_text(encoding="utf-8")
    root = repository_root(readme)
    stale: list[str] = []
    closed = {m.start() for m in _BLOCK.finditer(text)}
    for m in _BEGIN.finditer(text):
        if m.start() not in closed:     # a block whose END is missing or misspelt
            raise ConfigError(f"<!-- BEGIN {m.group('path')} --> has no matching "
                              f"<!-- END {m.group('path')} --> after it", str(readme),
                              m.group("path"))

    def sub(m: re.Match) -> str:
        src = root / m.group("path")
        if not src.is_file():
            raise ConfigError(f"the block's file {src} does not exist (run the study that "
                              f"writes it)", str(readme), m.group("path"))
        body = src.read_text(encoding="utf-8")
        if not body.endswith("\n"):
            body += "\n"
        if body != m.group("body"):
            stale.append(m.group("path"))
        return m.group(1) + body + m.group(4)
    return text, _BLOCK.sub(sub, text), stale


def stale_blocks(readme: Path | str) -> list[str]:
    """Paths of the blocks whose text differs from their file."""
    return _render(Path(readme))[2]


def refresh(readme: Path | str) -> list[str]:
    """Copy every block's file into the README; return the paths that changed."""
    readme = Path(readme)
    if not readme.is_file():
        raise ConfigError("file not found", str(readme))
    old, new, stale = _render(readme)
    if new != old:
        write_text(readme, new)
    return stale


def blocks(readme: Path | str) -> list[str]:
    return [m.group("path") for m in _BLOCK.finditer(Path(readme).read_text(encoding="utf-8"))]
