"""Initial guesses shared by the backends, and the one check of a ``start`` argument.

* :func:`check_start` — what every backend accepts as ``start``: ``None`` (the backend's
  default), one of its named starts, or a :class:`~ocp_toolbox.solution.Solution` of the same
  robot (any backend, any T: it is time-rescaled). Anything else is an
  :class:`~ocp_toolbox.errors.InputError` naming the problem's source and the key ``start``.
* :func:`boundary_cubic` — the cubic q_c(t) through q(0), q̇(0), q(T), q̇(T): one cubic Hermite
  element of eq. (12) on [0, T], with its derivatives up to the third.
* :func:`straight_line` — q0 to qT at constant speed (q0 + v0 t for an initial-value problem).
* :func:`inverse_dynamics_jet` — (q, q̇, q̈, q⃛) ↦ (u, u̇): u from the motion equations (2) and
  its exact time derivative by AD, for the starts that need a torque along a guessed path.
"""
from __future__ import annotations

import numpy as np

from .. import hermite
from ..cache import cache
from ..errors import InputError
from ..problem import Problem
from ..solution import Solution

_JETS = cache("inverse-dynamics jets", maxsize=32)


def check_start(start, problem: Problem, names: tuple[str, ...], default: str) -> str | Solution:
    """The start to use: a Solution of the same robot, or a name from ``names``.

    ``None`` means ``default``. Raises an InputError otherwise: a wrong type, an unknown name, or
    a solution with another number of joints (or other joint names)."""
    if start is None:
        return default
    if isinstance(start, Solution):
        n = problem.n
        if start.problem.n != n:
            raise InputError(f"the start solution has {start.problem.n} joints, the problem "
                             f"has {n}", problem.source, "start")
        mine, theirs = problem.model.joint_names, start.problem.model.joint_names
        if tuple(mine) != tuple(theirs):
            raise InputError(f"the start solution's joints {list(theirs)} are not the "
                             f"problem's {list(mine)}", problem.source, "start")
        if not np.all(np.isfinite(np.asarray(start.nodal.get("q", 0.0), dtype=float))):
            raise InputError("the start solution contains non-finite values", problem.source,
                             "start")
        return start
    if isinstance(start, str):
        if start not in names:
            raise InputError(f"expected a Solution or one of {', '.join(map(repr, names))}, got "
                             f"{start!r}", problem.source, "start")
        return start
    raise InputError(f"expected a Solution or one of {', '.join(map(repr, names))}, got "
                     f"{type(start).__name__} {start!r}", problem.source, "start")


def boundary_cubic(problem: Problem, t) -> np.ndarray:
    """(q, q̇, q̈, q⃛) of the cubic meeting q0, v0, qT, vT, shape (4, n, len t)."""
    b, T = problem.boundary, problem.T
    t = np.asarray(t, dtype=float)
    B = hermite.time_basis(3, t / T, T, max_deriv=3)                # (point, ν, side, field)
    nodal = np.array([[b.q0, b.v0], [b.qT, b.vT]])                 # (side, field, n)
    return np.einsum("pvsk,ski->vip", B, nodal)


def straight_line(problem: Problem, t) -> np.ndarray:
    """(q, q̇, q̈, q⃛) of the straight line q0 → qT at constant speed (q0 + v0 t without qT),
    shape (4, n, len t)."""
    b, T = problem.boundary, problem.T
    t = np.asarray(t, dtype=float)
    out = np.zeros((4, problem.n, t.size))
    if problem.is_ivp:
        out[0] = b.q0[:, None] + np.outer(b.v0, t)
        out[1] = b.v0[:, None]
    else:
        out[0] = b.q0[:, None] + np.outer(b.qT - b.q0, t / T)
        out[1] = ((b.qT - b.q0) / T)[:, None]
    return out


def inverse_dynamics_jet(oc):
    """The CasADi function (q, q̇, q̈, q⃛) -> (u, u̇) of ``oc``'s model (cached per model)."""
    import casadi as ca

    def build():
        n = oc.n
        q, dq, ddq, dddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "dddq"))
        u = oc.inverse_dynamics(q, dq, ddq)
        du = ca.jtimes(u, ca.vertcat(q, dq, ddq), ca.vertcat(dq, ddq, dddq))
        return ca.Function("inverse_dynamics_jet", [q, dq, ddq, dddq], [u, du])
    return _JETS.get((oc.model.key, oc.form), build)


def torque_along(oc, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u and u̇ (each (n, len t)) from the inverse dynamics along ``path`` = (q, q̇, q̈, q⃛)."""
    q, dq, ddq, dddq = path
    u, du = inverse_dynamics_jet(oc).map(q.shape[1])(q, dq, ddq, dddq)
    return np.asarray(u, dtype=float), np.asarray(du, dtype=float)


def inverse_dynamics_jet2(oc):
    """(q, q̇, q̈, q⃛, q⁗) -> (u, u̇, ü) of ``oc``'s model: the torque along a path and its first
    two time derivatives, by AD (cached per model)."""
    import casadi as ca

    def build():
        n = oc.n
        q, dq, ddq, d3q, d4q = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "d3q", "d4q"))
        u = oc.inverse_dynamics(q, dq, ddq)
        x, dx, ddx = ca.vertcat(q, dq, ddq), ca.vertcat(dq, ddq, d3q), ca.vertcat(ddq, d3q, d4q)
        du = ca.jtimes(u, x, dx)
        ddu = ca.jtimes(du, x, dx) + ca.jtimes(du, dx, ddx)
        return ca.Function("inverse_dynamics_jet2", [q, dq, ddq, d3q, d4q], [u, du, ddu])
    return _JETS.get((oc.model.key, oc.form, "jet2"), build)


class TorqueOfPath:
    """The trajectory u(t) = f(q(t)) of a path (a callable ``(t, nu)`` like the backends'): u,
    u̇ and ü of the inverse dynamics (2) along a Hermite path with derivatives up to the
    fourth (a quintic :class:`~ocp_toolbox.hermite.HermiteInterpolant`)."""

    def __init__(self, oc, path):
        self.oc, self.path = oc, path

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        return self.derivatives(t, (nu,))[0]

    def derivatives(self, t, nus=(0, 1, 2)) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        jets = self.path.derivatives(t, (0, 1, 2, 3, 4))
        u = inverse_dynamics_jet2(self.oc).map(t.size)(*jets)
        u = [np.asarray(a, dtype=float) for a in u]
        return np.stack([u[nu] for nu in nus])


def path_start(problem: Problem, path, label: str) -> Solution:
    """A start Solution from a path q(t) alone (a quintic Hermite interpolant): u from the inverse
    dynamics along it. It carries no PI; it only seeds an iteration (``label`` says where the path
    came from)."""
    from ..equations import optimality_conditions
    oc = optimality_conditions(problem.model)
    return Solution(backend=label, problem=problem, status=5, message=f"start path: {label}",
                    niter=0, nodes=path.t_nodes.size - 1, t=path.t_nodes, q_traj=path,
                    u_traj=TorqueOfPath(oc, path), nodal={"q": path.nodal[0]},
                    metrics={"pi": None, "f_m": None, "f_c": None, "boundary_error": 0.0,
                             "rms_torque": None})
