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
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from .errors import InputError
from .geometry import Geometry
from .models.base import RobotModel

FORMS = ("auto", "covariant", "euler_lagrange")


def coriolis_term(M: ca.SX, q: ca.SX, dq: ca.SX) -> ca.SX:
    """Γ_ikl q̇^k q̇^l, computed as ∂(M q̇)/∂q q̇ − ½ ∇_q(q̇ᵀ M q̇) (identical to eq. 3)."""
    return ca.jtimes(M @ dq, q, dq) - 0.5 * ca.gradient(ca.dot(dq, M @ dq), q)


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
        self.model = model
        self.form = form
        self.n = n = model.dof
        self.geometry = Geometry(model)
        g = self.geometry
        self.z = ca.SX.sym("z", 6 * n)
        q = g.q
        # the jet's q is the geometry's own symbol, so its expressions need no substitution
        self.q_sym = q
        self.dq, self.ddq, self.u, self.du, self.ddu = (
            ca.SX.sym(name, n) for name in ("dq", "ddq", "u", "du", "ddu"))
        self.jet = ca.vertcat(q, self.dq, self.ddq, self.u, self.du, self.ddu)
        self.f_motion = self._motion_lhs(q, self.dq, self.ddq) - self.u
        if form == "covariant":
            self.f_control = self._covariant_control()
        else:
            self.f_control = self._euler_lagrange_control()

    # -- expressions --------------------------------------------------------------------------
    def _motion_lhs(self, q, dq, ddq) -> ca.SX:
        """Left side of (2): M q̈ + Γ_ikl q̇^k q̇^l + ∇V (+ F_v q̇)."""
        g = self.geometry
        lhs = g.M @ ddq + coriolis_term(g.M, q, dq) + g.grad_V
        if self.model.viscous_friction is not None:
            lhs = lhs + ca.DM(np.asarray(self.model.viscous_friction)) * dq
        return lhs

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
        g = self.geometry
        q, dq, ddq, u, du, ddu = self.q_sym, self.dq, self.ddq, self.u, self.du, self.ddu
        w_sym = ca.SX.sym("w", self.n)
        f = self._motion_lhs(q, dq, ddq)
        lagr = ca.dot(w_sym, f)
        w = ca.solve(g.M, u)
        # P_i = wᵀ ∂f/∂q̇^i with w held fixed, then w = M⁻¹u; P depends on (q, q̇, u) only
        p = ca.substitute(ca.gradient(lagr, dq), w_sym, w)
        dp_dt = ca.jtimes(p, q, dq) + ca.jtimes(p, dq, ddq) + ca.jtimes(p, u, du)
        dq_part = ca.substitute(ca.gradient(lagr, q), w_sym, w)
        dm_part = ca.vertcat(*[ca.dot(w, dmk @ w) for dmk in g.dM])
        return ddu - dp_dt + dq_part - 0.5 * dm_part

    # -- functions ----------------------------------------------------------------------------
    @cached_property
    def residual(self) -> ca.Function:
        return ca.Function("residual", [self.jet], [ca.vertcat(self.f_motion, self.f_control)],
                           ["z"], ["r"])

    @cached_property
    def residual_jacobian(self) -> ca.Function:
        r = ca.vertcat(self.f_motion, self.f_control)
        return ca.Function("residual_jacobian", [self.jet], [r, ca.jacobian(r, self.jet)],
                           ["z"], ["r", "J"])

    @cached_property
    def motion_residual(self) -> ca.Function:
        return ca.Function("motion_residual", [self.jet], [self.f_motion], ["z"], ["r"])

    @cached_property
    def motion_jacobian(self) -> ca.Function:
        return ca.Function("motion_jacobian", [self.jet],
                           [self.f_motion, ca.jacobian(self.f_motion, self.jet)], ["z"], ["r", "J"])

    @cached_property
    def control_residual(self) -> ca.Function:
        return ca.Function("control_residual", [self.jet], [self.f_control], ["z"], ["r"])

    @cached_property
    def inverse_dynamics(self) -> ca.Function:
        """(q, q̇, q̈) -> u from (2)."""
        q, dq, ddq = self.q_sym, self.dq, self.ddq
        return ca.Function("inverse_dynamics", [q, dq, ddq], [self._motion_lhs(q, dq, ddq)],
                           ["q", "dq", "ddq"], ["u"])

    @cached_property
    def forward_dynamics(self) -> ca.Function:
        """(q, q̇, u) -> q̈ = M⁻¹ (u − Γ q̇ q̇ − ∇V − F_v q̇)."""
        q, dq, u = self.q_sym, self.dq, self.u
        zero = ca.SX.zeros(self.n)
        rhs = u - self._motion_lhs(q, dq, zero)
        return ca.Function("forward_dynamics", [q, dq, u], [ca.solve(self.geometry.M, rhs)],
                           ["q", "dq", "u"], ["ddq"])

    @cached_property
    def cost_integrand(self) -> ca.Function:
        """(q, u) -> γ = ½ u_i M^ij(q) u_j, the invariant cost of eq. (6)."""
        q, u = self.q_sym, self.u
        return ca.Function("cost_integrand", [q, u], [0.5 * ca.dot(u, ca.solve(self.geometry.M, u))],
                           ["q", "u"], ["gamma"])

    @cached_property
    def gravity(self) -> ca.Function:
        """q -> ∇V(q) = g(q), the gravity torques."""
        return ca.Function("gravity", [self.q_sym], [self.geometry.grad_V], ["q"], ["g"])

    @cached_property
    def mass_matrix(self) -> ca.Function:
        return ca.Function("mass_matrix", [self.q_sym], [self.geometry.M], ["q"], ["M"])

    #: the functions evaluated on hot paths, compiled together into one library
    HOT = ("residual_jacobian", "residual", "motion_jacobian", "motion_residual",
           "cost_integrand")

    def hot(self, name: str) -> ca.Function:
        """Function ``name`` as fast as it is available *now*, without waiting.

        The first call starts compiling all :data:`HOT` functions to C in a background thread
        (see :mod:`ocp_toolbox.codegen`); until that finishes, and whenever compilation is not
        possible, the interpreted function is returned. Results are identical either way."""
        compiled = self._compiled_bundle(wait=False)
        return compiled.get(name) or getattr(self, name)

    def compiled(self, name: str) -> ca.Function:
        """Function ``name`` compiled (waiting for the compiler), or interpreted if impossible."""
        return self._compiled_bundle(wait=True).get(name) or getattr(self, name)

    def compile_seconds(self) -> float | None:
        """Wall time the background compilation took (None while pending or never started)."""
        return self.__dict__.get("_jit", {}).get("seconds")

    def _compiled_bundle(self, wait: bool) -> dict:
        import threading
        from .codegen import compiled_bundle
        state = self.__dict__.setdefault("_jit", {"lock": threading.Lock(), "thread": None,
                                                  "result": None})
        with state["lock"]:
            if state["result"] is None and state["thread"] is None:
                funs = [getattr(self, hot) for hot in self.HOT]

                def work():
                    import time
                    t0 = time.perf_counter()
                    state["result"] = compiled_bundle(funs)
                    state["seconds"] = time.perf_counter() - t0

                state["thread"] = threading.Thread(target=work, name="ocp-jit", daemon=True)
                state["thread"].start()
            thread = state["thread"]
        if wait and state["result"] is None and thread is not None:
            thread.join()
        return state["result"] or {}

    def mapped(self, name: str, size: int) -> ca.Function:
        """Function ``name`` mapped over ``size`` points, cached, for vectorized evaluation.

        A :data:`HOT` function is mapped from its compiled version once that is ready (see
        :meth:`hot`); the map is rebuilt once when it becomes available."""
        fun = self.hot(name) if name in self.HOT else getattr(self, name)
        cache = self.__dict__.setdefault("_maps", {})
        key = (name, size)
        if key not in cache or cache[key][0] is not fun:
            if len(cache) > 64:
                cache.clear()
            cache[key] = (fun, fun.map(size))
        return cache[key][1]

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
        if (len(ins) != fun.n_in()
                or any(a.shape != fun.size_in(i) for i, a in enumerate(ins))
                or not all(fun.sparsity_in(i).is_dense() for i in range(fun.n_in()))
                or not all(fun.sparsity_out(i).is_dense() and fun.size2_out(i) == size
                           for i in range(fun.n_out()))):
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


_CACHE: dict[tuple, OptimalityConditions] = {}


def optimality_conditions(model: RobotModel, form: str = "auto") -> OptimalityConditions:
    """The (cached) optimality conditions of ``model``: built once per model key and form."""
    key = (model.key, form)
    if key not in _CACHE:
        _CACHE[key] = OptimalityConditions(model, form)
    return _CACHE[key]
