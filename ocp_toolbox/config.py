"""Problem files (TOML) -> validated :class:`~ocp_toolbox.problem.Problem`.

A problem file has the tables::

    [robot]        model = "one_link" | "two_link" | ... plus that model's parameters
    [boundary]     T, q0, v0, qT, vT    (leave out qT and vT for an initial-value problem)
    [solver]       backend, nodes, plus options of that backend; [solver.<backend>] sub-tables
                   hold options of other backends
    [constraints]  torque_max = [...]   (optional; direct backends only)

and optionally ``name`` and ``description`` strings. Further tables (``[plant]``,
``[controller]``) are validated by the modules that :data:`SECTIONS` names.

Every error is a :class:`~ocp_toolbox.errors.ConfigError` naming the file, the key and what was
expected. Beyond types and sizes, every number must lie in a plausible range (T in 1e-3 s ..
1e5 s, positions within 1e3, velocities within 1e4, parameters within 1e6, ...: the table in
:mod:`ocp_toolbox.validate`), and the robot's mass tensor M(q) must be positive definite at the
boundary states q0 and qT (an error names ``boundary.q0`` or ``boundary.qT``). Input files must
be UTF-8 text of at most :data:`MAX_INPUT_BYTES`.
"""
from __future__ import annotations

import copy
import dataclasses
import os
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, InputError
from .models import model_from_config
from .problem import Boundary, Problem, SolverSettings
from .validate import (MAX_NODES, MAX_POSITION, MAX_TORQUE, MAX_VELOCITY, as_horizon, as_int,
                       as_str, as_vector, check_keys, require_table)

#: name -> validator(table, source) -> validated value, for tables owned by other modules
SECTIONS: dict[str, str] = {
    "plant": "ocp_toolbox.tracking.tables:validate_plant_table",
    "controller": "ocp_toolbox.tracking.tables:validate_controller_table",
}


def section_validator(name: str) -> Callable[[Mapping, str, Path], Any]:
    """The validator ``(table, source, base_dir) -> value`` of the owned table ``name``,
    imported on first use (a declared table, not a registration at import time)."""
    import importlib
    module, function = SECTIONS[name].split(":")
    return getattr(importlib.import_module(module), function)

#: the largest input file read (a problem, study or golden file is a few kilobytes)
MAX_INPUT_BYTES = 16 * 1024 ** 2
#: the deepest dotted key or table header read (a problem file nests 3 levels)
MAX_KEY_DEPTH = 64

_TOP_KEYS = ("name", "description", "robot", "boundary", "solver", "constraints")
#: the keys of [solver] that set the solve, not an option of the file's backend (:func:`_solver`;
#: pi_tol and max_nodes: :func:`_accuracy_keys`)
SOLVER_SETTINGS = ("backend", "nodes", "pi_tol", "max_nodes")
#: what a value set from Python or --set may be (what TOML can write, plus NumPy numbers/arrays)
_VALUE_TYPES = (bool, int, float, str, list, tuple, dict, np.ndarray, np.generic)


def parse_value(text: str) -> Any:
    """A TOML value from a string (``5``, ``[1.1, 1.2]``, ``"chfe"``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ConfigError("expected a TOML value, got arrays or tables nested too deeply",
                          "--set") from None


def parse_override(text: str) -> tuple[str, Any]:
    """``"boundary.T=5"`` -> ``("boundary.T", 5)``."""
    if not isinstance(text, str):
        raise ConfigError(f"expected a string KEY=VALUE, got {type(text).__name__} {text!r}",
                          "--set")
    if "=" not in text:
        raise ConfigError(f"expected KEY=VALUE (e.g. boundary.T=5), got {text!r}", "--set")
    key, value = text.split("=", 1)
    key = key.strip()
    if '"' in key or "'" in key:        # TOML's quoted keys: solver."qhfe".nodes
        key = _unquoted_key(key)
    if not key or any(not part.strip() for part in key.split(".")):
        raise ConfigError(f"expected a dotted key such as boundary.T, got {key!r}", "--set")
    if not value.strip():
        raise ConfigError(f"expected a TOML value after '{key}=', got nothing (quote an empty "
                          "string: KEY='\"\"')", "--set", key)
    return key, parse_value(value.strip())


def _unquoted_key(key: str) -> str:
    """A TOML dotted key with quoted parts as the plain dotted key (its parts hold no dot)."""
    try:
        node = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        raise ConfigError(f"expected a dotted key such as boundary.T, got {key!r}",
                          "--set") from None
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        (part, node), = node.items()
        parts.append(part)
    if any("." in part for part in parts):
        raise ConfigError(f"no key of a problem file contains a dot, got {key!r}", "--set")
    return ".".join(parts)


def _check_overrides(overrides: Any, source: str) -> Mapping[str, Any]:
    """``overrides`` as given from Python: a mapping of dotted string keys to TOML values."""
    if overrides is None:
        return {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"expected a mapping {{'boundary.T': 5, ...}}, got "
                          f"{type(overrides).__name__} {overrides!r}", source, "overrides")
    for dotted, value in overrides.items():
        if not isinstance(dotted, str):
            raise ConfigError(f"expected dotted string keys such as 'boundary.T', got the "
                              f"{type(dotted).__name__} key {dotted!r}", source, "overrides")
        if not dotted or any(not part.strip() for part in dotted.split(".")):
            raise ConfigError(f"expected a dotted key such as 'boundary.T', got {dotted!r}",
                              source, "overrides")
        if not isinstance(value, _VALUE_TYPES):
            raise ConfigError(f"expected a TOML value (number, string, boolean, list or table), "
                              f"got {type(value).__name__} {value!r}", source, dotted)
    return overrides


def apply_overrides(data: dict, overrides: Mapping[str, Any] | None,
                    source: str = "<python>") -> dict:
    """A deep copy of ``data`` with dotted keys set (creating tables as needed)."""
    data = copy.deepcopy(dict(data))
    for dotted, value in _check_overrides(overrides, source).items():
        parts = dotted.split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"cannot set {dotted}: {'.'.join(parts[:i + 1])} is not a table",
                                  "--set", dotted)
            node = child
        if isinstance(value, (np.ndarray, np.generic)):
            value = value.tolist()
        elif isinstance(value, tuple):
            value = list(value)
        node[parts[-1]] = value
    return data


def read_text(path: Path | str, what: str = "file") -> str:
    """The UTF-8 text of an input file; a ConfigError names the file when it is missing, not
    a regular file, unreadable or not UTF-8 text (binary, Latin-1, UTF-16, ...)."""
    path = _as_path(path, "path")
    try:
        if path.is_dir():
            raise ConfigError(f"is a directory, expected a {what}", str(path))
        if not path.is_file():
            raise ConfigError(f"{what} not found" if not path.exists() else
                              f"not a regular {what}", str(path))
        size = path.stat().st_size
        if size > MAX_INPUT_BYTES:
            raise ConfigError(f"{size / 1024 ** 2:.3g} MiB is too large for a {what} (at most "
                              f"{MAX_INPUT_BYTES // 1024 ** 2} MiB)", str(path))
        data = path.read_bytes()
    except OSError as exc:   # unreadable, a name too long, a loop of symbolic links, ...
        raise ConfigError(f"cannot read: {exc.strerror or exc}", str(path)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r}); "
                          f"save the {what} as UTF-8", str(path)) from None
    if "\x00" in text:
        raise ConfigError(f"not a text {what} (it contains NUL bytes)", str(path))
    return text.removeprefix("\ufeff")


def _check_key_depth(text: str, source: str) -> None:
    """Refuse dotted keys nested beyond :data:`MAX_KEY_DEPTH` before tomllib reads them: its
    time and memory grow as the square of the depth (20 kB of ``a.a.a...`` take 400 MB)."""
    for number, line in enumerate(text.splitlines(), start=1):
        s = line.lstrip()
        if s.startswith("["):           # a table header, unless an array's continuation line
            head = s.split("]", 1)[0]
            if "," in head:
                continue
        elif "=" in s:
            head = s.split("=", 1)[0]
        else:
            continue
        if head.count(".") >= MAX_KEY_DEPTH:
            raise ConfigError(f"not valid TOML here: line {number} nests a key "
                              f"{head.count('.') + 1} levels deep (at most {MAX_KEY_DEPTH})",
                              source)


def read_toml(path: Path | str) -> dict:
    """A TOML file as nested dicts; every failure is a ConfigError naming the file."""
    text = read_text(path)
    _check_key_depth(text, str(path))
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(path)) from None
    except RecursionError:
        raise ConfigError("not valid TOML: arrays or tables nested too deeply", str(path)) \
            from None


def _as_path(value: Any, key: str) -> Path:
    if not isinstance(value, (str, os.PathLike)):
        raise ConfigError(f"expected a file path (str or pathlib.Path), got "
                          f"{type(value).__name__} {value!r}", "<python>", key)
    text = os.fspath(value)
    if not isinstance(text, str) or not text.strip() or "\x00" in text:
        raise ConfigError(f"expected a file path, got {text!r}", "<python>", key)
    return Path(text)


def load_problem(path: Path | str, overrides: Mapping[str, Any] | None = None) -> Problem:
    """Read a problem file, apply dotted-key ``overrides`` and validate it.

    >>> p = load_problem("studies/problems/two_link.toml", overrides={"boundary.T": 5})
    """
    path = _as_path(path, "path")
    _check_overrides(overrides, str(path))
    data = read_toml(path)
    return problem_from_dict(data, source=str(path), base_dir=path.parent, overrides=overrides,
                             name=path.stem)


def problem_from_dict(data: Mapping, source: str = "<python>", base_dir: Path | str = ".",
                      overrides: Mapping[str, Any] | None = None,
                      name: str | None = None) -> Problem:
    """Validate a problem given as nested dicts (the parsed TOML)."""
    if not isinstance(source, str):
        raise ConfigError(f"expected a string naming where the problem comes from, got "
                          f"{type(source).__name__} {source!r}", "<python>", "source")
    if not isinstance(data, Mapping):
        raise ConfigError(f"expected a mapping of tables (the parsed TOML), got "
                          f"{type(data).__name__} {data!r}", source, "data")
    base_dir = _as_path(base_dir, "base_dir")
    if name is not None and not isinstance(name, str):
        raise ConfigError(f"expected a string, got {type(name).__name__} {name!r}", source,
                          "name")
    data = apply_overrides(data, overrides, source)
    try:
        problem = _build(data, source, base_dir, name)
        return dataclasses.replace(problem, overridden=tuple(overrides)) if overrides else problem
    except InputError as exc:
        named = by_override(exc, tuple(overrides or ()))
        if named is not exc:
            raise named from None
        raise


def by_override(exc: InputError, overridden) -> InputError:
    """``exc`` named by the override (``--set``) among the dotted keys ``overridden`` that gave
    the value it refuses, as "p.toml (--set solver.rockit.substeps)", or ``exc`` itself; the
    checks at loading and the later ones (the size guards: :func:`ocp_toolbox.api.solve`) name
    theirs alike."""
    hit = [k for k in overridden if exc.key and _same_setting(k, exc.key)]
    if not hit:
        return exc
    return type(exc)(exc.detail, f"{exc.source} (--set {hit[-1]})", hit[-1])


def _same_setting(a: str, b: str) -> bool:
    """Whether dotted keys ``a`` and ``b`` set one value: equal, or a solver key at the top of
    ``[solver]`` and in a backend's own table (``solver.tol``, ``solver.chfe.tol``)."""
    if a == b:
        return True
    pa, pb = a.split("."), b.split(".")
    return pa[0] == pb[0] == "solver" and pa[-1] == pb[-1] and {len(pa), len(pb)} == {2, 3}


def _build(data: dict, source: str, base_dir: Path, name: str | None) -> Problem:
    check_keys(data, list(_TOP_KEYS) + list(SECTIONS), source, "")
    for key in ("robot", "boundary"):
        if key not in data:
            raise ConfigError("missing table", source, key)
    robot = require_table(data["robot"], source, "robot")
    model = model_from_config(robot, source, base_dir)
    n = model.dof
    boundary = _boundary(require_table(data["boundary"], source, "boundary"), source, n)
    # M(q) is sampled by the model's check; a singular pose may lie off every sample, and the
    # motion starts and ends at the boundary states
    model.check_states({"boundary.q0": boundary.q0, "boundary.qT": boundary.qT})
    torque_max = None
    if "constraints" in data:
        cons = require_table(data["constraints"], source, "constraints")
        check_keys(cons, ["torque_max"], source, "constraints")
        if "torque_max" in cons:
            torque_max = as_vector(cons["torque_max"], source, "constraints.torque_max", n,
                                   positive=True, bound=MAX_TORQUE, unit="N m or N")
    solver = _solver(require_table(data.get("solver", {}), source, "solver"), source)
    tables = {}
    for key in SECTIONS:
        if key in data:
            tables[key] = section_validator(key)(require_table(data[key], source, key), source,
                                                 base_dir)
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
    T = as_horizon(table["T"], source, "boundary.T")
    values = {key: as_vector(table[key], source, f"boundary.{key}", n,
                             **(dict(bound=MAX_POSITION, unit="rad or m") if key[0] == "q" else
                                dict(bound=MAX_VELOCITY, unit="rad/s or m/s")))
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
        nodes = as_int(table["nodes"], source, "solver.nodes", minimum=1, maximum=MAX_NODES)
    options: dict[str, dict] = {}
    backend_nodes: dict[str, int] = {}
    accuracy: dict[str, dict] = {}
    top = {}
    for key, value in table.items():
        if key in ("backend", "nodes"):
            continue
        if key in BACKENDS and isinstance(value, Mapping):
            value = dict(value)
            accuracy[key] = _accuracy_keys(value, source, f"solver.{key}", key)
            if "nodes" in value:
                backend_nodes[key] = as_int(value.pop("nodes"), source, f"solver.{key}.nodes",
                                            minimum=1, maximum=MAX_NODES)
            options[key] = backend_class(key).validate_options(value, source, f"solver.{key}")
        else:
            top[key] = value
    if "nodes" in table:
        top["nodes"] = nodes            # for the check of pi_tol against it
    accuracy[""] = _accuracy_keys(top, source, "solver", backend)
    top.pop("nodes", None)
    if top:
        merged = dict(top)
        merged.update(options.get(backend, {}))
        options[backend] = backend_class(backend).validate_options(merged, source, "solver")
    per = {b: a for b, a in accuracy.items() if b}
    return SolverSettings(backend=backend, nodes=nodes, options=options,
                          backend_nodes=backend_nodes, pi_tol=accuracy[""].get("pi_tol"),
                          backend_pi_tol={b: a["pi_tol"] for b, a in per.items() if "pi_tol" in a},
                          max_nodes=accuracy[""].get("max_nodes"),
                          backend_max_nodes={b: a["max_nodes"] for b, a in per.items()
                                             if "max_nodes" in a})


def _accuracy_keys(table: dict, source: str, section: str, backend: str) -> dict:
    """Take ``pi_tol`` and ``max_nodes`` out of a solver table, checked: pi_tol beside the
    resolution that sets the accuracy (``nodes``, or indirect shooting's ``steps``) in the same
    table is a contradiction."""
    from .backends import accuracy, backend_class
    out = {}
    if "pi_tol" in table:
        out["pi_tol"] = accuracy.check_pi_tol(table.pop("pi_tol"), source, f"{section}.pi_tol")
        res = accuracy.resolution_key(backend_class(backend))
        if res in table:
            raise ConfigError(f"give {section}.{res} (a fixed resolution) or pi_tol (the "
                              f"resolution chosen to meet it), not both", source,
                              f"{section}.pi_tol")
    # a backend's own option of that name (scipy-bvp: solve_bvp's mesh cap) stays its option
    if "max_nodes" in table and "max_nodes" not in backend_class(backend).option_map():
        out["max_nodes"] = accuracy.check_max_nodes(table.pop("max_nodes"), source,
                                                    f"{section}.max_nodes")
    return out
