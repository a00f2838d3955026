"""The optimality conditions (10): motion equations and covariant control equations.

For a trajectory (q, u) with derivatives, stacked as the *jet*
``z = [q, q̇, q̈, u, u̇, ü]`` (6n values), this module gives the residuals

* (10a), the motion equations (2)::

      f^m_i = M_ij q̈^j + Γ_ikl q̇^k q̇^l + ∇_i V (+ F_v q̇)_i − u_i

* (10b), the covariant control equations (8)::

      f^c_i = d̂²u_i/dt² + R^k_jil q̇^j q̇^l u_k + ∇_i∇_l V u^l,   u^l = M^lk u_k,

  with the second covariant time derivative of eq. (9)::

      d̂²u_i/dt² = ü_i − (∂Γ^k_ij/∂q^l − Γ^m_ji Γ^k_ml) u_k q̇^j q̇^l − Γ^k_ij (u_k q̈^j + 2 u̇_k q̇^j).

The control equations come in two equivalent forms:

``"covariant"``
    The tensor expression above, from :class:`~ocp_toolbox.geometry.Geometry`. It needs Γ and R
    explicitly, whose size grows as n³ and n⁴.
``"euler_lagrange"``
    The Euler–Lagrange equations (7) of γ = ½ u_i M^ij u_j, written with u independent:
    with f(q, q̇, q̈) the left side of (2) and w = M⁻¹u,
    ``ü_i − d/dt[wᵀ ∂f/∂q̇^i] + wᵀ ∂f/∂q^i − ½ wᵀ (∂M/∂q^i) w``. On solutions (u = f) it equals
    the covariant form; it needs no tensors, and it stays valid when the motion equations carry
    non-conservative forces such as viscous friction, for which (10b) was not derived.

``form="auto"`` takes ``"covariant"`` for n ≤ 3 without friction and ``"euler_lagrange"``
otherwise.

Method (Euler–Lagrange form)
    Since f is affine in q̈ with ∂f/∂q̈ = M, the scalar Φ = wᵀ f(q, q̇, q̈ − w/2) (w held fixed)
    has ∂Φ/∂q = wᵀ ∂f/∂q − ½ wᵀ (∂M/∂q) w and ∂Φ/∂q̇ = wᵀ ∂f/∂q̇ =: P, so one reverse sweep
    of Φ gives both; dP/dt is one forward sweep along (q̇, q̈, ẇ), with
    ẇ = M⁻¹(u̇ − Ṁ w). When the model has a recursive inverse dynamics, a method
    ``inverse_dynamics(q, q̇, q̈, gravity=True)`` giving M q̈ + Γ q̇ q̇ + ∇V (without ∇V when
    ``gravity`` is False) that agrees with its ``mass_matrix`` and ``potential`` (URDF robots:
    :meth:`~ocp_toolbox.models.urdf.UrdfModel.inverse_dynamics`, the RNEA), f is that
    recursion (in both forms), M(q) a = f(q, 0, a) without gravity, and the solves with M use
    one symbolic LDLᵀ factorization of M(q) (the CRBA's): nothing differentiates M(q) itself,
    and the residual's graph grows about linearly with n (its Jacobian, 2n reverse sweeps of
    it, about quadratically). For the 6-joint UR5 the point residual has 4 333 CasADi
    instructions and its Jacobian 36 069, against 81 804 and 425 011 in the covariant form
    (``studies/dof_scaling.py`` measures them). The analytic arms keep f from M(q) and V(q)
    by AD and CasADi's solve, so their expressions (and golden PIs) are those of earlier
    versions.

Caching
    :func:`optimality_conditions` keeps one instance per content digest (the model's key, the
    form, and the source of the code that builds the equations) in :mod:`ocp_toolbox.cache`.
    The functions of :data:`OptimalityConditions.HOT` are compiled together
    (:mod:`ocp_toolbox.codegen`), found on disk by the same digest; those of ``EFFORT`` (the
    globalization's and the Jacobi test's) and of ``SHOOTING`` (indirect shooting's right-hand
    sides) in libraries of their own, each when first asked for.
"""
from __future__ import annotations

import inspect
import threading
import time
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from . import codegen
from . import geometry as geometry_module
from .cache import Cache, cache, digest
from .errors import InputError
from .geometry import Geometry
from .models import rigid_body
from .models.base import RobotModel

FORMS = ("auto", "covariant", "euler_lagrange")


def coriolis_term(M: ca.SX, q: ca.SX, dq: ca.SX) -> ca.SX:
    """Γ_ikl q̇^k q̇^l, computed as ∂(M q̇)/∂q q̇ − ½ ∇_q(q̇ᵀ M q̇) (identical to eq. 3)."""
    return ca.jtimes(M @ dq, q, dq) - 0.5 * ca.gradient(ca.dot(dq, M @ dq), q)


def _function(build):
    """A CasADi function of an :class:`OptimalityConditions`, built once on first use, also
    when two threads ask at once (a property over the instance's thread-safe cache)."""
    name = build.__name__

    def get(self):
        return self._functions.get(name, lambda: build(self))

    get.__doc__ = build.__doc__
    return property(get)


def resolve_form(model: RobotModel, form: str = "auto") -> str:
    """The form of (10b) that ``form`` means for ``model`` ("auto": module docstring)."""
    if form not in FORMS:
        raise InputError(f"expected one of {', '.join(FORMS)}, got {form!r}",
                         None, "solver.control_form")
    friction = model.viscous_friction is not None and any(model.viscous_friction)
    if form == "auto":
        form = "covariant" if (model.dof <= 3 and not friction) else "euler_lagrange"
    if form == "covariant" and friction:
        raise InputError("the covariant control equations (10b) assume conservative motion "
                         "equations; with viscous friction use control_form = "
                         "'euler_lagrange'", model.source, "solver.control_form")
    return form


class _MassFactor:
    """Solves with the symbolic mass tensor M(q).

    ``ldl=True``: an LDLᵀ factorization, built once and shared by every solve (M is symmetric
    positive definite, checked by :meth:`RobotModel.check`, so no pivoting is needed; about n³/6
    operations against the several times more of a general symbolic solve). ``ldl=False``:
    CasADi's ``solve`` for every right-hand side, the expressions of the analytic arms, whose
    golden PIs (results/reference_pi.csv) were computed with them."""

    def __init__(self, M: ca.SX, ldl: bool):
        self.M, self.ldl = M, ldl
        if not ldl:
            return
        n = M.shape[0]
        L = [[None] * n for _ in range(n)]
        D = [None] * n
        for j in range(n):
            D[j] = M[j, j] - sum((L[j][k] ** 2 * D[k] for k in range(j)), ca.SX(0))
            for i in range(j + 1, n):
                L[i][j] = (M[i, j] - sum((L[i][k] * L[j][k] * D[k] for k in range(j)),
                                         ca.SX(0))) / D[j]
        self.L, self.D = L, D

    def _forward(self, b) -> list:
        """y with L y = b."""
        y = []
        for i in range(len(self.D)):
            y.append(b[i] - sum((self.L[i][k] * y[k] for k in range(i)), ca.SX(0)))
        return y

    def solve(self, b: ca.SX) -> ca.SX:
        """M⁻¹ b."""
        if not self.ldl:
            return ca.solve(self.M, b)
        y, n = self._forward(b), len(self.D)
        x = [None] * n
        for i in range(n - 1, -1, -1):
            x[i] = y[i] / self.D[i] - sum((self.L[k][i] * x[k] for k in range(i + 1, n)),
                                          ca.SX(0))
        return ca.vertcat(*x)

    def quadratic(self, b: ca.SX) -> ca.SX:
        """bᵀ M⁻¹ b."""
        if not self.ldl:
            return ca.dot(b, ca.solve(self.M, b))
        return sum((y * y / d for y, d in zip(self._forward(b), self.D)), ca.SX(0))


class OptimalityConditions:
    """Residuals of (10) for one robot model, as CasADi functions of the jet z.

    Use :func:`optimality_conditions`, which caches one instance per model and form, so that the
    symbolic build happens once per process.

    Attributes
    ----------
    n : int
        Degrees of freedom.
    form : str
        ``"covariant"`` or ``"euler_lagrange"`` (resolved from ``"auto"``).
    residual : casadi.Function
        z (6n) -> [f^m; f^c] (2n).
    residual_jacobian : casadi.Function
        z -> ([f^m; f^c], ∂[f^m; f^c]/∂z) with the Jacobian 2n x 6n.
    """

    def __init__(self, model: RobotModel, form: str = "auto"):
        form = resolve_form(model, form)
        self.model = model
        self.form = form
        self.n = n = model.dof
        #: the model has a recursive inverse dynamics (URDF robots: the RNEA)
        self.recursive = callable(getattr(model, "inverse_dynamics", None))
        self.geometry = Geometry(model)
        g = self.geometry
        self.z = ca.SX.sym("z", 6 * n)
        q = g.q
        # the jet's q is the geometry's own symbol, so its expressions need no substitution
        self.q_sym = q
        self.dq, self.ddq, self.u, self.du, self.ddu = (
            ca.SX.sym(name, n) for name in ("dq", "ddq", "u", "du", "ddu"))
        self.jet = ca.vertcat(q, self.dq, self.ddq, self.u, self.du, self.ddu)
        f_motion = self._motion_lhs(q, self.dq, self.ddq) - self.u
        if form == "covariant":
            self.f_motion, self.f_control = f_motion, self._covariant_control()
        else:
            # the Euler-Lagrange graph repeats subexpressions (the kinematics in every sweep):
            # merged once here, the residual and its Jacobian shrink by 10-15 %
            r = ca.cse(ca.vertcat(f_motion, self._euler_lagrange_control()))
            self.f_motion, self.f_control = r[:n], r[n:]
        self._functions = Cache(f"functions of {type(model).__name__} {form}", maxsize=None)
        self._maps = Cache(f"maps of {type(model).__name__} {form}", maxsize=64)
        self._layouts: dict = {}
        self._jit_lock = threading.Lock()
        self._jit: dict = {group: {"thread": None, "result": None, "seconds": None, "key": None}
                           for group in self.LIBRARIES}

    # -- expressions --------------------------------------------------------------------------
    def _motion_lhs(self, q, dq, ddq) -> ca.SX:
        """Left side of (2): M q̈ + Γ_ikl q̇^k q̇^l + ∇V (+ F_v q̇).

        From the model's recursive inverse dynamics when it has one (URDF robots: the RNEA),
        else from M(q) and V(q) by AD (:func:`coriolis_term`)."""
        if self.recursive:
            lhs = self.model.inverse_dynamics(q, dq, ddq)
        else:
            g = self.geometry
            lhs = g.M @ ddq + coriolis_term(g.M, q, dq) + g.grad_V
        if self.model.viscous_friction is not None:
            lhs = lhs + ca.DM(np.asarray(self.model.viscous_friction)) * dq
        return lhs

    def _mass_times(self, q, a) -> ca.SX:
        """M(q) a (the RNEA without velocity and gravity, when the model has it)."""
        if self.recursive:
            return self.model.inverse_dynamics(q, ca.SX.zeros(self.n), a, gravity=False)
        return self.geometry.M @ a

    @cached_property
    def _factor(self) -> "_MassFactor":
        return _MassFactor(self.geometry.M, ldl=self.recursive)

    def _covariant_control(self) -> ca.SX:
        g, n = self.geometry, self.n
        dq, ddq, u, du, ddu = self.dq, self.ddq, self.u, self.du, self.ddu
        g2 = g.christoffel_second
        dg2 = g.christoffel_second_derivative
        riem = g.riemann
        hv = g.covariant_hessian_V
        u_up = g.M_inv @ u
        out = []
        for i in range(n):
            acc = ddu[i]
            for j in range(n):
                for l in range(n):
                    for k in range(n):
                        coef = dg2[k, i, j, l] - sum(g2[m, j, i] * g2[k, m, l] for m in range(n))
                        acc -= coef * u[k] * dq[j] * dq[l]
                        acc += riem[k, j, i, l] * dq[j] * dq[l] * u[k]
            for j in range(n):
                for k in range(n):
                    acc -= g2[k, i, j] * (u[k] * ddq[j] + 2 * du[k] * dq[j])
            for l in range(n):
                acc += hv[i, l] * u_up[l]
            out.append(acc)
        return ca.vertcat(*out)

    def _euler_lagrange_control(self) -> ca.SX:
        """ü − d/dt P + G with w = M⁻¹u held as a symbol while differentiating:

        Φ(q, q̇, a) = wᵀ f(q, q̇, a), f the left side of (2), is affine in a with ∂f/∂a = M, so
        one reverse sweep of Φ at a = q̈ − w/2 gives both G = (∂f/∂q)ᵀw − ½ wᵀ(∂M/∂q)w and
        P = (∂f/∂q̇)ᵀw; then dP/dt = ∂P/∂q q̇ + ∂P/∂q̇ q̈ + ∂P/∂w ẇ with
        ẇ = M⁻¹(u̇ − Ṁ w), Ṁ w = ∂(M w)/∂q q̇. With the RNEA as f this differentiates a graph
        linear in n and never M(q)'s derivatives."""
        n = self.n
        q, dq, ddq, u, du, ddu = self.q_sym, self.dq, self.ddq, self.u, self.du, self.ddu
        w_s, dw_s = ca.SX.sym("w", n), ca.SX.sym("dw", n)
        phi = ca.dot(w_s, self._motion_lhs(q, dq, ddq - 0.5 * w_s))
        grad = ca.gradient(phi, ca.vertcat(q, dq))
        G, P = grad[:n], grad[n:]
        dP = ca.jtimes(P, ca.vertcat(q, dq, w_s), ca.vertcat(dq, ddq, dw_s))
        w = self._factor.solve(u)
        dw = self._factor.solve(du - ca.jtimes(self._mass_times(q, w_s), q, dq))
        dw = ca.substitute(dw, w_s, w)
        return ca.substitute([ddu - dP + G], [w_s, dw_s], [w, dw])[0]

    # -- functions ----------------------------------------------------------------------------
    @_function
    def residual(self) -> ca.Function:
        return ca.Function("residual", [self.jet], [ca.vertcat(self.f_motion, self.f_control)],
                           ["z"], ["r"])

    @_function
    def residual_jacobian(self) -> ca.Function:
        r = ca.vertcat(self.f_motion, self.f_control)
        return ca.Function("residual_jacobian", [self.jet], [r, ca.jacobian(r, self.jet)],
                           ["z"], ["r", "J"])

    @_function
    def motion_residual(self) -> ca.Function:
        return ca.Function("motion_residual", [self.jet], [self.f_motion], ["z"], ["r"])

    @_function
    def motion_jacobian(self) -> ca.Function:
        return ca.Function("motion_jacobian", [self.jet],
                           [self.f_motion, ca.jacobian(self.f_motion, self.jet)], ["z"], ["r", "J"])

    @_function
    def control_residual(self) -> ca.Function:
        return ca.Function("control_residual", [self.jet], [self.f_control], ["z"], ["r"])

    @_function
    def inverse_dynamics(self) -> ca.Function:
        """(q, q̇, q̈) -> u from (2)."""
        q, dq, ddq = self.q_sym, self.dq, self.ddq
        return ca.Function("inverse_dynamics", [q, dq, ddq], [self._motion_lhs(q, dq, ddq)],
                           ["q", "dq", "ddq"], ["u"])

    @_function
    def forward_dynamics(self) -> ca.Function:
        """(q, q̇, u) -> q̈ = M⁻¹ (u − Γ q̇ q̇ − ∇V − F_v q̇)."""
        q, dq, u = self.q_sym, self.dq, self.u
        rhs = u - self._motion_lhs(q, dq, ca.SX.zeros(self.n))
        return ca.Function("forward_dynamics", [q, dq, u], [self._factor.solve(rhs)],
                           ["q", "dq", "u"], ["ddq"])

    @_function
    def cost_integrand(self) -> ca.Function:
        """(q, u) -> γ = ½ u_i M^ij(q) u_j, the invariant cost of eq. (6)."""
        q, u = self.q_sym, self.u
        return ca.Function("cost_integrand", [q, u], [0.5 * self._factor.quadratic(u)],
                           ["q", "u"], ["gamma"])

    @_function
    def measures(self) -> ca.Function:
        """z -> [|fᵐ|², |fᶜ|², γ, |u|²] at one point: the integrands of the metrics (18), (19),
        (6) and the RMS torque, in one function so that the metrics are one mapped call."""
        n = self.n
        u = self.jet[3 * n:4 * n]
        return ca.Function("measures", [self.jet], [ca.vertcat(
            ca.sumsqr(self.f_motion), ca.sumsqr(self.f_control),
            0.5 * self._factor.quadratic(u), ca.sumsqr(u))], ["z"], ["m"])

    @_function
    def gravity(self) -> ca.Function:
        """q -> ∇V(q) = g(q), the gravity torques."""
        return ca.Function("gravity", [self.q_sym], [self.geometry.grad_V], ["q"], ["g"])

    @_function
    def mass_matrix(self) -> ca.Function:
        return ca.Function("mass_matrix", [self.q_sym], [self.geometry.M], ["q"], ["M"])

    # -- the effort J[q] = ∫ ½ f(q)ᵀM⁻¹f(q) dt of a path (ocp_toolbox.effort) ------------------
    def _effort_parts(self):
        q, dq, ddq = self.q_sym, self.dq, self.ddq
        z = ca.vertcat(q, dq, ddq)
        f = self._motion_lhs(q, dq, ddq)
        # fᵀM⁻¹f as the cost integrand forms it: the analytic arms' expressions as before, the
        # LDLᵀ factor for URDF robots, whose Hessian is then smaller than through a general
        # symbolic solve, and quicker to compile
        return z, 0.5 * self._factor.quadratic(f)

    @_function
    def effort(self) -> ca.Function:
        """z = (q, q̇, q̈) -> L = ½ f(z)ᵀ M(q)⁻¹ f(z), u = f(z) the left side of (2)."""
        z, L = self._effort_parts()
        return ca.Function("effort", [z], [L], ["z"], ["L"])

    def _hessian_blocks(self, H: ca.SX) -> ca.SX:
        """The 9n² entries of a 3n x 3n matrix over z = (q, q̇, q̈) as one column ordered
        (i, j, ν, μ): H[(ν, i), (μ, j)] with ν, μ the derivative orders and i, j the joints.
        That order puts the 3 x 3 (ν, μ) block of every joint pair last, so that the effort's
        Hessian assembly (:mod:`ocp_toolbox.effort`) is one matrix product per Gauss point."""
        n = self.n
        dense = ca.vec(ca.densify(H))                   # column-major: (ν n + i) + 3n (μ n + j)
        return dense[[(nu * n + i) + 3 * n * (mu * n + j) for i in range(n) for j in range(n)
                      for nu in range(3) for mu in range(3)]]

    @_function
    def effort_derivatives(self) -> ca.Function:
        """z -> (L, ∇L, ∇²L), the Hessian's entries in the order of :meth:`_hessian_blocks`."""
        z, L = self._effort_parts()
        H, g = ca.hessian(L, z)
        return ca.Function("effort_derivatives", [z], [L, g, self._hessian_blocks(H)], ["z"],
                           ["L", "g", "H"])

    @_function
    def effort_legendre(self) -> ca.Function:
        """z -> the Legendre part ∂²L/∂q̈² = M(q), placed in the (q̈, q̈) block of a 3n x 3n
        matrix (the metric of the second-variation test, ocp_toolbox.minimality), its entries
        in the order of :meth:`_hessian_blocks`."""
        n = self.n
        block = ca.SX.zeros(3 * n, 3 * n)
        block[2 * n:, 2 * n:] = self.geometry.M
        return ca.Function("effort_legendre", [ca.vertcat(self.q_sym, self.dq, self.ddq)],
                           [self._hessian_blocks(block)], ["z"], ["G"])

    # -- the first-order form of (10) that indirect shooting integrates ------------------------
    @cached_property
    def shooting_system(self) -> tuple[ca.SX, ca.SX]:
        """(x, f(x)): the state x = (q, q̇, u, u̇) and dx/dt, with q̈ from (10a) (the forward
        dynamics) and ü = −f^c(q, q̇, q̈, u, u̇, ü = 0) from (10b), whose ü coefficient must be
        the identity (checked symbolically: an AssertionError otherwise)."""
        n = self.n
        q, dq, u, du = (ca.SX.sym(s, n) for s in ("q", "dq", "u", "du"))
        x = ca.vertcat(q, dq, u, du)
        ddq = self.forward_dynamics(q, dq, u)
        ddu_sym = ca.SX.sym("ddu", n)
        fc = self.control_residual(ca.vertcat(q, dq, ddq, u, du, ddu_sym))
        J = ca.jacobian(fc, ddu_sym)
        if ca.depends_on(J, ca.vertcat(x, ddu_sym)) or \
                not np.allclose(np.asarray(ca.DM(ca.evalf(J))), np.eye(n)):
            raise AssertionError("control equations are not of the form ü + g(...)")
        ddu = -ca.substitute(fc, ddu_sym, ca.SX.zeros(n))
        return x, ca.vertcat(dq, ddq, du, ddu)

    @_function
    def shooting_rhs(self) -> ca.Function:
        """(x, c) -> c f(x), the right-hand side of (10) in the state x = (q, q̇, u, u̇) (see
        :attr:`shooting_system`), scaled by c: on a normalized segment τ ∈ [0, 1] of T/K
        seconds, dx/dτ = (T/K) f(x)."""
        x, rhs = self.shooting_system
        c = ca.SX.sym("c")
        return ca.Function("shooting_rhs", [x, c], [c * rhs], ["x", "c"], ["dx"])

    @_function
    def shooting_sensitivity(self) -> ca.Function:
        """(x, vec S, c) stacked, c -> (c f(x), vec(∂(c f)/∂x S)): the right-hand side with its
        variational equations S' = (∂(c f)/∂x) S (the Jacobian by AD), integrated together
        for the shooting sensitivities."""
        x, rhs = self.shooting_system
        c = ca.SX.sym("c")
        nx = x.numel()
        S = ca.SX.sym("S", nx, nx)
        ode = c * rhs
        return ca.Function("shooting_sensitivity", [ca.vertcat(x, ca.vec(S)), c],
                           [ca.vertcat(ode, ca.vec(ca.mtimes(ca.jacobian(ode, x), S)))],
                           ["xs", "c"], ["dxs"])

    #: the functions evaluated on hot paths, compiled together into one library
    HOT = ("residual_jacobian", "residual", "motion_jacobian", "motion_residual",
           "cost_integrand", "measures")
    #: the effort's point functions, compiled in a library of their own (they are needed only
    #: by the globalization and the minimality test, and they would swell HOT's)
    EFFORT = ("effort", "effort_derivatives", "effort_legendre")
    #: the right-hand sides of indirect shooting, in a library of their own (needed by that
    #: backend alone; the variational equations make the second several times the size of
    #: the first)
    SHOOTING = ("shooting_rhs", "shooting_sensitivity")
    #: the point functions of HOT and EFFORT are also compiled mapped over this many points
    #: (:func:`ocp_toolbox.codegen.blocked_map`): a map over P points then calls the library
    #: P / BLOCK times instead of P times, with the same values to the bit (``python
    #: studies/blocked_maps.py``: two_link's residual Jacobian at 6400 points 2.5 -> 1.9 ms,
    #: the effort at 5000 points 0.59 -> 0.26 ms)
    BLOCK = 16
    #: the compiled libraries, and whether each is also compiled in blocks (the shooting
    #: right-hand sides are called one state at a time, inside the RK4 steps)
    LIBRARIES = {"HOT": True, "EFFORT": True, "SHOOTING": False}

    # -- compiled code --------------------------------------------------------------------------
    @cached_property
    def key(self) -> str:
        """A content digest of these equations: the model's key, the form and the source of
        the code that builds them (names the compiled bundle, see :mod:`ocp_toolbox.codegen`)."""
        return _key(self.model, self.form)

    def hot(self, name: str) -> ca.Function:
        """Function ``name`` as fast as it is available *now*, without waiting.

        The first call looks the compiled :data:`HOT` functions up (in the process, then on
        disk: no code generation) and, when they are not there, starts compiling them in a
        background thread (see :mod:`ocp_toolbox.codegen`); until that finishes, and whenever
        compilation is not possible, the interpreted function is returned. Results are
        identical either way. A bad ``OCP_TOOLBOX_JIT*`` variable raises an InputError here."""
        compiled = self._compiled_bundle(wait=False, group=self._group(name))
        return compiled.get(name) or getattr(self, name)

    def compiled(self, name: str) -> ca.Function:
        """Function ``name`` compiled (waiting for the compiler), or interpreted if impossible."""
        return self._compiled_bundle(wait=True, group=self._group(name)).get(name) or \
            getattr(self, name)

    def compile_seconds(self) -> float | None:
        """Wall time the compiled code of :data:`HOT` took to become available: compiling it,
        or finding it compiled (None while pending or never asked for)."""
        return self._jit["HOT"]["seconds"]

    def jit_status(self, name: str) -> str:
        """How function ``name`` of :data:`HOT`, :data:`EFFORT` or :data:`SHOOTING` of *these*
        equations is provided now: compiled, compiled and cached, interpreted (with the reason)
        or pending."""
        return codegen.status(self._jit[self._group(name)]["key"] or "", name)

    def _group(self, name: str) -> str:
        """The library of function ``name`` (HOT for a name of none)."""
        return next((g for g in self.LIBRARIES if name in getattr(self, g)), "HOT")

    def _compiles(self, name: str) -> bool:
        return any(name in getattr(self, g) for g in self.LIBRARIES)

    def _compiled_bundle(self, wait: bool, group: str = "HOT") -> dict:
        state = self._jit[group]
        with self._jit_lock:
            if state["result"] is None and state["thread"] is None:
                t0 = time.perf_counter()
                names = getattr(self, group)
                key = self.key if group == "HOT" else f"{self.key}-{group.lower()}"
                bundle = codegen.Bundle([getattr(self, f) for f in names], key,
                                        block=self.BLOCK if self.LIBRARIES[group] else None)
                state["key"] = bundle.key
                found = bundle.load()
                if found is not None:
                    state["result"], state["seconds"] = found, time.perf_counter() - t0
                else:
                    def work():
                        result = bundle.build()
                        state["seconds"] = time.perf_counter() - t0
                        state["result"] = result

                    state["thread"] = threading.Thread(target=work, name="ocp-jit", daemon=True)
                    state["thread"].start()
            thread = state["thread"]
        if wait and state["result"] is None and thread is not None:
            thread.join()
        return state["result"] or {}

    def mapped(self, name: str, size: int, jit: bool = True) -> ca.Function:
        """Function ``name`` mapped over ``size`` points, cached, for vectorized evaluation.

        A function of a compiled library is mapped from its compiled version once that is
        ready (see :meth:`hot`), in blocks of :data:`BLOCK` points where its library has them;
        the map is rebuilt once when it becomes available. ``jit = False`` maps the
        interpreted function (a backend's ``jit = "off"``). Thread-safe."""
        fun = self.hot(name) if jit and self._compiles(name) else getattr(self, name)
        compiled = fun is not getattr(self, name)

        def build():
            if not compiled:
                return fun.map(size)
            bundle = self._compiled_bundle(wait=False, group=self._group(name))
            return codegen.blocked_map(fun, bundle.get(codegen.block_name(name, self.BLOCK)),
                                       self.BLOCK, size)
        return self._maps.get((name, size, compiled), build)

    def _buffer_layout(self, fun: ca.Function, shapes: list) -> bool:
        """Whether ``fun`` takes arrays of ``shapes`` and gives dense (rows, points) outputs,
        so that it can be evaluated through a buffer; remembered per Function (the test costs
        more than a small evaluation)."""
        hit = self._layouts.get(id(fun))
        if hit is not None and hit[0] is fun and hit[1] == shapes:
            return hit[2]
        size = shapes[0][1] if shapes else 0
        ok = (len(shapes) == fun.n_in()
              and all(s == fun.size_in(i) for i, s in enumerate(shapes))
              and all(fun.sparsity_in(i).is_dense() for i in range(fun.n_in()))
              and all(fun.sparsity_out(i).is_dense() and fun.size2_out(i) == size
                      for i in range(fun.n_out())))
        if len(self._layouts) > 256:
            self._layouts.clear()
        self._layouts[id(fun)] = (fun, shapes, ok)      # keeps fun alive: its id stays its own
        return ok

    def map_eval(self, name: str, *args):
        """Function ``name`` at every column of ``args`` (arrays (rows, P)), as arrays (rows, P).

        One :meth:`mapped` call, written through a fresh evaluation buffer into numpy arrays:
        the same numbers as calling the mapped Function, without CasADi's conversion of the
        inputs and outputs to DM (six times faster at the 10³ points of the metrics), and
        thread-safe. Returns one array, or a tuple for several outputs."""
        ins = [np.asarray(a, dtype=float) for a in args]
        if not ins or any(a.ndim != 2 for a in ins) or len({a.shape[1] for a in ins}) != 1:
            raise ValueError(f"{name}: expected 2-D inputs (rows, points) with one number of "
                             f"points, got shapes {[a.shape for a in ins]}")
        size = ins[0].shape[1]
        fun = self.mapped(name, size)
        if not self._buffer_layout(fun, [a.shape for a in ins]):
            out = fun(*ins)         # CasADi's own checks and messages, sparse outputs
            out = [np.asarray(o) for o in (out if isinstance(out, (tuple, list)) else [out])]
            return out[0] if len(out) == 1 else tuple(out)
        # column-major (rows, P) is the memory of a C-ordered (P, rows) array
        cols = [np.ascontiguousarray(a.T) for a in ins]
        outs = [np.empty((size, fun.size1_out(i))) for i in range(fun.n_out())]
        buf, evaluate = fun.buffer()
        for i, c in enumerate(cols):
            buf.set_arg(i, memoryview(c))
        for i, o in enumerate(outs):
            buf.set_res(i, memoryview(o))
        evaluate()
        outs = [o.T for o in outs]
        return outs[0] if len(outs) == 1 else tuple(outs)


#: the equations built in this process, by :func:`_key` (model key, form, source digest)
_CACHE = cache("optimality_conditions", maxsize=32)
#: files whose source builds the expressions of every model (the model's own are added)
_SOURCES = (__file__, geometry_module.__file__, rigid_body.__file__)


#: digests of source files, by their paths (read once per process: the code in use)
_SOURCE_DIGESTS = cache("equations.source digests", maxsize=None)


def source_digest(paths: tuple[str, ...]) -> str:
    """A digest of the files at ``paths`` (read once per process: the code in use)."""
    return _SOURCE_DIGESTS.get(paths, lambda: digest(
        *[Path(p).read_bytes() if p and Path(p).is_file() else p for p in paths]))


def class_sources(klass: type) -> tuple[str, ...]:
    """The source files of ``klass`` and of its bases (built-in classes have none)."""
    files = []
    for k in klass.__mro__:
        try:
            path = inspect.getsourcefile(k)
        except TypeError:            # a built-in class
            continue
        if path:
            files.append(path)
    return tuple(files)


def _key(model: RobotModel, form: str) -> str:
    """Content digest of the equations of ``model`` in ``form``: the model's key and the
    source files of the code that builds them (this module, the geometry, the rigid-body
    algorithms and every class of the model)."""
    files = _SOURCES + class_sources(type(model))
    try:
        model_key = digest(model.key)
    except TypeError:                # a key of other objects: its text
        model_key = repr(model.key)
    return digest("optimality conditions", model_key, form, source_digest(files))


_BY_MODEL = cache("optimality conditions by model key", maxsize=64)


def optimality_conditions(model: RobotModel, form: str = "auto") -> OptimalityConditions:
    """The (cached) optimality conditions of ``model``: built once per model key and form
    (``"auto"`` is resolved first, so it shares the instance of the form it means). The content
    digest that names them (the model's key and the source of this code, see :func:`_key`) is
    computed once per model key and form in a process: the source does not change while it
    runs."""
    try:
        fast = (type(model), model.key, form)
        hash(fast)
    except TypeError:                # an unhashable key: the content digest every time
        fast = None

    def find():
        resolved = resolve_form(model, form)
        return _CACHE.get(_key(model, resolved), lambda: OptimalityConditions(model, resolved))
    return find() if fast is None else _BY_MODEL.get(fast, find)
