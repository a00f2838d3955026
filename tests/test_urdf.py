"""Robots from URDF files (ocp_toolbox.models.urdf) against Pinocchio and the analytic arm.

* The symbolic M(q), ∇V(q), the motion equations (2) (our RNEA), their derivatives, the forward
  dynamics and the cost integrand agree with Pinocchio's numerical ``crba``,
  ``computeGeneralizedGravity``, ``rnea``, ``computeRNEADerivatives`` and ``aba`` to rounding:
  the tolerance 1e-12 (relative to the largest entry) is far above the measured 1e-17 .. 9e-15.
* The Euler-Lagrange form of (10b), built on the RNEA, equals the Euler-Lagrange equations of
  the invariant cost derived independently from the CRBA's M(q) (measured 5e-14, bound 1e-10).
* ``studies/robots/two_link_arm.urdf`` is the paper's two-link arm: the same equations, hence the
  same discrete solution and PI as two_link.toml to solver tolerance (1e-8 asked; measured
  < 1e-12).
* The n-DOF problems converge on every backend, and the backends agree to their discretization
  accuracy.
* Bad URDF input is one line naming file and key, exit status 2.
"""
import pickle
import shutil
import textwrap

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.backends import BACKENDS
from ocp_toolbox.cli import main
from ocp_toolbox.config import problem_from_dict
from ocp_toolbox.equations import OptimalityConditions, optimality_conditions
from ocp_toolbox.errors import ConfigError
from ocp_toolbox.models.analytic import TwoLink
from ocp_toolbox.models.urdf import UrdfModel, package_file

pin = pytest.importorskip("pinocchio")

from conftest import PROBLEMS  # noqa: E402

ROBOTS = PROBLEMS.parent / "robots"
ERD = "example-robot-data"
UR5 = "ur_description/urdf/ur5_robot.urdf"
DOUBLE = "double_pendulum_description/urdf/double_pendulum.urdf"
DOUBLE_CONT = "double_pendulum_description/urdf/double_pendulum_continuous.urdf"
#: backends compared on the same problems: the HFE pair, plus direct collocation when registered
BACKEND_NAMES = ["chfe", "qhfe"] + (["collocation"] if "collocation" in BACKENDS else [])

# A URDF exercising every supported joint kind: revolute about an unaligned axis and about -z,
# prismatic along y and along an unaligned axis, continuous (nq = 2 in Pinocchio) and a revolute
# joint with a rotated origin; full inertia tensors with rotated <origin rpy>.
MIXED = """<robot name="mixed">
  <link name="base"/>
  {links}
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0.1 0 0.2" rpy="0.3 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0.3 0" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j3" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="0 0 0.25" rpy="0 0.2 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="j4" type="prismatic"><parent link="c"/><child link="d"/>
    <axis xyz="1 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="j5" type="continuous"><parent link="d"/><child link="e"/>
    <origin xyz="0.2 0 0" rpy="0 0 0.5"/><axis xyz="1 1 1"/></joint>
  <joint name="j6" type="revolute"><parent link="b"/><child link="f"/>
    <origin xyz="0.3 0.1 -0.2" rpy="0.4 -0.2 1.0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
</robot>
"""
LINK = """<link name="{name}"><inertial><origin xyz="{c}" rpy="{rpy}"/><mass value="{m}"/>
    <inertia ixx="{i[0]}" iyy="{i[1]}" izz="{i[2]}" ixy="{i[3]}" ixz="{i[4]}" iyz="{i[5]}"/>
  </inertial></link>"""


def mixed_urdf(tmp_path, name="mixed.urdf"):
    links = []
    rng = np.random.default_rng(5)
    for k, nm in enumerate("abcdef"):
        c = " ".join(f"{x:.3f}" for x in rng.uniform(-0.2, 0.2, 3))
        rpy = " ".join(f"{x:.3f}" for x in rng.uniform(-1, 1, 3))
        inertia = (0.05 + 0.01 * k, 0.06, 0.07, 0.004, -0.003, 0.002)
        links.append(LINK.format(name=nm, c=c, rpy=rpy, m=1.0 + 0.3 * k, i=inertia))
    path = tmp_path / name
    path.write_text(MIXED.format(links="\n  ".join(links)))
    return path


def erd(path):
    return str(package_file(ERD, path))


MODELS = {
    "two_link_urdf": lambda tmp: UrdfModel(str(ROBOTS / "two_link_arm.urdf")),
    "double_pendulum": lambda tmp: UrdfModel(erd(DOUBLE)),
    "double_pendulum_continuous": lambda tmp: UrdfModel(erd(DOUBLE_CONT)),
    "ur5": lambda tmp: UrdfModel(erd(UR5)),
    # reduced and permuted: q = (elbow, pan, lift), wrist locked (wrist_3 at its default 0)
    "ur5_reduced": lambda tmp: UrdfModel(
        erd(UR5), joints=("elbow_joint", "shoulder_pan_joint", "shoulder_lift_joint"),
        locked={"wrist_1_joint": 0.3, "wrist_2_joint": -1.2}),
    "mixed": lambda tmp: UrdfModel(str(mixed_urdf(tmp)), gravity=(1.0, -2.0, -9.0)),
}


def _sym(m):
    """crba fills the upper triangle only."""
    return np.triu(m) + np.triu(m, 1).T


@pytest.mark.parametrize("name", list(MODELS))
def test_dynamics_agree_with_pinocchio(name, tmp_path):
    """M = crba, ∇V = computeGeneralizedGravity, (2) = rnea (our RNEA), ∂(2)/∂(q, q̇, q̈) =
    computeRNEADerivatives, the forward dynamics = aba and γ = ½ uᵀ M⁻¹ u at random states, to
    1e-12 relative to the largest entry (measured: 1e-17 .. 9e-15, rounding)."""
    model = MODELS[name](tmp_path)
    model.check()
    oc = optimality_conditions(model)
    pm = model.pin_model
    data = pm.createData()
    rng = np.random.default_rng(0)
    n = model.dof
    err = dict.fromkeys(("crba", "gravity", "rnea", "d/dq", "d/dv", "d/da", "aba", "cost"), 0.0)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, n)
        v, a, u = rng.normal(size=(3, n)) * 2
        qp, vp, ap = model.pin_configuration(q), model.pin_velocity(v), model.pin_velocity(a)
        m_pin = model.from_pin_matrix(_sym(pin.crba(pm, data, qp)))
        g_pin = model.from_pin_vector(pin.computeGeneralizedGravity(pm, data, qp))
        tau = model.from_pin_vector(pin.rnea(pm, data, qp, vp, ap))
        dq_pin, dv_pin, da_pin = (model.from_pin_matrix(d) for d in
                                  pin.computeRNEADerivatives(pm, data, qp, vp, ap))
        acc = model.from_pin_vector(pin.aba(pm, data, qp, vp, model.pin_velocity(u)))
        z = np.r_[q, v, a, u, np.zeros(2 * n)]
        jac = np.array(oc.motion_jacobian(z)[1])
        cost = 0.5 * u @ np.linalg.solve(m_pin, u)
        for key, ours, ref in (
                ("crba", np.array(oc.mass_matrix(q)), m_pin),
                ("gravity", np.array(oc.gravity(q)).ravel(), g_pin),
                ("rnea", np.array(oc.inverse_dynamics(q, v, a)).ravel(), tau),
                ("d/dq", jac[:, :n], dq_pin), ("d/dv", jac[:, n:2 * n], dv_pin),
                ("d/da", jac[:, 2 * n:3 * n], _sym(da_pin)),
                ("aba", np.array(oc.forward_dynamics(q, v, u)).ravel(), acc),
                ("cost", float(oc.cost_integrand(q, u)), cost)):
            err[key] = max(err[key], np.abs(ours - ref).max() / max(1.0, np.abs(ref).max()))
    assert max(err.values()) < 1e-12, err


@pytest.mark.parametrize("name", ["ur5_reduced", "mixed", "ur5"])
def test_euler_lagrange_form_is_the_euler_lagrange_equation_of_the_cost(name, tmp_path):
    """The Euler-Lagrange form of (10b), built on the RNEA, against an independent route: the
    Euler-Lagrange equations (7) of γ = ½ f M⁻¹ f by AD on a 4-jet of q, with f = M q̈ +
    ∂(M q̇)/∂q q̇ − ½ ∇(q̇ᵀ M q̇) + ∇V from the CRBA's M(q) and V(q) (no RNEA). Agreement to
    1e-10 relative to the largest term (measured: up to 5e-14; the 4-jet route differentiates
    M(q) four times, so its rounding is the larger)."""
    from test_geometry import euler_lagrange_of_cost
    model = MODELS[name](tmp_path)
    n = model.dof
    route = euler_lagrange_of_cost(model)
    oc = OptimalityConditions(model, "euler_lagrange")
    assert oc.recursive
    rng = np.random.default_rng(7)
    for _ in range(3):
        jet = list(rng.normal(size=(5, n)))
        el_v, u, du_v, ddu = (np.array(x).ravel() for x in route(*jet))
        r = np.array(oc.residual(np.concatenate(jet[:3] + [u, du_v, ddu]))).ravel()
        scale = max(1.0, np.abs(el_v).max(), np.abs(ddu).max())
        assert np.abs(r[:n]).max() < 1e-12 * max(1.0, np.abs(u).max())
        assert np.abs(r[n:] - el_v).max() < 1e-10 * scale


@pytest.mark.parametrize("name", ["ur5_reduced", "mixed"])
def test_forward_kinematics_agree_with_pinocchio(name, tmp_path):
    import casadi as ca
    model = MODELS[name](tmp_path)
    q = ca.SX.sym("q", model.dof)
    poses = model.joint_poses(q)
    fun = ca.Function("fk", [q], [ca.vertcat(*[ca.vertcat(ca.vec(R), o) for R, o in poses])])
    pm = model.pin_model
    data = pm.createData()
    for qs in np.random.default_rng(1).uniform(-2, 2, (5, model.dof)):
        pin.forwardKinematics(pm, data, model.pin_configuration(qs))
        ref = np.concatenate([np.r_[np.asarray(data.oMi[i].rotation).ravel(order="F"),
                                    data.oMi[i].translation] for i in range(1, pm.njoints)])
        assert np.abs(np.array(fun(qs)).ravel() - ref).max() < 1e-12


def test_two_link_urdf_has_the_base_parameters():
    """The URDF's M(q) and ∇V(q) are the analytic arm's (the derivation in its comment)."""
    urdf = optimality_conditions(UrdfModel(str(ROBOTS / "two_link_arm.urdf")))
    ref = optimality_conditions(TwoLink())
    for q in np.random.default_rng(2).uniform(-np.pi, np.pi, (20, 2)):
        assert np.abs(np.array(urdf.mass_matrix(q)) - np.array(ref.mass_matrix(q))).max() < 1e-12
        assert np.abs(np.array(urdf.gravity(q)) - np.array(ref.gravity(q))).max() < 1e-12


@pytest.fixture(scope="module")
def two_link_pair():
    return (ot.load_problem(PROBLEMS / "two_link.toml"),
            ot.load_problem(PROBLEMS / "two_link_urdf.toml"))


@pytest.mark.parametrize("backend", BACKEND_NAMES)
@pytest.mark.parametrize("T", [1.0, 5.0])
def test_two_link_urdf_same_pi(two_link_pair, backend, T):
    """Same equations -> same discrete solution: PIs within 1e-8 (measured < 1e-12). At T = 5
    both reach the minimum PI = 5.6953 (the reference value to its 4 digits) from the backend's
    default start, so no continuation is needed."""
    analytic, urdf = (p.with_horizon(T) for p in two_link_pair)
    a = ot.solve(analytic, backend=backend)
    b = ot.solve(urdf, backend=backend)
    assert a.converged and b.converged, (a.message, b.message)
    assert abs(a.pi - b.pi) < 1e-8
    if T == 5.0:
        assert abs(b.pi - 5.6953) < 2e-4


@pytest.mark.parametrize("name", ["two_link_urdf", "ur5_arm3"])
def test_euler_lagrange_form_agrees_with_covariant(name):
    """The two forms of (10b) coincide where the motion equations hold (u = f(q, q̇, q̈)), for
    any u̇, ü; CHFE collocates (10a) exactly at its Gauss points, so both forms give the same
    discrete solution: PIs agree to Newton's tolerance, far below the discretization error."""
    p = ot.load_problem(PROBLEMS / f"{name}.toml")
    cov = OptimalityConditions(p.model, "covariant")
    el = OptimalityConditions(p.model, "euler_lagrange")
    n = p.n
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, dq, ddq, du, ddu = rng.normal(size=(5, n))
        u = np.array(cov.inverse_dynamics(q, dq, ddq)).ravel()
        z = np.r_[q, dq, ddq, u, du, ddu]
        rc, re = np.array(cov.residual(z)).ravel(), np.array(el.residual(z)).ravel()
        assert np.abs(rc - re).max() < 1e-9 * max(1.0, np.abs(rc).max())
    sols = [ot.solve(p, backend="chfe", control_form=form)
            for form in ("covariant", "euler_lagrange")]
    assert all(s.converged for s in sols), [s.message for s in sols]
    assert sols[0].info["control_form"] == "covariant"
    assert sols[1].info["control_form"] == "euler_lagrange"
    assert abs(sols[0].pi / sols[1].pi - 1) < 1e-10


def _solve_all(problem, nodes):
    sols = {}
    for backend in BACKEND_NAMES:
        sols[backend] = ot.solve(problem, backend=backend, nodes=nodes[backend])
        assert sols[backend].converged, (backend, sols[backend].message)
    return sols


def test_ur5_backends_agree():
    """ur5.toml (6 joints, Euler-Lagrange form): every backend converges from the problem file's
    start to the same extremal. Measured PI 77.22345 (QHFE, collocation); CHFE's h^4 error is
    1.5e-6 relative at N = 80, QHFE's and collocation's are below 1e-8, so 1e-5 is a safe bound."""
    p = ot.load_problem(PROBLEMS / "ur5.toml")
    assert p.n == 6
    sols = _solve_all(p, {"chfe": 80, "qhfe": 40, "collocation": 40})
    pis = {k: s.pi for k, s in sols.items()}
    ref = pis["qhfe"]
    assert all(abs(v / ref - 1) < 1e-5 for v in pis.values()), pis
    assert sols["chfe"].info["control_form"] == "euler_lagrange"
    # the values ur5.toml's comment quotes: gravity torques at the ends, the elbow reaching the
    # stretched arm (q3 ~ 0) along the optimum, and Newton failing from the linearized start
    oc = optimality_conditions(p.model)
    g0 = np.array(oc.gravity(p.boundary.q0)).ravel()
    gT = np.array(oc.gravity(p.boundary.qT)).ravel()
    assert np.allclose(np.abs(g0[1:3]), [26.55, 12.49], atol=0.01)
    assert np.allclose(np.abs(gT[1:3]), [8.66, 1.27], atol=0.01)
    q = sols["qhfe"].q_traj(np.linspace(0, p.T, 401), 0)
    assert -0.6 - 1e-9 <= q[2].min() and abs(q[2].max()) < 0.05
    import casadi as ca
    qs = ca.SX.sym("q", 6)
    wrist = ca.Function("wrist", [qs], [p.model.joint_poses(qs)[4][1]])   # wrist_2's origin
    assert min(np.hypot(*np.array(wrist(qk)).ravel()[:2]) for qk in q.T) > 0.1
    assert not ot.solve(p, backend="chfe", nodes=60, start="linearized",
                        globalization="none").converged


def test_double_pendulum_backends_agree():
    """double_pendulum.toml: measured PI 0.87332208; CHFE's error at N = 60 is 6e-9 relative."""
    p = ot.load_problem(PROBLEMS / "double_pendulum.toml")
    sols = _solve_all(p, {"chfe": 60, "qhfe": 30, "collocation": 40})
    pis = {k: s.pi for k, s in sols.items()}
    assert all(abs(v / pis["qhfe"] - 1) < 1e-7 for v in pis.values()), pis
    # as the problem file says, the default start (linearized about the upright q = 0) fails
    assert not ot.solve(p, backend="chfe", nodes=60, start="linearized",
                        globalization="none").converged
    # the small-oscillation frequencies about the hanging pose quoted in the problem file
    from ocp_toolbox.geometry import Geometry
    geo = Geometry(p.model)
    m, hess = geo.mass_matrix_fn(p.boundary.q0), geo.covariant_hessian_V_fn(p.boundary.q0)
    omega = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(m, hess)).real))
    assert np.allclose(omega, [6.9, 19.9], atol=0.05)


@pytest.mark.slow
def test_ur5_home_pose_extremals():
    """From UR's home pose the +0.5 rad move has several extremals (see ur5.toml): the paper's
    iteration (globalization = "none") from the straight line finds one with PI ~ 444.71, a
    saddle with two conjugate points (Morse index 2); collocation, a minimizer, finds PI ~
    120.85; the default globalization rejects the saddle, descends, and ends on that minimum,
    certified; CHFE and QHFE started from the collocation solution converge to it too."""
    if "collocation" not in BACKENDS:
        pytest.skip("needs the collocation backend")
    p = ot.load_problem(PROBLEMS / "ur5.toml")
    home = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    p = p.with_boundary(q0=home, qT=home + 0.5)
    straight = ot.solve(p, backend="chfe", nodes=60, globalization="none")
    coll = ot.solve(p, backend="collocation", nodes=60)
    assert straight.converged and coll.converged
    assert abs(straight.pi - 444.71) < 0.05 and abs(coll.pi - 120.85) < 0.05
    assert straight.minimality == "not-a-minimum" and "Morse index 2" in \
        straight.minimality_detail
    auto = ot.solve(p, backend="chfe", nodes=60)
    assert auto.converged and auto.minimality == "local-minimum"
    assert "Jacobi test: not-a-minimum" in auto.message         # the straight start's extremal
    assert abs(auto.pi / coll.pi - 1) < 1e-5
    for backend in ("chfe", "qhfe"):
        s = ot.solve(p, backend=backend, nodes=60, start=coll)
        assert s.converged, s.message
        assert abs(s.pi / coll.pi - 1) < 1e-5


# -- identity: the cache key ---------------------------------------------------------------------
def test_key_identifies_structure_and_parameters(tmp_path):
    src = ROBOTS / "two_link_arm.urdf"
    copy = tmp_path / "copy.urdf"
    shutil.copy(src, copy)
    a, b = UrdfModel(str(src)), UrdfModel(str(copy))
    assert a.key == b.key and hash(a.key) == hash(b.key)
    assert optimality_conditions(a) is optimality_conditions(b)
    edited = tmp_path / "edited.urdf"
    edited.write_text(src.read_text().replace('<mass value="3.880"/>', '<mass value="3.9"/>'))
    assert UrdfModel(str(edited)).key != a.key
    assert UrdfModel(str(src), gravity=(0, 0, -9.8)).key != a.key
    assert UrdfModel(str(src), viscous_friction=(0.1, 0.1)).key != a.key
    ur5 = UrdfModel(erd(UR5), joints=("shoulder_pan_joint", "shoulder_lift_joint"))
    assert UrdfModel(erd(UR5), joints=("shoulder_pan_joint", "shoulder_lift_joint"),
                     locked={"elbow_joint": 0.1}).key != ur5.key
    assert UrdfModel(erd(UR5), joints=("shoulder_lift_joint", "shoulder_pan_joint")).key != ur5.key
    # models travel to worker processes
    clone = pickle.loads(pickle.dumps(a))
    assert clone.key == a.key and clone.dof == 2


def test_unsupported_joint_can_be_locked(tmp_path):
    """A planar joint is refused when actuated, accepted when locked at its neutral pose."""
    path = mixed_urdf(tmp_path)
    text = path.read_text().replace('name="j6" type="revolute"', 'name="j6" type="planar"')
    path.write_text(text)
    with pytest.raises(ConfigError, match="j6.*planar"):
        UrdfModel(str(path))
    model = UrdfModel(str(path), joints=("j1", "j2", "j3", "j4", "j5"))
    assert model.dof == 5
    model.check()


# -- bad input -----------------------------------------------------------------------------------
PROBLEM = textwrap.dedent("""
    [robot]
    model = "urdf"
    {robot}
    [boundary]
    T = 1.0
    q0 = [0.0, 0.0]
    v0 = [0.0, 0.0]
    qT = [0.8, 1.0]
    vT = [0.0, 0.0]
    [solver]
    nodes = 10
""")

ARM = (ROBOTS / "two_link_arm.urdf").as_posix()


def _variant(tmp_path, kind):
    """URDF files with one defect each."""
    text = (ROBOTS / "two_link_arm.urdf").read_text()
    if kind == "floating":
        text = text.replace('name="elbow" type="revolute"', 'name="elbow" type="floating"')
    elif kind == "planar":
        text = text.replace('name="elbow" type="revolute"', 'name="elbow" type="planar"')
    elif kind == "no_inertial":
        start = text.index('<link name="link2">')
        end = text.index("</link>", start) + len("</link>")
        text = text[:start] + '<link name="link2"/>' + text[end:]
    elif kind == "bad_xml":
        text = text.replace("</robot>", "")
    path = tmp_path / f"{kind}.urdf"
    path.write_text(text)
    return path.as_posix()


BAD = {
    # kind: (lines of [robot], key expected in the message, words expected)
    "missing file": ('path = "nowhere.urdf"', "[robot.path]", "URDF file not found"),
    "missing path": ("", "[robot.path]", "missing key"),
    "missing package file": (f'package = "{ERD}"\npath = "ur_description/urdf/nope.urdf"',
                             "[robot.path]", "not found"),
    "unknown package": ('package = "robots-r-us"\npath = "x.urdf"', "[robot.package]",
                        "unknown package"),
    "unknown joint": (f'path = "{ARM}"\njoints = ["shoulder", "wrist"]', "[robot.joints]",
                      "unknown joint 'wrist'"),
    "joint listed twice": (f'path = "{ARM}"\njoints = ["shoulder", "shoulder"]',
                           "[robot.joints]", "twice"),
    "locked unknown": (f'path = "{ARM}"\njoints = ["shoulder"]\nlocked = {{ hand = 0.1 }}',
                       "[robot.locked.hand]", "unknown joint 'hand'"),
    "locked actuated": (f'path = "{ARM}"\nlocked = {{ elbow = 0.1 }}', "[robot.locked.elbow]",
                        "cannot be locked"),
    "gravity length": (f'path = "{ARM}"\ngravity = [0, -9.81]', "[robot.gravity]", "length 3"),
    "friction length": (f'path = "{ARM}"\nviscous_friction = [0.1]',
                        "[robot.viscous_friction]", "expected 2"),
    "unknown key": (f'path = "{ARM}"\nmass = 3', "[robot.mass]", "unknown key"),
    "floating joint": ("floating", "[robot.path]", "'elbow'"),
    "planar joint": ("planar", "[robot.path]", "planar"),
    "no inertial": ("no_inertial", "[robot.path]", "moves no mass"),
    "invalid XML": ("bad_xml", "[robot.path]", "not valid XML"),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_urdf_input(kind, tmp_path, capsys):
    robot, key, words = BAD[kind]
    if robot in ("floating", "planar", "no_inertial", "bad_xml"):
        robot = f'path = "{_variant(tmp_path, robot)}"'
    path = tmp_path / "p.toml"
    path.write_text(PROBLEM.format(robot=robot))
    code = main(["solve", str(path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert str(path) in err and key in err and words in err, err
    if kind in ("floating joint", "planar joint"):
        assert "floating" in err or "planar" in err
        assert "unsupported type" in err and ".urdf" in err
    if kind == "no inertial":
        assert "link2" in err and "<inertial>" in err


def test_relative_path_is_relative_to_the_problem_file(tmp_path):
    sub = tmp_path / "robots"
    sub.mkdir()
    shutil.copy(ROBOTS / "two_link_arm.urdf", sub / "arm.urdf")
    data = {"robot": {"model": "urdf", "path": "robots/arm.urdf"},
            "boundary": {"T": 1.0, "q0": [0, 0], "v0": [0, 0], "qT": [0.8, 1.0], "vT": [0, 0]}}
    p = problem_from_dict(data, source=str(tmp_path / "p.toml"), base_dir=tmp_path)
    assert p.model.joint_names == ("shoulder", "elbow")
    assert p.model.path == str((sub / "arm.urdf").resolve())


# -- the URDF check (models/urdf_check.py); the hostile inputs are rows of test_hostile.py ----
def test_check_agrees_with_urdfdom_on_published_robots():
    """Every URDF of example-robot-data passes the XML check and is then read by urdfdom with no
    error, except the three that are refused on purpose: ur3.urdf has no robot name (urdfdom
    refuses it too) and two have no movable joint (nothing to control)."""
    from ocp_toolbox.models.urdf_check import check_urdf, urdfdom_errors
    root = package_file(ERD, UR5).parents[2]
    refused = {}
    files = sorted(root.rglob("*.urdf"))
    assert len(files) > 50
    for f in files:
        try:
            check_urdf(f)
        except ConfigError as exc:
            refused[f.name] = str(exc)
            continue
        with urdfdom_errors(f):
            pin.buildModelFromUrdf(str(f))
    assert sorted(refused) == ["iris_simple.urdf", "quadrotor_base.urdf", "ur3.urdf"], refused
    assert "<robot name>: missing" in refused["ur3.urdf"]
    assert "no movable joint" in refused["iris_simple.urdf"]


def test_valid_urdf_prints_nothing(capfd):
    UrdfModel(str(ROBOTS / "two_link_arm.urdf")).check()
    assert capfd.readouterr().err == ""


def test_urdfdom_errors_become_one_config_error(capfd):
    """urdfdom's "Error:" lines (written on file descriptor 2, below Python) raise; other
    output written there in the block is passed on."""
    import os
    from ocp_toolbox.models.urdf_check import urdfdom_errors
    with pytest.raises(ConfigError, match=r"x.urdf: urdfdom cannot read the file: bad mass; "
                                          r"Could not parse"):
        with urdfdom_errors("x.urdf", "p.toml"):
            os.write(2, b"Error:   bad mass\n         at line 380 in /project/urdfdom/link.cpp\n"
                        b"Error:   Could not parse inertial element for Link [a]\n")
    assert capfd.readouterr().err == ""
    with urdfdom_errors("x.urdf"):
        os.write(2, b"some other message\n")
    assert capfd.readouterr().err == "some other message\n"


@pytest.mark.parametrize("edit, fragment", [
    (('value="3.880"', 'value="-3.880"'), "link 'link2' <inertial><mass value>: negative mass"),
    (('izz="0.05"', 'izz="nan"'), "link 'link1' <inertial><inertia izz>: expected a number"),
    (('value="23.902"', 'value="abc"'), "link 'link1' <inertial><mass value>: expected a number"),
])
def test_python_api_refuses_a_broken_urdf(edit, fragment, tmp_path):
    """Before the check, these built another robot (mass 'abc' dropped link1's inertia: PI 16.91
    instead of 32.00) or called a negative mass 'zero mass'."""
    path = tmp_path / "arm.urdf"
    path.write_text((ROBOTS / "two_link_arm.urdf").read_text().replace(*edit))
    with pytest.raises(ConfigError, match="robot.path") as info:
        UrdfModel(str(path))
    assert fragment in str(info.value) and str(path) in str(info.value)


def test_directory_and_no_movable_joint(tmp_path):
    with pytest.raises(ConfigError, match="is a directory, expected a URDF file"):
        UrdfModel(str(tmp_path))
    path = tmp_path / "fixed.urdf"
    path.write_text((ROBOTS / "two_link_arm.urdf").read_text().replace('type="revolute"',
                                                                       'type="fixed"'))
    with pytest.raises(ConfigError, match="no movable joint: .* got only fixed joints"):
        UrdfModel(str(path))
