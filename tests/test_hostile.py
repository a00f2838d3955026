"""Hostile input: a table of inputs a careless (or hostile) user could give the CLI.

Every row is one input and must be refused at once: exit status 2 (unless the row says
otherwise), one line on stderr containing the row's message fragment (which names the file,
the key or the flag and what was expected), nothing on stdout, no Python traceback and no file
written or changed. :func:`test_hostile_input` runs each row in-process through
``ocp_toolbox.cli.main`` (with file descriptor 2 captured, so that urdfdom's output below Python
would be seen); :func:`test_real_entry_point` runs a few of them as ``python -m
ocp_toolbox.cli`` in a subprocess.

To add a row, append ``H(id, command line, fragment, ...)`` to :data:`ROWS`; the command runs in
a fresh temporary directory, in which ``p.toml`` is the problem file (:data:`GOOD`, or
:data:`URDF_PROBLEM` with ``robot="urdf"``, after the ``edit`` replacements) and ``arm.urdf``
the URDF (the shipped two-link arm after the ``urdf`` replacements). ``files`` adds files
(text, bytes, :data:`DIR` for a directory, :class:`Sparse` for a large file that costs no
disk), ``env`` sets environment variables, ``{root}`` in the command line is the repository.
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field

import pytest

from ocp_toolbox.cli import main

from conftest import ROOT, problem_text  # noqa: E402

ARM = (ROOT / "studies" / "robots" / "two_link_arm.urdf").read_text(encoding="utf-8")

GOOD = problem_text(nodes=10, name="hostile")

URDF_PROBLEM = GOOD.replace('model = "two_link"\ntheta = [2.351, 0.084, 0.102, 38.465, 1.825]',
                            'model = "urdf"\npath = "arm.urdf"')

# two revolute joints (z, then y) carrying a point mass at c = (-sin 0.5, 0, cos 0.5): M11 =
# sin^2(q2 - 0.5), so M(q) is singular exactly at q2 = 0.5 (off every random sample of the
# model check; only the boundary-state check sees it)
SINGULAR_URDF = """<robot name="singular">
  <link name="base"/>
  <link name="l1"><inertial><mass value="0.0"/>
    <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><origin xyz="-0.479425538604203 0 0.8775825618903728"/>
    <mass value="1.0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <axis xyz="0 1 0"/></joint>
</robot>
"""

FIXED_ONLY = ARM.replace('type="revolute"', 'type="fixed"')
ONE_LINK_URDF = '<robot name="lonely"><link name="base"/></robot>'
GOLDEN = "problem,backend,T,qT,nodes,pi,rtol\none_link,chfe,1.0,,60,8.341534943727336,1e-08\n"
README = "<!-- BEGIN t/table.md -->\nold\n<!-- END t/table.md -->\n"
LATIN1 = GOOD.replace('name = "hostile"', 'name = "Santibáñez"').encode("latin-1")
#: a path component longer than any file system allows (255 bytes)
LONG = "x" * 300

DIR = object()   # files value: make a directory


@dataclass(frozen=True)
class Sparse:
    """files value: a file of ``size`` bytes (sparse, so it costs no disk or time)."""
    size: int


@dataclass
class H:
    """One hostile input (see the module docstring)."""
    id: str
    argv: str
    fragment: str
    edit: list = field(default_factory=list)
    robot: str = "two_link"
    urdf: list = field(default_factory=list)
    files: dict = field(default_factory=dict)
    env: dict = field(default_factory=dict)
    code: int = 2


def T(value: str) -> list:     # an edit of the horizon
    return [("T = 1.0", f"T = {value}")]


ROWS = [
    # -- the encoding and the file itself ------------------------------------------------------
    H("binary problem file", "solve b.toml", "b.toml: not UTF-8 text",
      files={"b.toml": bytes(range(256))}),
    H("Latin-1 problem file", "solve l.toml", "l.toml: not UTF-8 text", files={"l.toml": LATIN1}),
    H("UTF-16 problem file", "solve u.toml", "u.toml: not UTF-8 text",
      files={"u.toml": GOOD.encode("utf-16")}),
    H("NUL byte in the problem file", "solve n.toml", "contains NUL bytes",
      files={"n.toml": GOOD + "\x00"}),
    H("empty problem file", "solve e.toml", "e.toml [robot]: missing table", files={"e.toml": ""}),
    H("problem file is a directory", "solve d.toml", "d.toml: is a directory",
      files={"d.toml": DIR}),
    H("problem file missing", "solve absent.toml", "absent.toml: file not found"),
    H("problem file too large", "solve big.toml", "too large for a file",
      files={"big.toml": Sparse(64 * 1024 ** 2)}),
    H("problem file is a device", "solve /dev/null", "/dev/null: not a regular file"),
    H("invalid TOML", "solve p.toml", "p.toml: not valid TOML", edit=[("[solver]", "[solver")]),
    H("TOML arrays nested 2000 deep", "solve p.toml", "nested too deeply",
      edit=[("nodes = 10", "nodes = " + "[" * 2000 + "]" * 2000)]),
    H("TOML dotted key 10000 deep (quadratic in tomllib)", "solve p.toml", "levels deep",
      edit=[("nodes = 10", "nodes = 10\n" + "a" + ".a" * 10000 + " = 1")]),
    # -- top-level keys ------------------------------------------------------------------------
    H("unknown table", "solve p.toml", "p.toml [solverr]: unknown key",
      edit=[("[solver]", "[solverr]")]),
    H("name not a string", "solve p.toml", "p.toml [name]: expected a string",
      edit=[('name = "hostile"', "name = 5")]),
    H("description not a string", "solve p.toml", "[description]: expected a string",
      edit=[('name = "hostile"', 'name = "hostile"\ndescription = []')]),
    H("robot not a table", "solve p.toml", "[robot]: expected a table",
      edit=[('name = "hostile"', 'robot = 5'), (GOOD[GOOD.index("[robot]"):
                                                    GOOD.index("[boundary]")], "")]),
    H("boundary not a table", "solve p.toml", "[boundary]: expected a table",
      edit=[('name = "hostile"', 'boundary = "x"'), (GOOD[GOOD.index("[boundary]"):
                                                         GOOD.index("[solver]")], "")]),
    H("constraints not a table", "solve p.toml", "[constraints]: expected a table",
      edit=[('name = "hostile"', "constraints = 1")]),
    # -- [robot] -------------------------------------------------------------------------------
    H("model missing", "solve p.toml", "[robot.model]: missing key",
      edit=[('model = "two_link"\n', "")]),
    H("model not a string", "solve p.toml", "[robot.model]: expected a string",
      edit=[('model = "two_link"', "model = 2")]),
    H("model unknown", "solve p.toml", "[robot.model]: unknown model 'three_link'",
      edit=[('"two_link"', '"three_link"')]),
    H("theta too short", "solve p.toml", "[robot.theta]: expected a vector of length 5",
      edit=[("38.465, 1.825]", "38.465]")]),
    H("theta a string", "solve p.toml", "[robot.theta]: expected a list of numbers",
      edit=[("theta = [2.351, 0.084, 0.102, 38.465, 1.825]", 'theta = "abc"')]),
    H("theta a boolean", "solve p.toml", "[robot.theta]: expected a number, got bool",
      edit=[("0.084", "true")]),
    H("theta nan", "solve p.toml", "[robot.theta]: expected a finite number",
      edit=[("0.084", "nan")]),
    H("theta absurd", "solve p.toml", "[robot.theta]: expected a magnitude <= 1e+06",
      edit=[("38.465", "1e300")]),
    H("theta not positive definite", "solve p.toml", "[robot.theta]: the parameters make",
      edit=[("2.351", "0.1")]),
    H("friction negative", "solve p.toml", "[robot.viscous_friction]: expected a number >= 0",
      edit=[('model = "two_link"', 'model = "two_link"\nviscous_friction = [-1, 0]')]),
    H("friction wrong length", "solve p.toml", "[robot.viscous_friction]: expected a vector",
      edit=[('model = "two_link"', 'model = "two_link"\nviscous_friction = [1]')]),
    H("friction absurd", "solve p.toml", "[robot.viscous_friction]: expected a magnitude",
      edit=[('model = "two_link"', 'model = "two_link"\nviscous_friction = [1e300, 0]')]),
    H("one_link inertia zero", "solve p.toml", "[robot.inertia]: the mass tensor",
      edit=[('model = "two_link"\ntheta = [2.351, 0.084, 0.102, 38.465, 1.825]',
             'model = "one_link"\ninertia = 0.0')]),
    H("one_link inertia a string", "solve p.toml", "[robot.inertia]: expected a number",
      edit=[('model = "two_link"\ntheta = [2.351, 0.084, 0.102, 38.465, 1.825]',
             'model = "one_link"\ninertia = "heavy"')]),
    H("one_link omega negative", "solve p.toml", "[robot.omega]: expected omega >= 0",
      edit=[('model = "two_link"\ntheta = [2.351, 0.084, 0.102, 38.465, 1.825]',
             'model = "one_link"\nomega = -1.0')]),
    H("one_link omega absurd", "solve p.toml", "[robot.omega]: expected a magnitude <= 10000 1/s",
      edit=[('model = "two_link"\ntheta = [2.351, 0.084, 0.102, 38.465, 1.825]',
             'model = "one_link"\nomega = 1e300')]),
    H("robot unknown key", "solve p.toml", "[robot.mass]: unknown key",
      edit=[('model = "two_link"', 'model = "two_link"\nmass = 3')]),
    # -- [boundary] ----------------------------------------------------------------------------
    H("T missing", "solve p.toml", "[boundary.T]: missing key", edit=[("T = 1.0\n", "")]),
    H("T a string", "solve p.toml", "[boundary.T]: expected a number, got str",
      edit=T('"1.0"')),
    H("T a boolean", "solve p.toml", "[boundary.T]: expected a number, got bool", edit=T("true")),
    H("T zero", "solve p.toml", "[boundary.T]: expected a horizon T > 0", edit=T("0.0")),
    H("T negative", "solve p.toml", "[boundary.T]: expected a horizon T > 0", edit=T("-1.0")),
    H("T inf", "solve p.toml", "[boundary.T]: expected a finite number", edit=T("inf")),
    H("T = 1e300", "solve p.toml", "[boundary.T]: expected a horizon 0.001 s <= T <= 100000 s",
      edit=T("1e300")),
    H("T = 1e-300", "solve p.toml", "[boundary.T]: expected a horizon 0.001 s", edit=T("1e-300")),
    H("T an integer of 400 digits", "solve p.toml", "an integer of 400 digits",
      edit=T("9" * 400)),
    H("q0 wrong length", "solve p.toml", "[boundary.q0]: expected a vector of length 2",
      edit=[("q0 = [0.0, 0.0]", "q0 = [0.0, 0.0, 0.0]")]),
    H("q0 nested list", "solve p.toml", "[boundary.q0]: expected a number, got list",
      edit=[("q0 = [0.0, 0.0]", "q0 = [[0.0], [0.0]]")]),
    H("q0 absurd", "solve p.toml", "[boundary.q0]: expected a magnitude <= 1000 rad or m",
      edit=[("q0 = [0.0, 0.0]", "q0 = [1e300, 0.0]")]),
    H("v0 nan", "solve p.toml", "[boundary.v0]: expected a finite number",
      edit=[("v0 = [0.0, 0.0]", "v0 = [nan, 0.0]")]),
    H("v0 absurd", "solve p.toml", "[boundary.v0]: expected a magnitude <= 10000 rad/s",
      edit=[("v0 = [0.0, 0.0]", "v0 = [0.0, 1e6]")]),
    H("qT without vT", "solve p.toml", "[boundary.vT]: missing key",
      edit=[("vT = [0.0, 0.0]\n", "")]),
    H("qT empty", "solve p.toml", "[boundary.qT]: expected a vector of length 2, got length 0",
      edit=[("qT = [0.8, 1.0]", "qT = []")]),
    H("vT a string", "solve p.toml", "[boundary.vT]: expected a list of numbers",
      edit=[("vT = [0.0, 0.0]", 'vT = "fast"')]),
    H("boundary unknown key", "solve p.toml", "[boundary.qt]: unknown key",
      edit=[("T = 1.0", "T = 1.0\nqt = [1, 2]")]),
    # -- [solver] ------------------------------------------------------------------------------
    H("backend unknown", "solve p.toml", "[solver.backend]: unknown backend 'magic'",
      edit=[('backend = "chfe"', 'backend = "magic"')]),
    H("backend not a string", "solve p.toml", "[solver.backend]: expected a string",
      edit=[('backend = "chfe"', "backend = 5")]),
    H("backend empty", "solve p.toml", "[solver.backend]: unknown backend ''",
      edit=[('backend = "chfe"', 'backend = ""')]),
    H("nodes zero", "solve p.toml", "[solver.nodes]: expected an integer >= 1",
      edit=[("nodes = 10", "nodes = 0")]),
    H("nodes a float", "solve p.toml", "[solver.nodes]: expected an integer, got float",
      edit=[("nodes = 10", "nodes = 1.5")]),
    H("nodes 1e12", "solve p.toml", "[solver.nodes]: expected an integer <= 1000000000",
      edit=[("nodes = 10", "nodes = 1_000_000_000_000")]),
    H("per-backend nodes negative", "solve p.toml", "[solver.qhfe.nodes]: expected an integer >= 1",
      edit=[("nodes = 10", "nodes = 10\n[solver.qhfe]\nnodes = -1")]),
    H("unknown solver option", "solve p.toml", "[solver.tolerance]: unknown option",
      edit=[("nodes = 10", "nodes = 10\ntolerance = 1e-8")]),
    H("globalization misspelt", "solve p.toml", "[solver.globalization]: expected one of 'auto', "
      "'lowest', 'none', got 'atuo'", edit=[("nodes = 10", 'nodes = 10\nglobalization = "atuo"')]),
    H("another backend's option at the top of [solver]", "solve p.toml --backend "
      "indirect-shooting --set solver.segments=4", "[solver.segments]: unknown option for "
      "backend 'chfe'; expected one of: control_form, damping, globalization, jit, last_step, "
      "linear_solver, max_iterations, start, tol ('segments' is an option of "
      "'indirect-shooting': the options of a backend other than solver.backend go in its own "
      "table, e.g. solver.indirect-shooting.segments)"),
    H("globalization for a direct backend", "solve p.toml --backend collocation "
      "--set solver.collocation.globalization='\"none\"'",
      "[solver.collocation.globalization]: unknown option for backend 'collocation'"),
    # -- [constraints] -------------------------------------------------------------------------
    H("torque_max negative", "solve p.toml", "[constraints.torque_max]: expected a number > 0",
      edit=[("[solver]", "[constraints]\ntorque_max = [-1, 1]\n[solver]")]),
    H("torque_max absurd", "solve p.toml", "[constraints.torque_max]: expected a magnitude",
      edit=[("[solver]", "[constraints]\ntorque_max = [1e300, 1]\n[solver]")]),
    H("torque_max wrong length", "solve p.toml", "[constraints.torque_max]: expected a vector",
      edit=[("[solver]", "[constraints]\ntorque_max = [1]\n[solver]")]),
    H("constraints unknown key", "solve p.toml", "[constraints.torque_min]: unknown key",
      edit=[("[solver]", "[constraints]\ntorque_min = [1, 1]\n[solver]")]),
    # -- --set ---------------------------------------------------------------------------------
    H("--set without =", "solve p.toml --set boundary.T", "--set: expected KEY=VALUE"),
    H("--set without key", "solve p.toml --set =5", "--set: expected a dotted key"),
    H("--set empty key part", "solve p.toml --set boundary..T=1", "expected a dotted key"),
    H("--set without value", "solve p.toml --set boundary.T=", "expected a TOML value after"),
    H("--set a bare word", "solve p.toml --set boundary.T=abc",
      "(--set boundary.T) [boundary.T]: expected a number, got str 'abc'"),
    H("--set a size the guards refuse", "solve p.toml --set solver.chfe.nodes=100000000",
      "p.toml (--set solver.chfe.nodes) [solver.chfe.nodes]: backend 'chfe' with nodes = "
      "100000000 would need about"),
    H("--set a peer's size the guards refuse", "solve p.toml --backend rockit --set "
      "solver.rockit.substeps=1000000", "(--set solver.rockit.substeps) "
      "[solver.rockit.substeps]: backend 'rockit' with nodes = 4, substeps = 1000000"),
    H("--set into a number", "solve p.toml --set boundary.T.x=1", "boundary.T is not a table"),
    H("--set wrong length", "solve p.toml --set boundary.q0=[0,0,0]", "length 2"),
    H("--set absurd T", "solve p.toml --set boundary.T=1e300", "T <= 100000 s"),
    H("--set a value nested 3000 deep", "solve p.toml --set boundary.T=" + "[" * 3000 +
      "]" * 3000, "--set: expected a TOML value, got arrays or tables nested too deeply"),
    H("--set unknown table", "solve p.toml --set nosuch.key=1", "[nosuch]: unknown key"),
    H("--set model without its keys", "solve p.toml --set robot.model=urdf",
      "[robot.theta]: unknown key"),
    # -- solve's flags -------------------------------------------------------------------------
    H("--backend empty", "solve p.toml --backend ''", "--backend: expected a backend name"),
    H("--backend blank", "solve p.toml --backend ' '", "--backend: expected a backend name"),
    H("--backend unknown", "solve p.toml --backend nope", "--backend: unknown backend 'nope'"),
    H("--nodes zero", "solve p.toml --nodes 0", "--nodes: expected an integer 1 <= N"),
    H("--nodes 1e10", "solve p.toml --nodes 10000000000", "--nodes: expected an integer 1 <= N"),
    H("--nodes not a number", "solve p.toml --nodes x", "invalid int value: 'x'"),
    H("--sample without --save", "solve p.toml --sample 0.01", "--sample: --sample needs --save"),
    H("--sample zero", "solve p.toml --save plan.csv --sample 0", "--sample: expected a sample"),
    H("--sample nan", "solve p.toml --save plan.csv --sample nan", "--sample: expected a sample"),
    H("--sample longer than T", "solve p.toml --save plan.csv --sample 2",
      "--sample: expected a sample period 0 < DT <= T = 1 s"),
    H("--sample 1e-9 (a 1e9-sample plan)", "solve p.toml --save plan.csv --sample 1e-9",
      "plan.csv [--sample]: sampling T = 1 s every 1e-09 s"),
    H("--save unknown ending", "solve p.toml --save plan.txt", "unknown plan format '.txt'"),
    H("--save missing directory", "solve p.toml --save nodir/plan.csv",
      "nodir/plan.csv [--save]: directory nodir does not exist"),
    H("--save under a file", "solve p.toml --save afile/plan.csv",
      "[--save]: afile is a file, so nothing can be written under it", files={"afile": "x"}),
    H("--save a directory", "solve p.toml --save out.csv", "out.csv [--save]: is a directory",
      files={"out.csv": DIR}),
    H("--plot unknown ending", "solve p.toml --plot fig.gif", "unknown file ending '.gif'"),
    H("--plot no ending", "solve p.toml --plot fig", "fig [--plot]: no file ending"),
    H("--plot missing directory", "solve p.toml --plot nodir/fig.png",
      "[--plot]: directory nodir does not exist"),
    H("--plot under a file", "solve p.toml --plot afile/fig.png", "afile is a file",
      files={"afile": "x"}),
    H("--plot under a file, deeper", "solve p.toml --plot afile/a/b/fig.png",
      "afile is a file, so nothing can be written under it", files={"afile": "x"}),
    H("--plot a directory", "solve p.toml --plot fig.png", "fig.png [--plot]: is a directory",
      files={"fig.png": DIR}),
    H("--plot a device", "solve p.toml --plot /dev/null", "/dev/null [--plot]: is not a regular"),
    H("--plot name too long", f"solve p.toml --plot {LONG}.png", "too long for the file system"),
    # -- compare -------------------------------------------------------------------------------
    H("compare --backends empty", "compare p.toml --backends ''",
      "--backends: expected a comma-separated list"),
    H("compare --backends only commas", "compare p.toml --backends ' , '",
      "--backends: expected a comma-separated list"),
    H("compare --backends empty name", "compare p.toml --backends chfe,,qhfe",
      "--backends: an empty backend name"),
    H("compare --backends repeated", "compare p.toml --backends chfe,chfe",
      "--backends: backends listed twice: chfe"),
    H("compare --backends misspelt", "compare p.toml --backends chfee",
      "--backends: unknown backend 'chfee'"),
    H("compare --nodes zero", "compare p.toml --nodes 0", "--nodes: expected an integer"),
    # -- pi_tol (issue 13): the flag, the problem file's keys, and beside a resolution ---------
    H("--pi-tol zero", "solve p.toml --pi-tol 0", "--pi-tol: expected a finite relative PI "
      "tolerance > 0, got 0.0"),
    H("--pi-tol negative", "solve p.toml --pi-tol=-1e-6", "--pi-tol: expected a finite relative"),
    H("--pi-tol nan", "solve p.toml --pi-tol nan", "--pi-tol: expected a finite relative PI"),
    H("--pi-tol inf", "solve p.toml --pi-tol inf", "--pi-tol: expected a finite relative PI"),
    H("--pi-tol absurd (1)", "solve p.toml --pi-tol 1", "--pi-tol: expected 1e-12 <= pi_tol <= 0.1"),
    H("--pi-tol below double precision", "solve p.toml --pi-tol 1e-16",
      "--pi-tol: expected 1e-12 <= pi_tol <= 0.1"),
    H("--pi-tol not a number", "solve p.toml --pi-tol x", "invalid float value: 'x'"),
    H("--pi-tol with --nodes", "solve p.toml --pi-tol 1e-8 --nodes 20",
      "--pi-tol: give --nodes (a fixed resolution) or --pi-tol"),
    H("compare --pi-tol with --nodes", "compare p.toml --pi-tol 1e-8 --nodes 20",
      "--pi-tol: give --nodes (a fixed resolution) or --pi-tol"),
    H("compare --pi-tol zero", "compare p.toml --pi-tol 0", "--pi-tol: expected a finite"),
    H("pi_tol beside nodes", "solve p.toml", "p.toml [solver.pi_tol]: give solver.nodes (a "
      "fixed resolution) or pi_tol", edit=[("nodes = 10", "nodes = 10\npi_tol = 1e-8")]),
    H("pi_tol a string", "solve p.toml", "p.toml [solver.pi_tol]: expected a relative PI "
      "tolerance (a number), got str", edit=[("nodes = 10", 'pi_tol = "small"')]),
    H("pi_tol negative", "solve p.toml", "p.toml [solver.pi_tol]: expected a finite relative",
      edit=[("nodes = 10", "pi_tol = -1e-8")]),
    H("pi_tol nan", "solve p.toml", "p.toml [solver.pi_tol]: expected a finite relative",
      edit=[("nodes = 10", "pi_tol = nan")]),
    H("pi_tol absurd", "solve p.toml", "p.toml [solver.pi_tol]: expected 1e-12 <= pi_tol",
      edit=[("nodes = 10", "pi_tol = 0.5")]),
    H("per-backend pi_tol beside nodes", "solve p.toml --backend qhfe",
      "[solver.qhfe.pi_tol]: give solver.qhfe.nodes",
      edit=[("nodes = 10", "nodes = 10\n[solver.qhfe]\nnodes = 8\npi_tol = 1e-8")]),
    H("indirect pi_tol beside steps", "solve p.toml --backend indirect-shooting",
      "[solver.indirect-shooting.pi_tol]: give solver.indirect-shooting.steps",
      edit=[("nodes = 10", "nodes = 10\n[solver.indirect-shooting]\nsteps = 400\n"
             "pi_tol = 1e-8")]),
    H("indirect CVODES with pi_tol", "solve p.toml --backend indirect-shooting --pi-tol 1e-8",
      "--pi-tol: backend 'indirect-shooting' has no PI error estimate of known order",
      edit=[("nodes = 10", "nodes = 10\n[solver.indirect-shooting]\nintegrator = 'cvodes'")]),
    H("pi_tol on an initial-value problem", "solve p.toml --pi-tol 1e-8",
      "--pi-tol: an initial-value problem has no PI (6) for pi_tol to bound",
      edit=[("qT = [0.8, 1.0]\nvT = [0.0, 0.0]\n", "")]),
    H("compare with pi_tol on an initial-value problem", "compare p.toml --pi-tol 1e-8",
      "--pi-tol: an initial-value problem has no PI (6) for pi_tol to bound",
      edit=[("qT = [0.8, 1.0]\nvT = [0.0, 0.0]\n", "")]),
    H("scipy-bvp with pi_tol", "solve p.toml --backend scipy-bvp --pi-tol 1e-8",
      "--pi-tol: backend 'scipy-bvp' has no PI error estimate of known order in a resolution "
      "with these options (its accuracy is set by its option tol"),
    H("max_nodes zero", "solve p.toml", "p.toml [solver.max_nodes]: expected an integer 1 <=",
      edit=[("nodes = 10", "pi_tol = 1e-8\nmax_nodes = 0")]),
    H("max_nodes a float", "solve p.toml", "p.toml [solver.max_nodes]: expected an integer",
      edit=[("nodes = 10", "pi_tol = 1e-8\nmax_nodes = 1.5")]),
    H("--set solver.pi_tol negative", "solve p.toml --set solver.pi_tol=-1",
      "[solver.pi_tol]: expected a finite relative PI tolerance", edit=[("nodes = 10", "")]),
    H("compare binary problem", "compare b.toml", "b.toml: not UTF-8 text",
      files={"b.toml": b"\xff\xfe\x00"}),
    H("compare absurd T", "compare p.toml --set boundary.T=1e300", "T <= 100000 s"),
    # -- backends ------------------------------------------------------------------------------
    H("backends unknown name", "backends nope", "unknown backend 'nope'"),
    H("backends empty name", "backends ''", "NAME: expected a backend name"),
    # -- regress -------------------------------------------------------------------------------
    H("regress outside the repository", "regress", "from the repository root"),
    H("regress golden missing", "regress --file g.csv", "g.csv: golden file not found"),
    H("regress golden Latin-1", "regress --file g.csv", "g.csv: not UTF-8 text",
      files={"g.csv": GOLDEN.replace("one_link", "one_línk").encode("latin-1")}),
    H("regress golden a directory", "regress --file g.csv", "g.csv: is a directory",
      files={"g.csv": DIR}),
    H("regress golden bad header", "regress --file g.csv --problems {root}/studies/problems",
      "[header]: expected the columns", files={"g.csv": "a,b\n1,2\n"}),
    H("regress problems directory missing", "regress --file g.csv --problems nowhere",
      "nowhere [--problems]: the problems directory does not exist", files={"g.csv": GOLDEN}),
    H("regress --update into a missing directory", "regress --update --file nodir/g.csv",
      "[--file]: directory nodir does not exist"),
    H("regress --update unknown ending", "regress --update --file g.txt",
      "unknown file ending '.txt'"),
    H("regress --update spec Latin-1", "regress --update --file g.csv --spec s.toml "
      "--problems {root}/studies/problems", "s.toml: not UTF-8 text", files={"s.toml": LATIN1}),
    # -- report --------------------------------------------------------------------------------
    H("report --check outside the repository", "report --check", "from the repository root"),
    H("report outside the repository", "report", "from the repository root"),
    H("report README missing", "report --readme R.md", "R.md: README file not found"),
    H("report README Latin-1", "report --readme R.md", "R.md: not UTF-8 text",
      files={"R.md": "é".encode("latin-1")}),
    H("report README a directory", "report --check --readme R.md", "R.md: is a directory",
      files={"R.md": DIR}),
    H("report block file missing", "report --check --readme results/R.md",
      "results/R.md [t/table.md]: the block's file", files={"results/R.md": README}),
    H("report block file Latin-1", "report --readme results/R.md", "table.md: not UTF-8 text",
      files={"results/R.md": README, "t/table.md": "é".encode("latin-1")}),
    # -- bench ---------------------------------------------------------------------------------
    H("bench --out a file", "bench --out afile", "afile [--out]: is a file, expected a directory",
      files={"afile": "x"}),
    H("bench --out under a file", "bench --out afile/sub", "afile is a file",
      files={"afile": "x"}),
    H("bench --out holds a directory where a result goes", "bench --quick --out o",
      "o/summary.json [--out]: is a directory", files={"o/summary.json": DIR}),
    H("bench --repeats zero", "bench --repeats 0", "--repeats: expected an integer 1 <= R"),
    H("bench --repeats negative", "bench --repeats -3", "--repeats: expected an integer 1 <= R"),
    H("bench --repeats absurd", "bench --repeats 1000000", "--repeats: expected an integer"),
    # -- environment variables -----------------------------------------------------------------
    H("OCP_TOOLBOX_MAX_MEMORY not a size", "solve p.toml",
      "environment [OCP_TOOLBOX_MAX_MEMORY]: expected a size",
      env={"OCP_TOOLBOX_MAX_MEMORY": "abc"}),
    H("OCP_TOOLBOX_MAX_MEMORY negative", "solve p.toml",
      "[OCP_TOOLBOX_MAX_MEMORY]: expected a size > 0",
      env={"OCP_TOOLBOX_MAX_MEMORY": "-1G"}),
    H("OCP_TOOLBOX_MAX_MEMORY nan", "solve p.toml", "[OCP_TOOLBOX_MAX_MEMORY]: expected a size > 0",
      env={"OCP_TOOLBOX_MAX_MEMORY": "nanG"}),
    H("OCP_TOOLBOX_MAX_SECONDS not a number", "solve p.toml",
      "environment [OCP_TOOLBOX_MAX_SECONDS]: expected a number",
      env={"OCP_TOOLBOX_MAX_SECONDS": "abc"}),
    H("OCP_TOOLBOX_MAX_SECONDS zero", "solve p.toml",
      "[OCP_TOOLBOX_MAX_SECONDS]: expected a number > 0",
      env={"OCP_TOOLBOX_MAX_SECONDS": "0"}),
    H("OCP_TOOLBOX_MAX_SECONDS inf", "solve p.toml", "[OCP_TOOLBOX_MAX_SECONDS]: expected a finite",
      env={"OCP_TOOLBOX_MAX_SECONDS": "inf"}),
    H("OCP_TOOLBOX_ALLOW_LARGE not a flag", "solve p.toml",
      "[OCP_TOOLBOX_ALLOW_LARGE]: expected one of",
      env={"OCP_TOOLBOX_ALLOW_LARGE": "maybe"}),
    H("OCP_TOOLBOX_JIT not a flag", "solve p.toml", "[OCP_TOOLBOX_JIT]: expected one of",
      env={"OCP_TOOLBOX_JIT": "perhaps"}),
    H("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS not a number", "solve p.toml",
      "[OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS]: expected an integer",
      env={"OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS": "lots"}),
    H("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS negative", "solve p.toml",
      "[OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS]: expected a number >= 0",
      env={"OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS": "-5"}),
    H("OCP_TOOLBOX_CACHE under a file", "solve p.toml",
      "environment [OCP_TOOLBOX_CACHE]: afile/cache: afile is a file",
      env={"OCP_TOOLBOX_CACHE": "afile/cache"}, files={"afile": "x"}),
    H("bad environment, any command", "backends", "[OCP_TOOLBOX_MAX_MEMORY]: expected a size",
      env={"OCP_TOOLBOX_MAX_MEMORY": "4 gigs"}),
    # -- URDF robots -----------------------------------------------------------------------------
    H("URDF path a directory", "solve p.toml", "is a directory, expected a URDF file",
      robot="urdf", files={"arm.urdf": DIR}),
    H("URDF missing", "solve p.toml", "[robot.path]: URDF file not found", robot="urdf",
      files={"arm.urdf": None}),
    H("URDF mass not a number", "solve p.toml",
      "link 'link1' <inertial><mass value>: expected a number, got 'abc'", robot="urdf",
      urdf=[('value="23.902"', 'value="abc"')]),
    H("URDF mass nan", "solve p.toml", "<mass value>: expected a number, got 'nan'",
      robot="urdf", urdf=[('value="23.902"', 'value="nan"')]),
    H("URDF mass 1e400", "solve p.toml", "<mass value>: expected a finite number",
      robot="urdf", urdf=[('value="23.902"', 'value="1e400"')]),
    H("URDF mass with a trailing space", "solve p.toml", "<mass value>: expected a number",
      robot="urdf", urdf=[('value="23.902"', 'value="23.902 "')]),
    H("URDF mass negative", "solve p.toml", "link 'link1' <inertial><mass value>: negative mass",
      robot="urdf", urdf=[('value="23.902"', 'value="-23.902"')]),
    H("URDF mass absurd", "solve p.toml", "<mass value>: expected a magnitude <= 1e+06 kg",
      robot="urdf", urdf=[('value="23.902"', 'value="1e30"')]),
    H("URDF mass element missing", "solve p.toml", "link 'link1' <inertial>: no <mass",
      robot="urdf", urdf=[('<mass value="23.902"/>', "")]),
    H("URDF izz nan", "solve p.toml", "link 'link1' <inertial><inertia izz>: expected a number",
      robot="urdf", urdf=[('izz="0.05"', 'izz="nan"')]),
    H("URDF ixy missing", "solve p.toml", "<inertia ixy>: missing", robot="urdf",
      urdf=[('ixy="0" ixz="0" iyz="0"/>\n    </inertial>\n  </link>\n\n  <link name="link2">',
             'ixz="0" iyz="0"/>\n    </inertial>\n  </link>\n\n  <link name="link2">')]),
    H("URDF inertia element missing", "solve p.toml", "link 'link2' <inertial>: no <inertia",
      robot="urdf", urdf=[('<inertia ixx="0.09308018191557389"', '<inertiaX ixx="0"')]),
    H("URDF inertial origin two numbers", "solve p.toml",
      "<inertial><origin xyz>: expected 3 numbers", robot="urdf",
      urdf=[('xyz="0 0 -0.09074836265557912"', 'xyz="0 -0.09074836265557912"')]),
    H("URDF inertial rpy not a number", "solve p.toml", "<inertial><origin rpy>: expected a number",
      robot="urdf", urdf=[('rpy="0 0 0"/>\n      <mass value="3.880"/>',
                           'rpy="0 0 q"/>\n      <mass value="3.880"/>')]),
    H("URDF joint origin inf", "solve p.toml", "joint 'elbow' <origin xyz>: expected a number",
      robot="urdf", urdf=[('xyz="0 0 -0.45152876712328777"', 'xyz="0 0 inf"')]),
    H("URDF joint origin absurd", "solve p.toml", "joint 'elbow' <origin xyz>: expected a "
      "magnitude <= 1000 m", robot="urdf",
      urdf=[('xyz="0 0 -0.45152876712328777"', 'xyz="0 0 -1e300"')]),
    H("URDF axis zero", "solve p.toml", "joint 'elbow' <axis xyz>: the axis of a revolute joint",
      robot="urdf", urdf=[('<axis xyz="0 1 0"/>\n    <limit lower="-3.1416" upper="3.1416" '
                           'effort="15"', '<axis xyz="0 0 0"/>\n    <limit lower="-3.1416" '
                           'upper="3.1416" effort="15"')]),
    H("URDF axis two numbers", "solve p.toml", "<axis xyz>: expected 3 numbers", robot="urdf",
      urdf=[('<axis xyz="0 1 0"/>', '<axis xyz="0 1"/>')]),
    # XML turns the tabs into spaces for ElementTree, not for urdfdom's TinyXML: urdfdom's error
    H("URDF axis separated by tabs", "solve p.toml", "urdfdom cannot read the file: Malformed "
      "axis element for joint [shoulder]", robot="urdf",
      urdf=[('<axis xyz="0 1 0"/>', '<axis xyz="0\t1\t0"/>')]),
    H("URDF limit not a number", "solve p.toml", "joint 'elbow' <limit lower>: expected a number",
      robot="urdf", urdf=[('lower="-3.1416" upper="3.1416" effort="15"',
                           'lower="abc" upper="3.1416" effort="15"')]),
    H("URDF limit effort missing", "solve p.toml", "<limit effort>: missing", robot="urdf",
      urdf=[('effort="15" ', "")]),
    H("URDF limit effort negative", "solve p.toml", "<limit effort>: expected a number >= 0",
      robot="urdf", urdf=[('effort="15"', 'effort="-15"')]),
    H("URDF limit element missing", "solve p.toml", "a revolute joint needs a <limit",
      robot="urdf", urdf=[('<limit lower="-3.1416" upper="3.1416" effort="15" velocity="6"/>',
                           "")]),
    H("URDF limit lower above upper", "solve p.toml", "expected lower <= upper", robot="urdf",
      urdf=[('lower="-3.1416" upper="3.1416" effort="15"', 'lower="3" upper="-3" effort="15"')]),
    H("URDF unknown joint type", "solve p.toml", "joint 'elbow' type: expected one of",
      robot="urdf", urdf=[('name="elbow" type="revolute"', 'name="elbow" type="hinge"')]),
    H("URDF parent link missing", "solve p.toml", "<parent link>: no link named 'linkX'",
      robot="urdf", urdf=[('<parent link="link1"/>', '<parent link="linkX"/>')]),
    H("URDF link with two parents", "solve p.toml", "is already the child of joint",
      robot="urdf", urdf=[('<child link="link2"/>', '<child link="link1"/>')]),
    H("URDF link defined twice", "solve p.toml", "link 'base_link': defined twice",
      robot="urdf", urdf=[('<link name="base_link"/>',
                           '<link name="base_link"/><link name="base_link"/>')]),
    H("URDF robot without a name", "solve p.toml", "<robot name>: missing", robot="urdf",
      urdf=[('<robot name="two_link_arm">', "<robot>")]),
    H("URDF no movable joint", "solve p.toml", "no movable joint: expected at least one",
      robot="urdf", files={"arm.urdf": FIXED_ONLY}),
    H("URDF no joint at all", "solve p.toml", "no movable joint", robot="urdf",
      files={"arm.urdf": ONE_LINK_URDF}),
    H("URDF visual geometry not a number", "solve p.toml",
      "link 'base_link' <visual><geometry><box size>: expected a number", robot="urdf",
      urdf=[('<link name="base_link"/>', '<link name="base_link"><visual><geometry>'
             '<box size="1 x 1"/></geometry></visual></link>')]),
    H("URDF dynamics damping not a number", "solve p.toml", "<dynamics damping>: expected",
      robot="urdf", urdf=[('<axis xyz="0 1 0"/>', '<axis xyz="0 1 0"/><dynamics damping="x"/>')]),
    H("URDF material urdfdom refuses (its stderr becomes the error)", "solve p.toml",
      "urdfdom cannot read the file: Material [m] has malformed color", robot="urdf",
      urdf=[('<link name="base_link"/>', '<link name="base_link"><visual><geometry>'
             '<box size="1 1 1"/></geometry><material name="m"><color rgba="a b c d"/>'
             '</material></visual></link>')]),
    H("URDF binary", "solve p.toml", "arm.urdf is not UTF-8 text", robot="urdf",
      files={"arm.urdf": bytes(range(256))}),
    H("URDF Latin-1", "solve p.toml", "arm.urdf is not UTF-8 text (byte", robot="urdf",
      files={"arm.urdf": ARM.replace(
          "<robot name", "<!-- \u00e9 --><robot name").encode("latin-1")}),
    H("URDF UTF-16", "solve p.toml", "arm.urdf is not UTF-8 text", robot="urdf",
      files={"arm.urdf": ARM.encode("utf-16")}),
    H("URDF too large", "solve p.toml", "more than any robot needs", robot="urdf",
      files={"arm.urdf": Sparse(2 * 1024 ** 3)}),
    H("URDF a device", "solve p.toml", "the URDF path /dev/zero is not a regular file",
      robot="urdf", edit=[('path = "arm.urdf"', 'path = "/dev/zero"')]),
    H("URDF entity expansion", "solve p.toml", "<!ENTITY> declarations are not read by urdfdom",
      robot="urdf", urdf=[('<robot name="two_link_arm">', '<!DOCTYPE robot [<!ENTITY m "3.880">'
                           ']><robot name="two_link_arm">'), ('value="3.880"', 'value="&m;"')]),
    H("URDF root not <robot>", "solve p.toml", "the root element is <sdf>", robot="urdf",
      files={"arm.urdf": "<sdf/>"}),
    H("URDF not well-formed", "solve p.toml", "arm.urdf is not valid XML: no element found",
      robot="urdf", urdf=[("</robot>", "")]),
    H("URDF singular at q0", "solve p.toml", "[boundary.q0]: the mass tensor M(q) is not "
      "positive definite at q = [0.0, 0.5]", robot="urdf", files={"arm.urdf": SINGULAR_URDF},
      edit=[("q0 = [0.0, 0.0]", "q0 = [0.0, 0.5]")]),
    H("URDF singular at qT", "solve p.toml", "[boundary.qT]: the mass tensor M(q) is not "
      "positive definite", robot="urdf", files={"arm.urdf": SINGULAR_URDF},
      edit=[("qT = [0.8, 1.0]", "qT = [0.8, 0.5]")]),
    H("URDF gravity absurd", "solve p.toml", "[robot.gravity]: expected a magnitude <= 1000",
      robot="urdf", edit=[('path = "arm.urdf"', 'path = "arm.urdf"\ngravity = [0, 0, -1e300]')]),
    H("URDF locked position absurd", "solve p.toml", "[robot.locked.elbow]: expected a magnitude",
      robot="urdf", edit=[('path = "arm.urdf"', 'path = "arm.urdf"\njoints = ["shoulder"]\n'
                           'locked = { elbow = 1e300 }'), ("[0.0, 0.0]", "[0.0]"),
                          ("[0.8, 1.0]", "[0.8]")]),
    H("URDF path not a string", "solve p.toml", "[robot.path]: expected a string", robot="urdf",
      edit=[('path = "arm.urdf"', "path = 5")]),
]


def _apply(text: str, edits, what: str) -> str:
    for old, new in edits:
        assert old in text, f"{what}: the edit {old!r} does not apply"
        text = text.replace(old, new, 1)
    return text


def _write(path, content) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if content is DIR:
        path.mkdir(exist_ok=True)
    elif isinstance(content, Sparse):
        with open(path, "wb") as fh:
            fh.truncate(content.size)
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")


def prepare(row: H, tmp_path) -> list[str]:
    """Write the row's files into tmp_path; return its argv."""
    base = URDF_PROBLEM if row.robot == "urdf" else GOOD
    files = {"p.toml": _apply(base, row.edit, row.id)}
    if row.robot == "urdf":
        files["arm.urdf"] = _apply(ARM, row.urdf if "arm.urdf" not in row.files else [], row.id)
    files.update(row.files)
    for name, content in files.items():
        if content is not None:
            _write(tmp_path / name, content)
    return [a.replace("{root}", str(ROOT)) for a in shlex.split(row.argv)]


def snapshot(directory) -> dict:
    """Every path below ``directory`` with its size and modification time."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(directory):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.lstat(p)
            out[os.path.relpath(p, directory)] = (st.st_size, st.st_mtime_ns)
    return out


def test_rows_are_distinct_and_enough():
    ids = [r.id for r in ROWS]
    assert len(ids) == len(set(ids))
    assert len(ROWS) >= 60


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_hostile_input(row, tmp_path, monkeypatch, capfd):
    argv = prepare(row, tmp_path)
    before = snapshot(tmp_path)
    monkeypatch.chdir(tmp_path)
    for name, value in row.env.items():
        monkeypatch.setenv(name, value)
    start = time.perf_counter()
    try:
        code = main(argv)
    except Exception as exc:   # noqa: BLE001 - this is what the user would see as a traceback
        pytest.fail(f"a traceback reaches the user: {type(exc).__name__}: {exc}")
    elapsed = time.perf_counter() - start
    out, err = capfd.readouterr()
    assert code == row.code, err
    assert row.fragment in err, err
    assert "Traceback" not in err
    if row.code == 2:
        assert out == "", out
        assert err.count("\n") == 1 and err.startswith("ocp-toolbox"), err   # one line
    assert snapshot(tmp_path) == before, "a file was written on refusal"
    assert elapsed < 5.0, f"refused only after {elapsed:.1f} s"


#: rows also run through the real entry point, in a fresh interpreter
SUBPROCESS = ("binary problem file", "URDF mass not a number",
              "URDF material urdfdom refuses (its stderr becomes the error)",
              "--sample 1e-9 (a 1e9-sample plan)", "OCP_TOOLBOX_MAX_MEMORY not a size",
              "report --check outside the repository")


@pytest.mark.parametrize("row", [r for r in ROWS if r.id in SUBPROCESS],
                         ids=lambda r: r.id)
def test_real_entry_point(row, tmp_path):
    argv = prepare(row, tmp_path)
    before = snapshot(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(ROOT), **row.env}
    proc = subprocess.run([sys.executable, "-m", "ocp_toolbox.cli", *argv], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == row.code, proc.stderr
    assert row.fragment in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout == "" and proc.stderr.count("\n") == 1, proc.stderr
    assert snapshot(tmp_path) == before


def test_unwritable_directory(tmp_path, monkeypatch, capfd):
    """A directory the user cannot write in (simulated: root ignores permission bits)."""
    (tmp_path / "p.toml").write_text(GOOD)
    (tmp_path / "ro").mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False
                        if os.path.basename(os.fspath(p)) == "ro" else real_access(p, mode, **kw))
    monkeypatch.chdir(tmp_path)
    for argv, fragment in ((["solve", "p.toml", "--plot", "ro/fig.png"], "cannot write in ro"),
                           (["solve", "p.toml", "--save", "ro/plan.csv"], "cannot write in ro"),
                           (["bench", "--out", "ro/bench"], "cannot write in ro")):
        assert main(argv) == 2
        err = capfd.readouterr().err
        assert fragment in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml", "ro"]
