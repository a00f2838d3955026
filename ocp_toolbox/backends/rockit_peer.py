"""Peer: rockit's MultipleShooting and DirectCollocation on the same minimum-effort problem.

A comparison backend (``peer = True``, ``requires = "peers"``): the problem is handed to
rockit (the KU Leuven "Rapid Optimal Control Kit", PyPI ``rockit-meco``), written the way its
documentation writes an optimal control problem, with the same model expressions as every
backend. Without the extra it is still listed; solving with it raises an InputError that names
``ocp-toolbox[peers]``.

Problem
    minimize J = ∫₀ᵀ ½ u_i M^ij(q) u_j dt (eq. 6) subject to q' = q̇, q̇' = q̈(q, q̇, u) from
    :attr:`~ocp_toolbox.equations.OptimalityConditions.forward_dynamics` (with viscous friction
    when the model has it), the boundary values and optionally |u_i| ≤ torque_max_i. The
    integrand is :attr:`~ocp_toolbox.equations.OptimalityConditions.cost_integrand` in
    ``ocp.integral`` (integrated by the method's own integrator or collocation quadrature). T,
    the boundary values and the torque bounds are ``ocp.parameter`` s set before each solve,
    so a sweep in T reuses one transcription.

Choices (what a competent rockit user would do; PI errors measured on two_link, T = 1 s,
against ``results/references.csv``; ``tests/test_peers.py`` checks the orders)
    ``method = "collocation"`` (default): ``DirectCollocation(N, M, degree, scheme)``; or
    ``"multiple-shooting"``: ``MultipleShooting(N, M, intg)``.
    ``control_order = 1`` (default): the torque is piecewise linear and continuous, rockit's
    ``ocp.control(order=1)`` written out (u is a state, u̇ the piecewise-constant control). The
    optimal torque of this problem is smooth and the PI converges as the square of the
    control's approximation error: rockit's default piecewise-constant control
    (``control_order = 0``) gives O(h²) (PI error 1.6e-2, 3.9e-3, 9.8e-4 at N = 10, 20, 40 with
    either method), order 1 O(h⁴) (collocation 3.4e-5, 2.0e-6, 1.2e-7; multiple shooting with
    RK4 1.0e-3, 6.1e-5, 3.7e-6). Order 2 (u, u̇ states, ü the control) reaches O(h⁶) with
    collocation, but IPOPT stalls on it at some meshes (N = 20–30 and 50–80: dual infeasibility
    stuck near 1e-8, maximum iterations), so it is offered, not the default.
    ``scheme = "legendre"``, ``degree = 3``: the points of the project's ``collocation``
    backend (rockit's default, Radau of degree 4, gives the same PI error per interval here,
    with a larger NLP).
    ``integrator = "rk"``: rockit's own RK4 in expressions, so IPOPT gets exact derivatives by
    AD (a CasADi integrator such as CVODES gives sensitivities to its tolerance only).
    ``substeps = 1``: one RK4 step or one collocation polynomial per interval.
    Solver: IPOPT with ``expand = True`` (the NLP graph expanded to SX, as rockit's examples
    do for speed), the exact Hessian, ``tol = 1e-10`` and the acceptable-level rule of the
    project's IPOPT backends (:mod:`ocp_toolbox.backends._ipopt`), so that the comparison
    differs in the transcription only. The solve is ``ocp.to_function`` (rockit's documented
    way to solve a problem repeatedly, ``examples/repeated_solve.py``), built once per
    transcription and IPOPT setting, with T, the boundary values, the torque bounds and the
    start as inputs: ``ocp.set_initial`` + ``ocp.solve()`` spends seconds per solve in rockit's
    Python sampling of the guess. Its collocation states start at the node values (rockit's
    own choice in ``to_function``).

``nodes``
    Control intervals N (default 40), each with ``substeps`` integrator steps or collocation
    polynomials; the accuracy follows N (see above).

Accuracy
    The PI error is of order 2(k + 1) in N for ``control_order`` k, at most the method's own
    (:meth:`Rockit.order_of_pi`), so the toolbox's estimate (Richardson against the solve at 2N,
    ``Solution.pi_error_estimate``) and ``pi_tol`` apply as to the project's backends
    (:mod:`ocp_toolbox.backends.accuracy`); without ``nodes`` or ``pi_tol`` a solve is at
    pi_tol = 1e-6, as theirs are. Each level of a pi_tol solve is a new transcription (rockit
    builds its NLP for a fixed N). The first level is the default (4, 4 per second). Measured
    with pi_tol = 1e-6 (``results/peer_accuracy/table.md``, ``python studies/peer_accuracy.py``:
    one_link, two_link and ur5_arm3 at T = 1 … 10 s, double_pendulum at T = 1 … 5 s, against
    ``results/references.csv`` or QHFE at pi_tol = 1e-8): achieved errors 3.1e-8 … 5.3e-7 with
    estimates of 1.07–3.07 times them; on two_link at T = 8, 9 and 10 s IPOPT from the cubic
    start ends on another local minimum (PI 1.86–4.24 times the lowest) at first levels of 4, 5,
    8 and 10 intervals per second alike, a basin of rockit's transcription, not of the levels.

Trajectories
    q, q̇ at the integrator grid from ``sol.sample(..., grid="integrator")``, joined by quintic
    Hermite pieces through (q, q̇, q̈) with q̈ from the forward dynamics at each piece's ends (one-
    sided where the torque jumps); u is the exact piecewise polynomial of the control chain
    (constant, linear or quadratic), so ü (and u̇ for order 0) vanish inside the pieces and
    ‖fᶜ‖ is not meaningful for this backend. ``info["nlp_cost"]`` is rockit's own value of J.

Minimality
    rockit's NLP is not open to the KKT inertia test of the project's direct backends, so
    ``Solution.minimality`` is the Jacobi test of the path
    (:func:`ocp_toolbox.minimality.certify_path`: the second variation on a quintic Hermite
    space of 40 elements per second through the trajectories, computed on first access), the
    test of the unconstrained problem: where a torque bound is active along the path it is
    ``"unknown"``. IPOPT stops at any stationary point of its NLP: from the straight start, the
    one-link arm held horizontal for T = 2.9 s is one, a saddle of Morse index 1
    (``tests/test_peers.py``).

Options
    {options}

Status codes: those of the direct backends, from IPOPT's return_status (0 converged, 1 maximum
iterations, 2 singular KKT system, 3 diverged, 4 infeasible, 5 other failures;
``info["return_status"]``).

References
    rockit, the Rapid Optimal Control Kit of KU Leuven's MECO group (PyPI ``rockit-meco``,
    https://gitlab.kuleuven.be/meco-software/rockit; the examples cited ship in the package).
    J. A. E. Andersson et al., "CasADi," Math. Prog. Comp. 11, 2019.
"""
from __future__ import annotations

import dataclasses
import math
import time
from importlib.util import find_spec

import casadi as ca
import numpy as np

from .. import hermite
from ..equations import optimality_conditions
from ..errors import InputError
from ..minimality import certify_path
from ..problem import Problem
from ..solution import Lazy, Solution
from ._ipopt import IPOPT_LOCK, IPOPT_OPTIONS, STARTS, guess_jet, ipopt_history, \
    ipopt_options, map_status, restart_acceptable, restart_note
from .base import Backend, Callback, Option, document_options
from .starts import check_start

EXTRA = "peers"


def available() -> bool:
    """Whether rockit (the ``[peers]`` extra) is installed."""
    return find_spec("rockit") is not None


def _require(source: str = "<python>") -> None:
    if not available():
        raise InputError("backend 'rockit' is a peer that needs the rockit-meco package: "
                         f"install ocp-toolbox[{EXTRA}] (pip install 'ocp-toolbox[{EXTRA}]')",
                         source, "solver.backend")


class _PiecewiseQuintic:
    """q(t) from quintic Hermite pieces on a uniform grid with one-sided data at each end."""

    def __init__(self, t, left, right):
        self.t, self.left, self.right = t, left, right          # (3, n, pieces) each
        self.h = t[1] - t[0]

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        e = np.clip(((t - self.t[0]) // self.h).astype(int), 0, self.t.size - 2)
        s = (t - self.t[e]) / self.h
        B = hermite.time_basis(5, s, self.h, max_deriv=2)[:, nu]      # (P, side, field)
        return (np.einsum("pk,knp->np", B[:, 0], self.left[:, :, e])
                + np.einsum("pk,knp->np", B[:, 1], self.right[:, :, e]))


class _PiecewisePolynomial:
    """u(t) = Σ_i c_i (t − t_j)^i on piece j (coefficients (order + 1, n, pieces))."""

    def __init__(self, t, coef):
        self.t, self.coef = t, coef
        self.h = t[1] - t[0]

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        e = np.clip(((t - self.t[0]) // self.h).astype(int), 0, self.t.size - 2)
        tau = t - self.t[e]
        out = np.zeros((self.coef.shape[1], t.size))
        for i in range(nu, self.coef.shape[0]):
            out += self.coef[i][:, e] * (math.factorial(i) / math.factorial(i - nu)
                                         * tau ** (i - nu))
        return out


class Rockit(Backend):
    """Peer: rockit's MultipleShooting or DirectCollocation (see the module docstring)."""

    name = "rockit"
    summary = ("peer: rockit (rockit-meco) DirectCollocation or MultipleShooting of "
               "min ∫½uᵀM⁻¹u, IPOPT; needs the [peers] extra")
    peer = True
    requires = EXTRA
    supports_bounds = True
    default_nodes = 40
    nodes_meaning = "control intervals N (h = T/N), each with `substeps` steps or polynomials"
    options = (
        Option("method", "collocation", "rockit's DirectCollocation or MultipleShooting", str,
               choices=("collocation", "multiple-shooting"), structural=True),
        Option("control_order", 1, "polynomial order of the torque per interval (0: rockit's "
               "piecewise constant; 1, 2: u (and u̇) as states)", int, minimum=0,
               structural=True),
        Option("degree", 3, "collocation degree (method = collocation)", int, minimum=1, maximum=9,
               structural=True),
        Option("scheme", "legendre", "collocation points (method = collocation)", str,
               choices=("legendre", "radau"), structural=True),
        Option("integrator", "rk", "integrator of multiple shooting: rockit's RK4 or CVODES",
               str, choices=("rk", "cvodes"), structural=True),
        Option("substeps", 1, "rockit's M: integrator steps or collocation sub-intervals per "
               "interval", int, minimum=1, structural=True),
    ) + tuple(dataclasses.replace(o, structural=True) for o in IPOPT_OPTIONS)

    @classmethod
    def check_problem(cls, problem: Problem) -> None:
        _require(problem.source)
        super().check_problem(problem)

    @classmethod
    def estimate(cls, problem, nodes, options):
        """Memory and time of rockit's build, which dominates: its MX graph and exact
        Hessian grow with the N·M integrator steps or collocation sub-intervals. Per N·M step
        on two_link (n = 2) about 0.55 MB and 15 ms for collocation, 2.4 MB and 26 ms for
        multiple shooting (``python studies/rockit_build_cost.py``,
        ``results/rockit_build/cost.md``), scaled here as n²."""
        units = nodes * options.get("substeps", 1) * (problem.n / 2.0) ** 2
        shooting = options.get("method", "collocation") == "multiple-shooting"
        memory = 5e7 + units * (2.4e6 if shooting else 5.5e5)
        return memory, units * (0.026 if shooting else 0.015)

    @classmethod
    def order_of_pi(cls, options) -> int | None:
        """The order of the PI error in N (module docstring, ``tests/test_peers.py``): the
        square of the torque's approximation error, 2(k + 1) for ``control_order`` k, at most
        the method's own, 2d (Legendre) or 2d - 1 (Radau) for collocation of degree d and 4
        for RK4; None with CVODES, whose error follows its tolerances, not N."""
        if options["method"] == "collocation":
            d = int(options["degree"])
            method = 2 * d if options["scheme"] == "legendre" else 2 * d - 1
        elif options["integrator"] == "rk":
            method = 4
        else:
            return None
        return min(2 * (int(options["control_order"]) + 1), method)

    def build(self, problem: Problem) -> None:
        _require(problem.source)
        from rockit import DirectCollocation, MultipleShooting, Ocp
        o, n = self.structure, self.model.dof
        if o["control_order"] > 2:
            raise InputError(f"expected 0, 1 or 2, got {o['control_order']}", problem.source,
                             "solver.control_order")
        if o["method"] == "collocation" and o["degree"] < o["control_order"]:
            raise InputError("the collocation degree must be at least control_order",
                             problem.source, "solver.degree")
        self.oc = oc = optimality_conditions(self.model)
        ocp = Ocp()
        self.T = ocp.parameter()
        ocp.set_T(self.T)
        q, v = ocp.state(n), ocp.state(n)
        chain = [ocp.state(n) for _ in range(o["control_order"])]    # u, u̇ (order 1, 2)
        top = ocp.control(n)
        for low, high in zip(chain, chain[1:] + [top]):
            ocp.set_der(low, high)
        u = chain[0] if chain else top
        ocp.set_der(q, v)
        ocp.set_der(v, oc.forward_dynamics(q, v, u))
        self.cost = ocp.integral(oc.cost_integrand(q, u))
        ocp.add_objective(self.cost)
        self.x0, self.xT = ocp.parameter(2 * n), ocp.parameter(2 * n)
        ocp.subject_to(ocp.at_t0(ca.vertcat(q, v)) == self.x0)
        ocp.subject_to(ocp.at_tf(ca.vertcat(q, v)) == self.xT)
        self.tm = None
        if self.has_bounds:
            self.tm = ocp.parameter(n)
            ocp.subject_to(-self.tm <= (u <= self.tm))
        if o["method"] == "collocation":
            method = DirectCollocation(N=self.nodes, M=o["substeps"], degree=o["degree"],
                                       scheme=o["scheme"])
        else:
            method = MultipleShooting(N=self.nodes, M=o["substeps"], intg=o["integrator"])
        ocp.method(method)
        self.ocp = ocp
        self.solve_function = self._solver_function()

    def _solver_function(self) -> ca.Function:
        """rockit's ``ocp.to_function``: (T, x(0), x(T)[, torque_max], states on the control
        grid, controls) -> (states and controls on the integrator grid, J). rockit's documented
        way to solve one problem repeatedly (``examples/repeated_solve.py``); ``ocp.solve()``
        after ``ocp.set_initial`` spends seconds per solve in rockit's Python sampling of the
        guess. IPOPT's settings are fixed in it, so they are structural options here."""
        ocp, n = self.ocp, self.model.dof
        opts = dict(ipopt_options(self.structure), expand=True)
        opts.pop("error_on_fail", None)            # Opti reports failures in stats()
        ocp.solver("ipopt", opts)
        ocp.set_value(self.T, 1.0)                 # placeholders: the inputs replace them
        ocp.set_value(self.x0, np.zeros(2 * n))
        ocp.set_value(self.xT, np.zeros(2 * n))
        if self.tm is not None:
            ocp.set_value(self.tm, np.ones(n))
        ins = [ocp.value(self.T), ocp.value(self.x0), ocp.value(self.xT)]
        if self.tm is not None:
            ins.append(ocp.value(self.tm))
        ins += [ocp.sample(ocp.x, grid="control")[1], ocp.sample(ocp.u, grid="control-")[1]]
        outs = [ocp.sample(ocp.x, grid="integrator")[1],
                ocp.sample(ocp.u, grid="integrator")[1], ocp.value(self.cost)]
        return ocp.to_function("rockit_" + self.structure["method"].replace("-", "_"), ins, outs)

    def _initial_guess(self, problem: Problem, start):
        """States (nx, N + 1) on the control grid and controls (nu, N); and the label."""
        N, T = self.nodes, problem.T
        t = np.linspace(0.0, T, N + 1)
        z, label = guess_jet(problem, start, t)     # q, q̇, q̈, u, u̇
        jets = [z[3], z[4], np.gradient(z[4], t, axis=1)]                # u, u̇, ü
        k = self.structure["control_order"]
        return np.vstack([z[0], z[1]] + jets[:k]), jets[k][:, :N], label

    def run(self, problem: Problem, opts, start, callback: Callback | None) -> Solution:
        t0 = time.perf_counter()
        b = problem.boundary
        fun = self.solve_function
        start = check_start(start, problem, STARTS, opts["start"])
        X0, U0, label = self._initial_guess(problem, start)
        args = [problem.T, np.concatenate([b.q0, b.v0]), np.concatenate([b.qT, b.vT])]
        if self.tm is not None:
            args.append(np.asarray(problem.torque_max, float))
        info = {"start": label, "peer": "rockit", "method": self.structure["method"],
                "control_order": self.structure["control_order"]}
        restart = ""
        try:
            with IPOPT_LOCK:               # MUMPS is not re-entrant (see _ipopt)
                X, U, cost = fun(*args, X0, U0)
                stats = fun.stats()
                return_status = str(stats.get("return_status", "unknown"))
                niter = int(stats.get("iter_count", 0))
                history = ipopt_history(stats)      # IPOPT's iterations, as collocation's
                if return_status == "Solved_To_Acceptable_Level":
                    # not stationary (the project's IPOPT rule): once more from that point
                    (X, U, cost), return_status, more, record = restart_acceptable(
                        self._again(args, X, U), (X, U, cost), float(cost), niter)
                    info["acceptable_restart"] = record
                    history += more
                    niter += record["restart"]
                    restart = restart_note(record)
            info["nlp_cost"] = float(cost)
            fields = self._fields(problem.T, np.asarray(X), np.asarray(U))
        except RuntimeError as exc:           # an evaluation error inside CasADi/IPOPT
            return_status, niter, history = f"exception: {exc}".splitlines()[0], 0, []
            fields = self._guess_fields(problem, start)
        info["return_status"] = return_status
        status = map_status(return_status, self.structure["acceptable"])
        if status == 0 and not all(np.all(np.isfinite(v)) for v in fields["nodal"].values()):
            status = 3
        if callback is not None:
            for entry in history:
                callback(dict(entry, backend=self.name))
        message = (f"rockit {self.structure['method']} + IPOPT: {return_status} after {niter} "
                   f"iterations (tol = {self.structure['tol']:g}; start: {label}{restart})")
        sol = Solution(backend=self.name, problem=problem, status=status, message=message,
                       niter=niter, nodes=self.nodes, solve_time_s=time.perf_counter() - t0,
                       info=info, history=history, **fields)
        sol.certificate = Lazy(lambda: certify_path(sol))      # computed on first access
        return sol

    def _again(self, args: list, X, U):
        """The solve from the integrator-grid result (X, U), restricted to the inputs' grids
        (states on the control grid, controls on it without its end), for
        :func:`~ocp_toolbox.backends._ipopt.restart_acceptable`."""
        M, N = self.structure["substeps"], self.nodes
        X0, U0 = np.asarray(X)[:, ::M], np.asarray(U)[:, ::M][:, :N]

        def again():
            out = self.solve_function(*args, X0, U0)
            finite = all(np.all(np.isfinite(np.asarray(o))) for o in out)
            return out, self.solve_function.stats(), finite
        return again

    # -- trajectories ---------------------------------------------------------------------------
    def _guess_fields(self, problem: Problem, start) -> dict:
        K = self.nodes * self.structure["substeps"] + 1
        t = np.linspace(0.0, problem.T, K)
        z, _ = guess_jet(problem, start, t)
        k = self.structure["control_order"]
        jets = [z[3], z[4], np.gradient(z[4], t, axis=1)]
        return self._fields(problem.T, np.vstack([z[0], z[1]] + jets[:k]), jets[k])

    def _fields(self, T: float, X: np.ndarray, U: np.ndarray) -> dict:
        """Solution fields from the states X (nx, K) and controls U (nu, K) sampled on the
        uniform integrator grid of K points (the last control sample repeats the one before)."""
        n, k = self.model.dof, self.structure["control_order"]
        t = np.linspace(0.0, T, X.shape[1])
        h = t[1] - t[0]
        q, v = X[:n], X[n:2 * n]
        chain = [X[(2 + i) * n:(3 + i) * n] for i in range(k)]
        coef = np.stack([c[:, :-1] / math.factorial(i) for i, c in enumerate(chain)]
                        + [U[:, :-1] / math.factorial(k)])                  # (k + 1, n, K - 1)
        u_start = coef[0]
        u_end = sum(coef[i] * h ** i for i in range(k + 1))
        ddq = lambda Q, V, W: np.asarray(self.oc.map_eval("forward_dynamics", Q, V, W))
        left = np.stack([q[:, :-1], v[:, :-1], ddq(q[:, :-1], v[:, :-1], u_start)])
        right = np.stack([q[:, 1:], v[:, 1:], ddq(q[:, 1:], v[:, 1:], u_end)])
        nodal_u = np.concatenate([u_start, u_end[:, -1:]], axis=1)
        return {"t": t, "q_traj": _PiecewiseQuintic(t, left, right),
                "u_traj": _PiecewisePolynomial(t, coef), "breakpoints": t,
                "nodal": {"q": q, "dq": v, "u": nodal_u}}


__doc__ = document_options(__doc__, Rockit)
