"""Problem files (TOML) -> validated :class:`~ocp_toolbox.problem.Problem`.

A problem file has the tables::

    [robot]        model = "one_link" | "two_link" | ... plus that model's parameters
    [boundary]     T, q0, v0, qT, vT    (leave out qT and vT for an initial-value problem)
    [solver]       backend, nodes, plus options of that backend; [solver.<backend>] sub-tables
                   hold options of other backends
    [constraints]  torque_max = [...]   (optional; direct backends only)

and optionally ``name`` and ``description`` strings. Further tables (``[plant]``,
``[controller]``) are validated by the modules that register them in :data:`EXTRA_SECTIONS`.

Every error is a :class:`~ocp_toolbox.errors.ConfigError` naming the file, the key and what was
expected.
"""
from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, InputError
from .models import model_from_config
from .problem import Boundary, Problem, SolverSettings
from .validate import as_int, as_str, as_vector, check_keys, require_table

#: name -> validator(table, source) -> validated value, for tables owned by other modules
EXTRA_SECTIONS: dict[str, Callable[[Mapping, str, Path], Any]] = {}

_TOP_KEYS = ("name", "description", "robot", "boundary", "solver", "constraints")


def parse_value(text: str) -> Any:
    """A TOML value from a string (``5``, ``[1.1, 1.2]``, ``"chfe"``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_override(text: str) -> tuple[str, Any]:
    """``"boundary.T=5"`` -> ``("boundary.T", 5)``."""
    if "=" not in text:
        raise ConfigError(f"expected KEY=VALUE (e.g. boundary.T=5), got {text!r}", "--set")
    key, value = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"expected a dotted key such as boundary.T, got {key!r}", "--set")
    return key, parse_value(value.strip())


def apply_overrides(data: dict, overrides: Mapping[str, Any] | None) -> dict:
    """A deep copy of ``data`` with dotted keys set (creating tables as needed)."""
    data = copy.deepcopy(data)
    for dotted, value in (overrides or {}).items():
        parts = dotted.split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"cannot set {dotted}: {'.'.join(parts[:i + 1])} is not a table",
                                  "--set", dotted)
            node = child
        if isinstance(value, np.ndarray):
            value = value.tolist()
        node[parts[-1]] = value
    return data


def read_text(path: Path | str, what: str = "file") -> str:
    """The UTF-8 text of an input file; a ConfigError names the file when it is missing, not
    a regular file, unreadable or not UTF-8 text (binary, Latin-1, UTF-16, ...)."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"is a directory, expected a {what}", str(path))
    if not path.is_file():
        raise ConfigError(f"{what} not found" if not path.exists() else f"not a regular {what}",
                          str(path))
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", str(path)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r}); "
                          f"save the {what} as UTF-8", str(path)) from None
    if "\x00" in text:
        raise ConfigError(f"not a text {what} (it contains NUL bytes)", str(path))
    return text.removeprefix("\ufeff")


def read_toml(path: Path | str) -> dict:
    """A TOML file as nested dicts; every failure is a ConfigError naming the file."""
    text = read_text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(path)) from None


def load_problem(path: Path | str, overrides: Mapping[str, Any] | None = None) -> Problem:
    """Read a problem file, apply dotted-key ``overrides`` and validate it.

    >>> p = load_problem("studies/problems/two_link.toml", overrides={"boundary.T": 5})
    """
    path = Path(path)
    data = read_toml(path)
    return problem_from_dict(data, source=str(path), base_dir=path.parent, overrides=overrides,
                             name=path.stem)


def problem_from_dict(data: Mapping, source: str = "<python>", base_dir: Path | str = ".",
                      overrides: Mapping[str, Any] | None = None,
                      name: str | None = None) -> Problem:
    """Validate a problem given as nested dicts (the parsed TOML)."""
    data = apply_overrides(dict(data), overrides)
    try:
        return _build(data, source, Path(base_dir), name)
    except InputError as exc:
        if overrides and exc.key in overrides:
            raise type(exc)(exc.detail, f"{exc.source} (--set {exc.key})", exc.key) from None
        raise


def _build(data: dict, source: str, base_dir: Path, name: str | None) -> Problem:
    check_keys(data, list(_TOP_KEYS) + list(EXTRA_SECTIONS), source, "")
    for key in ("robot", "boundary"):
        if key not in data:
            raise ConfigError("missing table", source, key)
    robot = require_table(data["robot"], source, "robot")
    model = model_from_config(robot, source, base_dir)
    n = model.dof
    boundary = _boundary(require_table(data["boundary"], source, "boundary"), source, n)
    torque_max = None
    if "constraints" in data:
        cons = require_table(data["constraints"], source, "constraints")
        check_keys(cons, ["torque_max"], source, "constraints")
        if "torque_max" in cons:
            torque_max = as_vector(cons["torque_max"], source, "constraints.torque_max", n,
                                   positive=True)
    solver = _solver(require_table(data.get("solver", {}), source, "solver"), source)
    tables = {}
    for key, validate in EXTRA_SECTIONS.items():
        if key in data:
            tables[key] = validate(require_table(data[key], source, key), source, base_dir)
    label = data.get("name", name or "problem")
    as_str(label, source, "name")
    if "description" in data:
        as_str(data["description"], source, "description")
    return Problem(model=model, boundary=boundary, torque_max=torque_max, solver=solver,
                   name=label, source=source, tables=tables)


def _boundary(table: Mapping, source: str, n: int) -> Boundary:
    check_keys(table, ["T", "q0", "v0", "qT", "vT"], source, "boundary")
    for key in ("T", "q0", "v0"):
        if key not in table:
            raise ConfigError("missing key", source, f"boundary.{key}")
    from .validate import as_float
    T = as_float(table["T"], source, "boundary.T")
    if T <= 0:
        raise ConfigError(f"expected a horizon T > 0, got {T}", source, "boundary.T")
    values = {key: as_vector(table[key], source, f"boundary.{key}", n)
              for key in ("q0", "v0", "qT", "vT") if key in table}
    if ("qT" in values) != ("vT" in values):
        missing = "vT" if "qT" in values else "qT"
        raise ConfigError("missing key: a two-point problem needs both qT and vT (an "
                          "initial-value problem neither)", source, f"boundary.{missing}")
    return Boundary(T=T, **values)


def _solver(table: Mapping, source: str) -> SolverSettings:
    from .backends import BACKENDS, backend_class
    backend = as_str(table.get("backend", "chfe"), source, "solver.backend")
    backend_class(backend, source, "solver.backend")
    nodes = None
    if "nodes" in table:
        nodes = as_int(table["nodes"], source, "solver.nodes", minimum=1)
    options: dict[str, dict] = {}
    backend_nodes: dict[str, int] = {}
    top = {}
    for key, value in table.items():
        if key in ("backend", "nodes"):
            continue
        if key in BACKENDS and isinstance(value, Mapping):
            value = dict(value)
            if "nodes" in value:
                backend_nodes[key] = as_int(value.pop("nodes"), source, f"solver.{key}.nodes",
                                            minimum=1)
            options[key] = backend_class(key).validate_options(value, source, f"solver.{key}")
        else:
            top[key] = value
    if top:
        merged = dict(top)
        merged.update(options.get(backend, {}))
        options[backend] = backend_class(backend).validate_options(merged, source, "solver")
    return SolverSettings(backend=backend, nodes=nodes, options=options,
                          backend_nodes=backend_nodes)
