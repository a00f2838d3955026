"""Read a URDF file's XML before urdfdom and Pinocchio do, and refuse what they would misread.

urdfdom, the parser inside Pinocchio, reports an ``<inertial>`` it cannot parse
(``mass value="abc"``, ``izz="nan"``) on stderr, and Pinocchio then builds the robot without that
inertia: a different robot, on which a solve converges. :func:`check_urdf` reads the file with
:mod:`xml.etree.ElementTree` first and refuses, naming the file, the link or joint and the
attribute:

* the path: missing, a directory, not a regular file, unreadable, larger than
  :data:`MAX_URDF_BYTES`; the text: not UTF-8 (urdfdom reads nothing else), with ``<!ENTITY>``
  declarations (ElementTree expands them, urdfdom does not); the XML: not well-formed, root not
  ``<robot>``, no robot name;
* every ``<link>``: a name, unique; its ``<inertial>``: ``<origin xyz rpy>`` (three numbers
  each, default zeros), ``<mass value>`` (present, a number >= 0: a negative mass is refused as
  such) and ``<inertia>`` (the six attributes ixx, ixy, ixz, iyy, iyz, izz, present and numbers);
  the origins and sizes of its ``<visual>`` and ``<collision>`` geometry (urdfdom refuses them
  too, and a refusal must not depend on where the mistake is);
* every ``<joint>``: a name, unique; a known type; ``<parent>`` and ``<child>`` links that exist,
  each link the child of one joint at most, one root, no cycle; ``<origin xyz rpy>``; for a
  revolute, continuous or prismatic joint an ``<axis xyz>`` that is not zero; ``<limit>``
  (required for revolute and prismatic joints, as urdfdom requires it: effort and velocity
  present, >= 0, lower <= upper); the numbers of ``<dynamics>``, ``<mimic>``, ``<calibration>``
  and ``<safety_controller>``;
* at least one movable (revolute, continuous or prismatic) joint.

A number is what urdfdom reads: a decimal number (``1``, ``-0.5``, ``2.5e-3``), finite (no
``nan``, ``inf``, ``1e400``), without the Python-only spellings (``1_000``). Magnitudes beyond
:data:`MAX_MASS` kg, :data:`MAX_INERTIA` kg m² and :data:`MAX_LENGTH` m are refused as typing
mistakes. URDF limits are not used by the dynamics (torque bounds come from ``[constraints]``),
so ``1e16`` there is accepted, as several published robots write it.

Not refused: inertia tensors that violate the triangle inequalities or are slightly indefinite
(published robots such as TIAGo and Romeo have such links); the mass tensor M(q) is checked
instead (:meth:`~ocp_toolbox.models.base.RobotModel.check`, and at the boundary states by
:mod:`ocp_toolbox.config`).

:func:`urdfdom_errors` is the second line: around ``pinocchio.buildModelFromUrdf`` it captures
what urdfdom writes on stderr (file descriptor 2) and turns its ``Error:`` lines into a
:class:`~ocp_toolbox.errors.ConfigError`, so that nothing is ever dropped silently; any other
output is passed on to stderr.
"""
from __future__ import annotations

import math
import os
import re
import sys
import tempfile
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from pathlib import Path

from ..errors import ConfigError

__all__ = ["check_urdf", "urdfdom_errors", "MAX_MASS", "MAX_INERTIA", "MAX_LENGTH"]

#: largest plausible link mass, kg (a larger value is a typing mistake)
MAX_MASS = 1e6
#: largest plausible moment or product of inertia, kg m^2
MAX_INERTIA = 1e6
#: largest plausible origin coordinate or geometry size, m
MAX_LENGTH = 1e3
#: largest URDF file read (published robots have at most a few MB)
MAX_URDF_BYTES = 64 * 1024 ** 2

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
MOVABLE = ("revolute", "continuous", "prismatic")
_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
# a decimal number as urdfdom's strToDouble reads it (no nan, inf, hex or underscores)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
#: (element, attribute) -> optional bound on |value|; numbers checked in joint sub-elements
_JOINT_NUMBERS = {
    "dynamics": ("damping", "friction"),
    "mimic": ("multiplier", "offset"),
    "calibration": ("rising", "falling"),
    "safety_controller": ("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity"),
}


class _File:
    """The URDF being checked: raises ConfigErrors naming it and the problem file's key."""

    def __init__(self, path: Path, source: str):
        self.path, self.source = path, source

    def fail(self, where: str, what: str):
        raise ConfigError(f"{self.path}: {where.strip()}: {what}", self.source, "robot.path")

    def number(self, text, where: str, *, bound: float | None = None, unit: str = "") -> float:
        if text is None:
            self.fail(where, "missing; expected a number")
        if not _NUMBER.fullmatch(text.lstrip()):     # urdfdom refuses a trailing space
            self.fail(where, f"expected a number, got {text!r}")
        value = float(text)
        if not math.isfinite(value):
            self.fail(where, f"expected a finite number, got {text!r}")
        if bound is not None and abs(value) > bound:
            self.fail(where, f"expected a magnitude <= {bound:g}{unit} (a larger value is taken "
                             f"for a typing mistake), got {text}")
        return value

    def vector(self, text, where: str, *, bound: float | None = None, unit: str = "",
               size: int = 3) -> list[float]:
        if text is None:
            self.fail(where, f"missing; expected {size} numbers")
        parts = [p for p in text.split(" ") if p]      # urdfdom splits at spaces only
        if len(parts) != size:
            self.fail(where, f"expected {size} numbers separated by spaces, got {text!r}")
        return [self.number(p, where, bound=bound, unit=unit) for p in parts]

    def origin(self, parent: ET.Element, where: str) -> None:
        o = parent.find("origin")
        if o is None:
            return
        if o.get("xyz") is not None:
            self.vector(o.get("xyz"), f"{where}<origin xyz>", bound=MAX_LENGTH, unit=" m")
        if o.get("rpy") is not None:
            self.vector(o.get("rpy"), f"{where}<origin rpy>", bound=MAX_LENGTH, unit=" rad")


def _read(path: Path, source: str) -> tuple[bytes, ET.Element]:
    if path.is_dir():
        raise ConfigError(f"the URDF path {path} is a directory, expected a URDF file", source,
                          "robot.path")
    if not path.exists():
        raise ConfigError(f"URDF file not found: {path}", source, "robot.path")
    if not path.is_file():
        raise ConfigError(f"the URDF path {path} is not a regular file", source, "robot.path")
    try:
        size = path.stat().st_size
        if size > MAX_URDF_BYTES:
            raise ConfigError(f"the URDF file {path} has {size / 1024 ** 2:.3g} MiB, more than "
                              f"any robot needs (at most {MAX_URDF_BYTES // 1024 ** 2} MiB)",
                              source, "robot.path")
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read the URDF file {path}: {exc.strerror}", source,
                          "robot.path") from None
    if b"<!ENTITY" in data:   # expanded by ElementTree, not by urdfdom: they would disagree
        raise ConfigError(f"{path}: <!ENTITY> declarations are not read by urdfdom; write the "
                          "values out", source, "robot.path")
    try:   # urdfdom (TinyXML) reads UTF-8 only, whatever the XML declaration says
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path} is not UTF-8 text (byte {exc.start}: "
                          f"{data[exc.start:exc.start + 1]!r}); save the URDF file as UTF-8",
                          source, "robot.path") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise ConfigError(f"{path} is not valid XML: {exc}", source, "robot.path") from None
    if root.tag != "robot":
        raise ConfigError(f"{path} is not a URDF file: the root element is <{root.tag}>, "
                          "expected <robot>", source, "robot.path")
    return data, root


def _check_link(f: _File, link: ET.Element, name: str) -> None:
    where = f"link {name!r} "
    inertial = link.find("inertial")
    if inertial is not None:
        f.origin(inertial, f"{where}<inertial>")
        mass = inertial.find("mass")
        if mass is None:
            f.fail(f"{where}<inertial>", "no <mass value=...> element")
        m = f.number(mass.get("value"), f"{where}<inertial><mass value>", bound=MAX_MASS,
                     unit=" kg")
        if m < 0:
            f.fail(f"{where}<inertial><mass value>", f"negative mass {mass.get('value')}; "
                   "expected a mass >= 0 kg")
        inertia = inertial.find("inertia")
        if inertia is None:
            f.fail(f"{where}<inertial>", "no <inertia ixx= ixy= ixz= iyy= iyz= izz=> element")
        for attr in _INERTIA:
            f.number(inertia.get(attr), f"{where}<inertial><inertia {attr}>", bound=MAX_INERTIA,
                     unit=" kg m^2")
    for kind in ("visual", "collision"):
        for k, el in enumerate(link.findall(kind)):
            tag = f"{where}<{kind}>" + (f" #{k + 1}" if k else "")
            f.origin(el, tag)
            geometry = el.find("geometry")
            if geometry is None:
                continue
            for shape, attrs in (("box", (("size", 3),)), ("cylinder", (("radius", 1),
                                 ("length", 1))), ("sphere", (("radius", 1),)),
                                 ("mesh", (("scale", 3),))):
                g = geometry.find(shape)
                if g is None:
                    continue
                for attr, size in attrs:
                    if g.get(attr) is None and shape == "mesh":
                        continue
                    f.vector(g.get(attr), f"{tag}<geometry><{shape} {attr}>", bound=MAX_LENGTH,
                             unit=" m", size=size)


def _check_joint(f: _File, joint: ET.Element, name: str, links: set[str]) -> tuple[str, str, str]:
    where = f"joint {name!r} "
    kind = joint.get("type")
    if kind not in JOINT_TYPES:
        f.fail(f"{where}type", f"expected one of {', '.join(JOINT_TYPES)}, got {kind!r}")
    ends = []
    for end in ("parent", "child"):
        el = joint.find(end)
        link = None if el is None else el.get("link")
        if link is None:
            f.fail(f"{where}<{end} link>", "missing")
        if link not in links:
            f.fail(f"{where}<{end} link>", f"no link named {link!r} in the file")
        ends.append(link)
    f.origin(joint, where)
    if kind in MOVABLE:
        axis = joint.find("axis")
        if axis is not None:   # the URDF default is (1, 0, 0)
            xyz = f.vector(axis.get("xyz"), f"{where}<axis xyz>")
            if math.hypot(*xyz) < 1e-12:
                f.fail(f"{where}<axis xyz>", f"the axis of a {kind} joint must not be zero, got "
                                             f"{axis.get('xyz')!r}")
    limit = joint.find("limit")
    if limit is None and kind in ("revolute", "prismatic"):
        f.fail(where, f"a {kind} joint needs a <limit effort= velocity=> element")
    if limit is not None:
        values = {}
        for attr in ("lower", "upper", "effort", "velocity"):
            text = limit.get(attr)
            if text is None and attr in ("effort", "velocity") and kind in ("revolute",
                                                                             "prismatic"):
                f.fail(f"{where}<limit {attr}>", "missing; expected a number >= 0")
            if text is not None:
                values[attr] = f.number(text, f"{where}<limit {attr}>")
        for attr in ("effort", "velocity"):
            if values.get(attr, 0.0) < 0:
                f.fail(f"{where}<limit {attr}>", f"expected a number >= 0, got {values[attr]:g}")
        if values.get("lower", 0.0) > values.get("upper", math.inf):
            f.fail(f"{where}<limit lower>", f"expected lower <= upper, got lower = "
                                            f"{values['lower']:g} > upper = {values['upper']:g}")
    for tag, attrs in _JOINT_NUMBERS.items():
        el = joint.find(tag)
        if el is None:
            continue
        for attr in attrs:
            if el.get(attr) is not None:
                f.number(el.get(attr), f"{where}<{tag} {attr}>")
    return kind, ends[0], ends[1]


def check_urdf(path: Path | str, source: str = "<python>") -> tuple[bytes, ET.Element]:
    """Raise a :class:`~ocp_toolbox.errors.ConfigError` (key ``robot.path``) unless the URDF file
    ``path`` parses to the robot it describes (see the module docstring for what is checked);
    return the file's bytes and its XML root."""
    path = Path(path)
    data, root = _read(path, source)
    f = _File(path, source)
    if not (root.get("name") or "").strip():
        f.fail("<robot name>", "missing; urdfdom refuses a robot without a name")
    links: set[str] = set()
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            f.fail("<link>", "a link without a name")
        if name in links:
            f.fail(f"link {name!r}", "defined twice")
        links.add(name)
        _check_link(f, link, name)
    if not links:
        f.fail("<robot>", "no <link> element")
    joints: dict[str, str] = {}
    parent_of: dict[str, tuple[str, str]] = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        if not name:
            f.fail("<joint>", "a joint without a name")
        if name in joints:
            f.fail(f"joint {name!r}", "defined twice")
        kind, parent, child = _check_joint(f, joint, name, links)
        joints[name] = kind
        if child in parent_of:
            f.fail(f"joint {name!r} <child link>", f"link {child!r} is already the child of joint "
                                                   f"{parent_of[child][0]!r}")
        parent_of[child] = (name, parent)
    roots = sorted(links - set(parent_of))
    if len(roots) != 1:
        f.fail("<robot>", "the links form a closed loop (no root link)" if not roots else
               f"expected one root link (connected by joints to all others), got {len(roots)}: "
               f"{', '.join(roots[:5])}{', ...' if len(roots) > 5 else ''}")
    if not any(kind in MOVABLE for kind in joints.values()):
        kinds = sorted(set(joints.values()))
        f.fail("<robot>", "no movable joint: expected at least one revolute, continuous or "
                          "prismatic joint, got " + (f"only {', '.join(kinds)} joints" if kinds
                                                     else "no joint at all"))
    return data, root


_URDFDOM_ERROR = re.compile(r"^Error:\s*(.*?)\s*$")


@contextmanager
def urdfdom_errors(path: Path | str, source: str = "<python>"):
    """Capture file descriptor 2 in the block (urdfdom writes there, below Python); on exit
    raise a ConfigError (key ``robot.path``) with urdfdom's first ``Error:`` message, if it
    wrote one, and pass everything else on to ``sys.stderr``."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):   # no usable stderr: nothing to capture
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
            errors, rest = [], []
            for line in text.splitlines():
                m = _URDFDOM_ERROR.match(line)
                if m:
                    errors.append(m.group(1))
                elif not (line.strip().startswith("at line ") and "urdf" in line):
                    rest.append(line)
            if any(s.strip() for s in rest):
                print("\n".join(rest), file=sys.stderr)
            if errors:   # urdfdom's first message is the cause, the next says where
                raise ConfigError(f"{path}: urdfdom cannot read the file: "
                                  f"{'; '.join(errors[:3])}", source, "robot.path") from None
