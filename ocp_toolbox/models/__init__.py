"""Robot models and the ``[robot]`` table of a problem file.

``MODELS`` maps the ``model`` key to a builder ``f(table, source, base_dir) -> RobotModel``; a new
robot family is one builder and one line here.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from ..errors import ConfigError
from ..validate import (MAX_FREQUENCY, MAX_GRAVITY, MAX_PARAMETER, MAX_POSITION, as_float,
                        as_str, as_vector, check_keys, require_table)
from .analytic import OneLink, TwoLink
from .base import RobotModel
from .urdf import urdf_from_config

__all__ = ["RobotModel", "OneLink", "TwoLink", "MODELS", "model_from_config"]


def _friction(table: Mapping, source: str, n: int):
    if "viscous_friction" not in table:
        return None
    return tuple(as_vector(table["viscous_friction"], source, "robot.viscous_friction", n,
                           nonnegative=True, bound=MAX_PARAMETER, unit="N m s"))


def _one_link(table: Mapping, source: str, base_dir: Path) -> RobotModel:
    check_keys(table, ["model", "inertia", "omega", "viscous_friction"], source, "robot")
    kw = {}
    for key, bound, unit in (("inertia", MAX_PARAMETER, "kg m^2"),
                             ("omega", MAX_FREQUENCY, "1/s")):
        if key in table:
            kw[key] = as_float(table[key], source, f"robot.{key}", bound=bound, unit=unit)
    return OneLink(**kw, viscous_friction=_friction(table, source, 1))


def _two_link(table: Mapping, source: str, base_dir: Path) -> RobotModel:
    check_keys(table, ["model", "theta", "viscous_friction"], source, "robot")
    kw = {}
    if "theta" in table:
        kw["theta"] = tuple(as_vector(table["theta"], source, "robot.theta", 5,
                                      bound=MAX_PARAMETER, unit="(kg m^2 or N m)"))
    return TwoLink(**kw, viscous_friction=_friction(table, source, 2))


def _urdf(table: Mapping, source: str, base_dir: Path) -> RobotModel:
    """The URDF builder, after the plausible ranges of the table's numbers (the URDF file's own
    numbers are checked by :mod:`.urdf_check`)."""
    if "gravity" in table:
        as_vector(table["gravity"], source, "robot.gravity", bound=MAX_GRAVITY, unit="m/s^2")
    if "viscous_friction" in table:
        as_vector(table["viscous_friction"], source, "robot.viscous_friction", nonnegative=True,
                  bound=MAX_PARAMETER, unit="N m s")
    if isinstance(table.get("locked"), Mapping):
        for name, value in table["locked"].items():
            as_float(value, source, f"robot.locked.{name}", bound=MAX_POSITION,
                     unit="rad or m")
    return urdf_from_config(table, source, base_dir)


MODELS: dict[str, Callable[[Mapping, str, Path], RobotModel]] = {
    "one_link": _one_link,
    "two_link": _two_link,
    "urdf": _urdf,
}


def model_from_config(table: Mapping, source: str = "<python>",
                      base_dir: Path | str = ".") -> RobotModel:
    """Build and check the robot model described by a ``[robot]`` table."""
    table = require_table(table, source, "robot")
    if "model" not in table:
        raise ConfigError(f"missing key; expected one of: {', '.join(MODELS)}", source,
                          "robot.model")
    name = as_str(table["model"], source, "robot.model")
    if name not in MODELS:
        raise ConfigError(f"unknown model {name!r}; expected one of: {', '.join(MODELS)}",
                          source, "robot.model")
    model = MODELS[name](table, source, Path(base_dir))
    object.__setattr__(model, "source", source)
    model.check()
    return model
