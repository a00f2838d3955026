"""Robot models and the ``[robot]`` table of a problem file.

``MODELS`` maps the ``model`` key to a builder ``f(table, source, base_dir) -> RobotModel``; a new
robot family is one builder and one line here.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from ..errors import ConfigError
from ..validate import as_float, as_str, as_vector, check_keys
from .analytic import OneLink, TwoLink
from .base import RobotModel
from .urdf import urdf_from_config

__all__ = ["RobotModel", "OneLink", "TwoLink", "MODELS", "model_from_config"]


def _friction(table: Mapping, source: str, n: int):
    if "viscous_friction" not in table:
        return None
    return tuple(as_vector(table["viscous_friction"], source, "robot.viscous_friction", n,
                           nonnegative=True))


def _one_link(table: Mapping, source: str, base_dir: Path) -> RobotModel:
    check_keys(table, ["model", "inertia", "omega", "viscous_friction"], source, "robot")
    kw = {}
    for key in ("inertia", "omega"):
        if key in table:
            kw[key] = as_float(table[key], source, f"robot.{key}")
    return OneLink(**kw, viscous_friction=_friction(table, source, 1))


def _two_link(table: Mapping, source: str, base_dir: Path) -> RobotModel:
    check_keys(table, ["model", "theta", "viscous_friction"], source, "robot")
    kw = {}
    if "theta" in table:
        kw["theta"] = tuple(as_vector(table["theta"], source, "robot.theta", 5))
    return TwoLink(**kw, viscous_friction=_friction(table, source, 2))


MODELS: dict[str, Callable[[Mapping, str, Path], RobotModel]] = {
    "one_link": _one_link,
    "two_link": _two_link,
    "urdf": urdf_from_config,
}


def model_from_config(table: Mapping, source: str = "<python>",
                      base_dir: Path | str = ".") -> RobotModel:
    """Build and check the robot model described by a ``[robot]`` table."""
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
