"""Robots described by a URDF file, read with Pinocchio; their dynamics built symbolically here.

The PyPI ``pin`` wheel has no CasADi bindings, so the kinematic tree, joint placements, axes and
inertias are taken from the ``pinocchio.Model`` that Pinocchio's URDF parser builds, and the
dynamics are assembled as CasADi ``SX`` expressions by the recursive algorithms of
:mod:`ocp_toolbox.models.rigid_body`: the mass tensor M(q) by the composite-rigid-body algorithm
(CRBA), the potential V(q) from the composite first moments, and the inverse dynamics
M q̈ + Γ q̇ q̇ + ∇V by the recursive Newton–Euler algorithm (RNEA,
:meth:`UrdfModel.inverse_dynamics`). They feed the same covariant geometry and optimality
conditions (10) as the analytic arms; with the RNEA, :mod:`ocp_toolbox.equations` never
differentiates M(q) for the motion equations or the Euler–Lagrange control equations, which
keeps the point functions small as n grows (``studies/dof_scaling.py``). ``tests/test_urdf.py``
checks them against Pinocchio's numerical ``crba``, ``computeGeneralizedGravity``, ``rnea`` and
``computeRNEADerivatives``.

The ``[robot]`` table (``model = "urdf"``)
----------------------------------------
path : str
    The URDF file. Relative to the problem file's directory; with ``package`` it is relative to
    that package's robot directory instead (and must then be relative).
package : str, optional
    ``"example-robot-data"``: take ``path`` inside the installed example-robot-data robots
    directory (``share/example-robot-data/robots``), e.g.
    ``path = "ur_description/urdf/ur5_robot.urdf"``. It is found from the distribution's file
    list (``importlib.metadata``), so the data-only cmeel wheel works without a Python module.
joints : list of str, optional
    The actuated joints, in the order of q (any order; default: every joint of the URDF, in
    Pinocchio's depth-first order). Every other movable joint is locked (removed with
    ``pinocchio.buildReducedModel``).
locked : table {joint name = value}, optional
    Positions (rad or m) of locked joints; a locked joint not listed here is held at 0. A joint
    of an unsupported type may be locked only at its neutral configuration (no value).
gravity : 3-vector, optional
    Gravitational acceleration in the URDF world frame, m/s². Default ``[0, 0, -9.81]``
    (Pinocchio's default: 9.81 m/s² along −z).
viscous_friction : n-vector, optional
    As for every model (:class:`~ocp_toolbox.models.base.RobotModel`).

Joints
    revolute, continuous and prismatic joints, about or along any axis (Pinocchio's RX, RY, RZ,
    RevoluteUnaligned, PX, PY, PZ, PrismaticUnaligned). A continuous joint (Pinocchio's
    unbounded revolute, nq = 2, configuration (cos θ, sin θ)) is represented by its angle θ:
    its dynamics are those of a revolute joint; only the range differs, and the URDF's position,
    velocity and effort limits are not used in any case (torque bounds come from
    ``[constraints]``). Floating, planar, spherical and other joints raise a ConfigError naming
    the joint, its type, the file and the key. Mimic joints are read as independent joints
    (Pinocchio's default), and ``<dynamics damping>`` is not used: give
    ``viscous_friction`` instead.

Massless subtrees
    A link without an ``<inertial>`` element has zero mass for Pinocchio. An actuated joint
    whose whole subtree (after locking) has zero mass makes M(q) singular; it is refused with a
    ModelError naming the joint and the links. Other singular cases (e.g. a point mass on a
    revolute axis) are caught by the sampled positive-definiteness check of
    :meth:`RobotModel.check`.

Cache key
    ``key`` is a SHA-256 digest of everything the equations depend on: the robot and joint
    names, the joint kinds, parents, axes and placements and the body inertias of the reduced
    model (which already contain the locked positions) and gravity, plus the friction. Editing
    the URDF changes the key; two files describing the same model share their equations.
"""
from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..cache import cache
from ..errors import ConfigError, ModelError
from ..validate import as_float, as_str, as_vector, check_keys
from . import rigid_body
from .base import RobotModel
from .urdf_check import check_urdf, urdfdom_errors

__all__ = ["UrdfModel", "urdf_from_config", "package_file", "SUPPORTED_JOINTS"]

_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
_CONTINUOUS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
               "JointModelRevoluteUnboundedUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
#: Pinocchio joint model -> our kind
SUPPORTED_JOINTS = ({k: "revolute" for k in _REVOLUTE} | {k: "continuous" for k in _CONTINUOUS}
                    | {k: "prismatic" for k in _PRISMATIC})

#: the traced RNEA of every model content, by (model digest, with gravity)
_RNEA = cache("urdf.rnea", maxsize=64)
_PACKAGES = {"example-robot-data": "share/example-robot-data/robots"}
_DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


# -- files --------------------------------------------------------------------------------------
def package_file(package: str, path: str, source: str = "<python>") -> Path:
    """The file ``path`` inside the robot directory of an installed data package.

    Only ``"example-robot-data"`` is known. The directory is located from the distribution's
    installed-file list (works for the cmeel wheel, which installs under ``cmeel.prefix``), and
    failing that from the ``example_robot_data`` Python module of older releases.
    """
    if package not in _PACKAGES:
        raise ConfigError(f"unknown package {package!r}; expected one of: "
                          f"{', '.join(_PACKAGES)}", source, "robot.package")
    if Path(path).is_absolute():
        raise ConfigError(f"with robot.package the path must be relative to the package's "
                          f"robot directory, got the absolute path {path!r}", source, "robot.path")
    subdir = _PACKAGES[package]
    roots: list[Path] = []
    try:
        from importlib import metadata
        dist = metadata.distribution(package)
        for f in dist.files or ():
            posix = f.as_posix()
            at = posix.find(subdir + "/")
            if at >= 0:
                root = Path(dist.locate_file(posix[:at + len(subdir)]))
                if root not in roots:
                    roots.append(root)
                break
    except Exception:  # noqa: BLE001 - not installed, or no file list: try the module below
        pass
    if not roots:
        try:  # example-robot-data < 4.1 shipped a Python module with the directory
            from example_robot_data.robots_loader import EXAMPLE_ROBOT_DATA_MODEL_DIR
            roots.append(Path(EXAMPLE_ROBOT_DATA_MODEL_DIR))
        except Exception:  # noqa: BLE001
            pass
    if not roots:
        raise ConfigError(f"package {package!r} is not installed (pip install {package})",
                          source, "robot.package")
    full = roots[0] / path
    if not full.is_file():
        raise ConfigError(f"file not found: {path!r} in package {package!r} ({roots[0]})",
                          source, "robot.path")
    return full


# -- the model ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class UrdfModel(RobotModel):
    """A robot read from a URDF file (see the module docstring for the method and the keys).

    Parameters
    ----------
    path : str
        The URDF file (absolute, or relative to the working directory).
    joints : tuple of str, optional
        The actuated joints, in the order of q; default all.
    locked : tuple of (name, value) pairs or mapping, optional
        Positions of locked joints (default 0).
    gravity : 3-tuple, optional
        Gravity in the world frame; default (0, 0, −9.81) m/s².
    viscous_friction : tuple, optional
    source : str
        Where the parameters came from, for error messages (not part of the model's identity).

    Attributes
    ----------
    pin_model : pinocchio.Model
        The reduced Pinocchio model (locked joints removed, gravity set). Not compared.
    urdf_sha256 : str
        Digest of the URDF file's bytes.
    """

    path: str
    joints: tuple[str, ...] | None = None
    locked: tuple[tuple[str, float], ...] = ()
    gravity: tuple[float, float, float] | None = None
    source: InitVar[str] = "<python>"
    urdf_sha256: str = field(init=False, default="")
    pin_model: Any = field(init=False, default=None, compare=False, repr=False)

    name = "urdf"

    def __post_init__(self, source: str):
        object.__setattr__(self, "source", source)
        if self.joints is not None:
            object.__setattr__(self, "joints", tuple(self.joints))
        locked = self.locked
        if isinstance(locked, Mapping):
            locked = locked.items()
        object.__setattr__(self, "locked", tuple(sorted((str(k), float(v)) for k, v in locked)))
        g = _DEFAULT_GRAVITY if self.gravity is None else tuple(float(x) for x in self.gravity)
        if len(g) != 3 or not np.all(np.isfinite(g)):
            raise ModelError(f"expected 3 finite numbers (m/s^2, world frame), got {list(g)}",
                             source, "robot.gravity")
        object.__setattr__(self, "gravity", g)
        self._load()

    # -- loading ------------------------------------------------------------------------------
    def _load(self) -> None:
        import pinocchio as pin
        src, path = self.source, Path(self.path)
        # refuse what urdfdom would misread (urdf_check.py); the bytes key the model
        data, xml = check_urdf(path, src)
        object.__setattr__(self, "urdf_sha256", hashlib.sha256(data).hexdigest())
        xml_types = {j.get("name"): j.get("type") for j in xml.iter("joint")}
        no_inertial = {lk.get("name") for lk in xml.iter("link") if lk.find("inertial") is None}
        with urdfdom_errors(path, src):  # what urdfdom reports on stderr is an error
            try:
                full = pin.buildModelFromUrdf(str(path))
            except Exception as exc:  # noqa: BLE001 - pinocchio raises ValueError/RuntimeError
                raise ConfigError(f"Pinocchio cannot build a model from {path}: {exc}", src,
                                  "robot.path") from None
        names = list(full.names)[1:]

        def describe(jid: int) -> str:
            jm = full.joints[jid]
            urdf_type = xml_types.get(full.names[jid], "?")
            return f"{urdf_type} (Pinocchio {jm.shortname()}, nq = {jm.nq}, nv = {jm.nv})"

        # actuated joints
        if self.joints is None:
            actuated = names
        else:
            actuated = list(self.joints)
            if not actuated:
                raise ConfigError("expected a non-empty list of joint names", src, "robot.joints")
            for name in actuated:
                if name not in names:
                    raise ConfigError(f"unknown joint {name!r} in {path}; the URDF's movable "
                                      f"joints are: {', '.join(names)}", src, "robot.joints")
            dup = sorted({x for x in actuated if actuated.count(x) > 1})
            if dup:
                raise ConfigError(f"joints listed twice: {', '.join(dup)}", src, "robot.joints")
        for name in actuated:
            jid = full.getJointId(name)
            if full.joints[jid].shortname() not in SUPPORTED_JOINTS:
                key = "robot.joints" if self.joints is not None else "robot.path"
                hint = ("" if self.joints is not None else
                        "; list the actuated joints in robot.joints to lock it at its "
                        "neutral configuration")
                raise ConfigError(
                    f"joint {name!r} of {path} has the unsupported type {describe(jid)}: "
                    f"expected revolute, continuous or prismatic joints{hint}", src, key)
        # locked joints and the reference configuration
        qref = pin.neutral(full)
        locked_ids = [full.getJointId(nm) for nm in names if nm not in actuated]
        for name, value in self.locked:
            key = f"robot.locked.{name}"
            if name not in names:
                raise ConfigError(f"unknown joint {name!r} in {path}; the URDF's movable joints "
                                  f"are: {', '.join(names)}", src, key)
            if name in actuated:
                raise ConfigError(f"joint {name!r} is actuated (listed in robot.joints or by "
                                  "default), so it cannot be locked", src, key)
            if not np.isfinite(value):
                raise ConfigError(f"expected a finite number, got {value}", src, key)
            jm = full.joints[full.getJointId(name)]
            kind = SUPPORTED_JOINTS.get(jm.shortname())
            if kind is None:
                raise ConfigError(f"joint {name!r} has type {describe(jm.id)}; it can only be "
                                  "locked at its neutral configuration (give no value)", src, key)
            if kind == "continuous":
                qref[jm.idx_q:jm.idx_q + 2] = (np.cos(value), np.sin(value))
            else:
                qref[jm.idx_q] = value
        model = pin.buildReducedModel(full, locked_ids, qref) if locked_ids else full
        model.gravity = pin.Motion(np.r_[self.gravity, 0.0, 0.0, 0.0])
        object.__setattr__(self, "pin_model", model)
        object.__setattr__(self, "_no_inertial", no_inertial)
        object.__setattr__(self, "_actuated", tuple(actuated))

    # -- tree data ----------------------------------------------------------------------------
    @cached_property
    def tree(self) -> tuple[dict, ...]:
        """Per joint of the reduced model (in Pinocchio's order): ``name, kind, parent`` (index
        into this tuple, −1 for the world), ``axis`` (joint frame), ``R, p`` (placement in the
        parent joint frame), ``mass, lever, inertia`` (body, joint frame) and ``v`` (index in q).
        """
        pm = self.pin_model
        order = {name: k for k, name in enumerate(self._actuated)}
        import pinocchio as pin
        q_neutral = pin.neutral(pm)
        out = []
        for jid in range(1, pm.njoints):
            jm = pm.joints[jid]
            kind = SUPPORTED_JOINTS[jm.shortname()]
            jd = jm.createData()
            jm.calc(jd, q_neutral)
            S = np.array(jd.S).ravel()          # Pinocchio's motion subspace: [linear; angular]
            axis = S[3:] if kind != "prismatic" else S[:3]
            other = S[:3] if kind != "prismatic" else S[3:]
            unit = abs(np.linalg.norm(axis) - 1) < 1e-12 and np.all(other == 0)
            if not unit:  # pragma: no cover - the joint types above have unit axes
                raise ModelError(f"joint {pm.names[jid]!r}: unexpected motion subspace {S}",
                                 self.source, "robot.path")
            pl, inert = pm.jointPlacements[jid], pm.inertias[jid]
            out.append({
                "name": pm.names[jid], "kind": kind, "parent": pm.parents[jid] - 1,
                "axis": np.array(axis, dtype=float),
                "R": np.array(pl.rotation, dtype=float), "p": np.array(pl.translation, dtype=float),
                "mass": float(inert.mass), "lever": np.array(inert.lever, dtype=float),
                "inertia": np.array(inert.inertia, dtype=float),
                "v": order[pm.names[jid]], "idx_q": jm.idx_q, "idx_v": jm.idx_v,
            })
        return tuple(out)

    @property
    def dof(self) -> int:
        return len(self._actuated)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._actuated

    @property
    def robot_name(self) -> str:
        return self.pin_model.name

    def _parameter_key(self) -> tuple:
        return (self._digest,)

    @cached_property
    def _digest(self) -> str:
        h = hashlib.sha256()
        h.update(self.pin_model.name.encode())
        h.update("\0".join(self._actuated).encode())
        for j in self.tree:
            h.update(f"{j['name']}\0{j['kind']}\0{j['parent']}\0{j['v']}\0".encode())
            for key in ("axis", "R", "p", "lever", "inertia"):
                h.update(np.ascontiguousarray(j[key], dtype=float).tobytes())
            h.update(np.float64(j["mass"]).tobytes())
        h.update(np.asarray(self.gravity, dtype=float).tobytes())
        return h.hexdigest()

    # -- symbolic kinematics and dynamics (ocp_toolbox.models.rigid_body) -----------------------
    def joint_poses(self, q) -> list[tuple[ca.SX, ca.SX]]:
        """World rotation R_i (3 x 3) and origin o_i (3) of every joint frame, as SX of q."""
        return rigid_body.joint_poses(self.tree, q)

    def mass_matrix(self, q):
        """M(q) by the composite-rigid-body algorithm in the joint frames
        (:func:`~ocp_toolbox.models.rigid_body.crba`).

        The entries of the q order: M[k, l] couples ``joint_names[k]`` and ``joint_names[l]``."""
        return rigid_body.crba(self.tree, q, self.dof)

    def potential(self, q):
        """V(q) = −Σ_b m_b gᵀ c_b(q), with the first moments Σ m_b c_b of the composite bodies."""
        return rigid_body.potential(self.tree, self.gravity, q)

    def inverse_dynamics(self, q, dq, ddq, gravity: bool = True):
        """M(q) q̈ + Γ q̇ q̇ + ∇V(q) by the recursive Newton–Euler algorithm
        (:func:`~ocp_toolbox.models.rigid_body.rnea`), without friction; ``gravity=False``
        leaves out ∇V. :mod:`ocp_toolbox.equations` uses it instead of differentiating M(q).

        The recursion is traced once per model content (a CasADi function, cached) and inlined
        here: tracing it costs some 30 ms of Python for the UR5, inlining 0.3 ms."""
        fun = _RNEA.get((self._digest, gravity), lambda: self._rnea_function(gravity))
        return fun(q, dq, ddq)

    def _rnea_function(self, gravity: bool) -> ca.Function:
        q, dq, ddq = (ca.SX.sym(name, self.dof) for name in ("q", "dq", "ddq"))
        tau = rigid_body.rnea(self.tree, self.gravity if gravity else None, q, dq, ddq,
                              self.dof)
        return ca.Function("rnea", [q, dq, ddq], [tau])

    # -- Pinocchio conventions (tests, diagnostics) -------------------------------------------
    def pin_configuration(self, q) -> np.ndarray:
        """Pinocchio's configuration vector (nq) of the reduced model for our q (n)."""
        q = np.asarray(q, dtype=float).reshape(-1)
        out = np.zeros(self.pin_model.nq)
        for j in self.tree:
            if j["kind"] == "continuous":
                out[j["idx_q"]:j["idx_q"] + 2] = (np.cos(q[j["v"]]), np.sin(q[j["v"]]))
            else:
                out[j["idx_q"]] = q[j["v"]]
        return out

    @cached_property
    def pin_permutation(self) -> np.ndarray:
        """``perm[k]`` is the Pinocchio velocity index of our joint k: v_pin[perm] = v."""
        perm = np.zeros(self.dof, dtype=int)
        for j in self.tree:
            perm[j["v"]] = j["idx_v"]
        return perm

    def pin_velocity(self, v) -> np.ndarray:
        """Pinocchio's velocity (or acceleration, or torque) vector for ours."""
        out = np.zeros(self.pin_model.nv)
        out[self.pin_permutation] = np.asarray(v, dtype=float).reshape(-1)
        return out

    def from_pin_vector(self, x) -> np.ndarray:
        """Our ordering of a Pinocchio velocity-space vector (torques, gravity)."""
        return np.asarray(x, dtype=float).reshape(-1)[self.pin_permutation]

    def from_pin_matrix(self, A) -> np.ndarray:
        """Our ordering of a Pinocchio nv x nv matrix (e.g. ``crba``'s M)."""
        A = np.asarray(A, dtype=float)
        perm = self.pin_permutation
        return A[np.ix_(perm, perm)]

    # -- checks -------------------------------------------------------------------------------
    def _check_parameters(self) -> None:
        tree = self.tree
        mass = [j["mass"] for j in tree]
        for i in range(len(tree) - 1, -1, -1):
            if tree[i]["parent"] >= 0:
                mass[tree[i]["parent"]] += mass[i]
        pm = self.pin_model
        for i, j in enumerate(tree):
            if mass[i] > 0:
                continue
            sub = {k for k in range(len(tree)) if _is_in_subtree(tree, k, i)}
            links = [f.name for f in pm.frames
                     if str(f.type).endswith("BODY") and f.parentJoint - 1 in sub]
            missing = [lk for lk in links if lk in self._no_inertial]
            why = (f"the links it carries ({', '.join(links) or 'none'}) have zero mass"
                   + (f"; {', '.join(missing)} ha{'s' if len(missing) == 1 else 've'} no "
                      "<inertial> element" if missing else ""))
            raise ModelError(f"joint {j['name']!r} of {self.path} moves no mass: {why}, so the "
                             "mass tensor M(q) is singular; give the links inertial properties "
                             "or lock the joint (leave it out of robot.joints)", self.source,
                             "robot.joints" if self.joints is not None else "robot.path")


def _is_in_subtree(tree, k: int, root: int) -> bool:
    while k >= 0:
        if k == root:
            return True
        k = tree[k]["parent"]
    return False


# -- the [robot] table ----------------------------------------------------------------------------
def urdf_from_config(table: Mapping, source: str, base_dir: Path) -> UrdfModel:
    """Builder of ``[robot] model = "urdf"`` (keys: see the module docstring)."""
    check_keys(table, ["model", "path", "package", "joints", "locked", "gravity",
                       "viscous_friction"], source, "robot")
    if "path" not in table:
        raise ConfigError("missing key: the URDF file (relative to the problem file, or to the "
                          "package's robot directory with robot.package)", source, "robot.path")
    rel = as_str(table["path"], source, "robot.path")
    if "package" in table:
        path = package_file(as_str(table["package"], source, "robot.package"), rel, source)
    else:
        path = Path(rel) if Path(rel).is_absolute() else Path(base_dir) / rel
    joints = None
    if "joints" in table:
        value = table["joints"]
        if not isinstance(value, list):
            raise ConfigError(f"expected a list of joint names, got {type(value).__name__} "
                              f"{value!r}", source, "robot.joints")
        joints = tuple(as_str(v, source, "robot.joints") for v in value)
    locked = {}
    if "locked" in table:
        if not isinstance(table["locked"], Mapping):
            raise ConfigError("expected a table {joint name = position}, got "
                              f"{type(table['locked']).__name__} {table['locked']!r}", source,
                              "robot.locked")
        locked = {str(k): as_float(v, source, f"robot.locked.{k}")
                  for k, v in table["locked"].items()}
    gravity = None
    if "gravity" in table:
        gravity = tuple(as_vector(table["gravity"], source, "robot.gravity", 3))
    friction = None
    if "viscous_friction" in table:   # its length (one per actuated joint) is checked by check()
        friction = tuple(as_vector(table["viscous_friction"], source, "robot.viscous_friction",
                                   nonnegative=True))
    return UrdfModel(path=str(path.resolve()), joints=joints, locked=locked, gravity=gravity,
                     viscous_friction=friction, source=source)
