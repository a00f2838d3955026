"""The problems of a study: loaded once per content, and the digest that names them in case ids.

:func:`load` keeps each loaded :class:`~ocp_toolbox.problem.Problem` in an
:mod:`ocp_toolbox.cache` cache keyed by the problem file's path, bytes and the overrides, and
checks on every use that the robot files it was built from (a URDF, also one of ``[plant.robot]``)
still have the content it was built with: an edited problem or URDF file is reloaded.

:func:`problem_hash` is the part of a case id that names its problem: the SHA-1 of the problem
file's bytes and of the overrides, plus the URDF robot's digest. The ``[plant]`` and
``[controller]`` tables are not read by a solve, so when they are the last tables of the file
the bytes from the first of them on (and the blank lines before it) are left out: adding the paper's gains to a problem file
does not change the ids of the cases that only solve it (a tracking study puts the tables it
uses in its overrides, so its ids follow them).
"""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from ..cache import cache, digest

_PROBLEMS = cache("study problems", maxsize=64)
_TRACKING_HEADER = re.compile(rb"^\[(plant|controller)(\.[^\]]*)?\][ \t]*(#.*)?\r?$", re.M)
_ANY_HEADER = re.compile(rb"^\[", re.M)


def _robot_models(problem):
    yield problem.model
    robot = problem.tables.get("plant", {}).get("robot")
    if robot is not None:
        yield robot


def _robot_files_unchanged(problem) -> bool:
    """True when every URDF the problem was built from still has the bytes it was built with."""
    for model in _robot_models(problem):
        sha = getattr(model, "urdf_sha256", "")
        path = getattr(model, "path", None)
        if sha and path:
            try:
                if hashlib.sha256(Path(path).read_bytes()).hexdigest() != sha:
                    return False
            except OSError:
                return False
    return True


def load(file, overrides: dict):
    """The validated Problem of ``file`` with dotted-key ``overrides`` (cached by content)."""
    from ..config import load_problem
    file = Path(file)
    key = digest(str(file), file.read_bytes(), json.dumps(overrides, sort_keys=True))
    problem = _PROBLEMS.get(key, lambda: load_problem(file, overrides=overrides))
    if not _robot_files_unchanged(problem):
        problem = load_problem(file, overrides=overrides)
        _PROBLEMS.put(key, problem)
    return problem


def solve_bytes(data: bytes) -> bytes:
    """The bytes of a problem file that a solve depends on: all of them, unless the
    ``[plant]``/``[controller]`` tables come last, then the bytes before the first of them (the
    blank lines before it left out, one newline kept)."""
    first = _TRACKING_HEADER.search(data)
    if first is None:
        return data
    tail = data[first.start():]
    headers = _ANY_HEADER.finditer(tail)
    if all(_TRACKING_HEADER.match(tail, m.start()) for m in headers):
        return data[:first.start()].rstrip() + b"\n"
    return data


def problem_hash(file, overrides: dict, problem) -> str:
    """The 16 hex digits that name a (problem file, overrides) in case ids (module docstring)."""
    h = hashlib.sha1(solve_bytes(Path(file).read_bytes()))
    h.update(json.dumps(overrides, sort_keys=True).encode())
    from ..models.urdf import UrdfModel
    if isinstance(problem.model, UrdfModel):     # the robot's files are part of the problem
        h.update(repr(problem.model.key).encode())
    return h.hexdigest()[:16]
