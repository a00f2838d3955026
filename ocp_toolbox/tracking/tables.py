"""The ``[plant]`` and ``[controller]`` tables of a problem file: their keys, defaults and checks.

Both are declared in :data:`ocp_toolbox.config.SECTIONS` when this module is imported
(``import ocp_toolbox`` does it), so that :func:`ocp_toolbox.load_problem` validates them with
the rest of the file and every error names the file and the key. Vector lengths depend on the
model and are checked when the plant and controller are built (:meth:`Plant.from_problem`,
:meth:`Controller.from_problem`), with the same file-and-key errors.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, InputError
from ..validate import (as_bool, as_float, as_int, as_str, as_vector, check_keys,
                        require_table)

#: the sample period of the paper's platform (Section V), s
DEFAULT_SAMPLE_TIME = 0.0025
#: velocity scale of the plant's smooth Coulomb friction F_C tanh(q̇/ε), rad/s
DEFAULT_COULOMB_EPSILON = 1e-3
PLAN_SUFFIXES = (".csv", ".npz")
INTEGRATORS = ("cvodes", "idas")
SHAPES = ("none", "constant", "sine", "random")
FEEDFORWARDS = ("average", "sample")

PLANT_KEYS = ("robot", "mass_scale", "potential_scale", "coulomb", "viscous", "coulomb_epsilon",
              "disturbance", "q0_offset", "v0_offset", "integrator", "abstol", "reltol")
DISTURBANCE_KEYS = ("shape", "bound", "frequency", "phase", "direction", "seed", "components",
                    "max_frequency")
CONTROLLER_KEYS = ("kp", "kv", "kp_hold", "kv_hold", "t_hold", "sample_time",
                   "friction_compensation", "coulomb", "viscous", "coulomb_epsilon",
                   "feedforward")


def scalar_or_vector(value, source, key, **kw) -> np.ndarray:
    """A number (kept as a 0-d array: it applies to every joint) or a list of numbers."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.array(as_float(value, source, key, **kw))
    vec = as_vector(value, source, key, None, **kw)
    if vec.size == 0:
        raise ConfigError("expected a number or a non-empty list of numbers", source, key)
    return vec


def per_joint(value: np.ndarray | None, n: int, source: str, key: str,
            default: float | np.ndarray | None = None) -> np.ndarray:
    """Broadcast a validated number to n joints, or check a vector's length."""
    if value is None:
        value = default
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f"expected a number or a vector of length {n} (one per joint), got "
                          f"length {arr.size}", source, key)
    return arr.copy()


def validate_plant_table(table: Mapping, source: str, base_dir: Path = Path(".")) -> dict:
    """Validate ``[plant]`` (declared in :data:`ocp_toolbox.config.SECTIONS`).

    Keys (all optional)
    -------------------
    robot : table
        A full robot table (as ``[robot]``) for the plant's base model; default: the problem's
        model (including its ``viscous_friction``).
    mass_scale : float > 0, default 1
        M_plant(q) = mass_scale · M_base(q).
    potential_scale : float >= 0, default 1
        V_plant(q) = potential_scale · V_base(q) (so g scales too).
    coulomb : number or n-vector >= 0, default 0
        Coulomb friction F_C of the plant, N m.
    viscous : number or n-vector >= 0, default: the base model's ``viscous_friction`` (or 0)
        Viscous friction F_v of the plant, N m s/rad.
    coulomb_epsilon : float > 0, default 1e-3
        ε of the smooth Coulomb model F_C tanh(q̇/ε), rad/s.
    disturbance : table
        ``shape`` ("none", "constant", "sine", "random"; default "none" — "constant" if only
        ``bound`` is given), ``bound`` δ_d >= 0 (N m; ‖d(t)‖₂ ≤ δ_d), ``frequency`` (Hz, sine,
        default 1), ``phase`` (rad, default 0), ``direction`` (number or n-vector, not all zero),
        ``seed`` (int, random, default 0), ``components`` (int >= 1, random, default 8),
        ``max_frequency`` (Hz, random, default 5).
    q0_offset, v0_offset : number or n-vector, default 0
        Initial-state error: the plant starts at q_h(0) + q0_offset, q̇_h(0) + v0_offset.
    integrator : "cvodes" | "idas", default "cvodes"
    abstol, reltol : float > 0, default 1e-10

    Vector lengths are checked against the model when the plant is built
    (:meth:`Plant.from_problem`), with the same file-and-key errors.
    """
    check_keys(table, PLANT_KEYS, source, "plant")
    out: dict[str, Any] = {"source": source}
    if "robot" in table:
        from ..models import model_from_config
        robot = require_table(table["robot"], source, "plant.robot")
        try:
            out["robot"] = model_from_config(robot, source, Path(base_dir))
        except InputError as exc:
            key = exc.key if (exc.key or "").startswith("plant.") else \
                f"plant.{exc.key}" if exc.key else "plant.robot"
            raise type(exc)(exc.detail, exc.source, key) from None
    if "mass_scale" in table:
        out["mass_scale"] = as_float(table["mass_scale"], source, "plant.mass_scale",
                                     positive=True)
    if "potential_scale" in table:
        out["potential_scale"] = as_float(table["potential_scale"], source,
                                          "plant.potential_scale", nonnegative=True)
    for key in ("coulomb", "viscous"):
        if key in table:
            out[key] = scalar_or_vector(table[key], source, f"plant.{key}", nonnegative=True)
    if "coulomb_epsilon" in table:
        out["coulomb_epsilon"] = as_float(table["coulomb_epsilon"], source,
                                          "plant.coulomb_epsilon", positive=True)
    for key in ("q0_offset", "v0_offset"):
        if key in table:
            out[key] = scalar_or_vector(table[key], source, f"plant.{key}")
    if "integrator" in table:
        out["integrator"] = as_str(table["integrator"], source, "plant.integrator",
                                   choices=INTEGRATORS)
    for key in ("abstol", "reltol"):
        if key in table:
            out[key] = as_float(table[key], source, f"plant.{key}", positive=True)
    if "disturbance" in table:
        out["disturbance"] = _validate_disturbance(
            require_table(table["disturbance"], source, "plant.disturbance"), source)
    return out


def _validate_disturbance(table: Mapping, source: str) -> dict:
    sec = "plant.disturbance"
    check_keys(table, DISTURBANCE_KEYS, source, sec)
    out: dict[str, Any] = {}
    if "shape" in table:
        out["shape"] = as_str(table["shape"], source, f"{sec}.shape", choices=SHAPES)
    for key, kw in (("bound", {"nonnegative": True}), ("frequency", {"nonnegative": True}),
                    ("phase", {}), ("max_frequency", {"positive": True})):
        if key in table:
            out[key] = as_float(table[key], source, f"{sec}.{key}", **kw)
    if "direction" in table:
        d = scalar_or_vector(table["direction"], source, f"{sec}.direction")
        if not np.any(d != 0):
            raise ConfigError("expected a direction that is not zero", source, f"{sec}.direction")
        out["direction"] = d
    if "seed" in table:
        out["seed"] = as_int(table["seed"], source, f"{sec}.seed", minimum=0)
    if "components" in table:
        out["components"] = as_int(table["components"], source, f"{sec}.components", minimum=1)
    if "shape" not in out:
        out["shape"] = "constant" if out.get("bound", 0.0) > 0 else "none"
    return out


def validate_controller_table(table: Mapping, source: str, base_dir: Path = Path(".")) -> dict:
    """Validate ``[controller]`` (declared in :data:`ocp_toolbox.config.SECTIONS`).

    Keys
    ----
    kp, kv : number or n-vector > 0, required for tracking
        The diagonal gains K_p (N m/rad) and K_v (N m s/rad) of Section V-A. There is no
        default: gains that suit one arm destabilize another at a 2.5 ms sample period.
    kp_hold, kv_hold : number or n-vector > 0, default kp, kv
        Gains of the holding phase (the paper allows them to differ).
    t_hold : float >= 0, default 1
        Duration of the holding phase after T, s.
    sample_time : float > 0, default 0.0025
        Controller sample period Δ, s (also the default of ``solve --save --sample``).
    friction_compensation : bool, default false
        Add F̂_C sgn(q̇) + F̂_v q̇ to the torque (Section V-A, τ_exp).
    coulomb : number or n-vector >= 0, default: the plant's Coulomb coefficients
        F̂_C, the compensator's estimate (the paper: previously identified values).
    viscous : number or n-vector >= 0, default: the plant's viscous friction not already in the
        plan's model, max(F_v,plant − F_v,model, 0)
        F̂_v. With friction in the optimal-control model the plan's u_h already contains F_v q̇_h,
        so by default only the remainder is compensated online.
    coulomb_epsilon : float >= 0, default 0
        sgn(v) = sign(v) when 0 (the paper's compensation), tanh(v/ε) otherwise.
    feedforward : "average" | "sample", default "average"
        How u_h is held over a sample (see the module docstring).
    """
    check_keys(table, CONTROLLER_KEYS, source, "controller")
    out: dict[str, Any] = {"source": source}
    for key in ("kp", "kv", "kp_hold", "kv_hold"):
        if key in table:
            out[key] = scalar_or_vector(table[key], source, f"controller.{key}", positive=True)
    for key in ("coulomb", "viscous"):
        if key in table:
            out[key] = scalar_or_vector(table[key], source, f"controller.{key}",
                                         nonnegative=True)
    if "t_hold" in table:
        out["t_hold"] = as_float(table["t_hold"], source, "controller.t_hold", nonnegative=True)
    if "sample_time" in table:
        out["sample_time"] = as_float(table["sample_time"], source, "controller.sample_time",
                                      positive=True)
    if "friction_compensation" in table:
        out["friction_compensation"] = as_bool(table["friction_compensation"], source,
                                               "controller.friction_compensation")
    if "coulomb_epsilon" in table:
        out["coulomb_epsilon"] = as_float(table["coulomb_epsilon"], source,
                                          "controller.coulomb_epsilon", nonnegative=True)
    if "feedforward" in table:
        out["feedforward"] = as_str(table["feedforward"], source, "controller.feedforward",
                                    choices=FEEDFORWARDS)
    return out

