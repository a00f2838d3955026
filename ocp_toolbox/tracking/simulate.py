"""The closed-loop simulation of Section V: a plan, a plant and a controller over [0, T + t_hold].

Integration
    One sample interval is one call of a CasADi integrator (``"cvodes"`` default, or ``"idas"``;
    ``abstol``/``reltol`` default 1e-10) in normalized time s ∈ [0, 1] (t = t_k + h s) with the
    torques as parameters. The controller and the integrator form one CasADi function of
    (state, held torques) per sample, chained over all samples with ``mapaccum``: the whole
    closed loop runs in C++ without Python between samples. The same integrator accumulates the
    cost integrands as quadratures, so the PIs of the applied torques are integrated with the
    integrator's accuracy. If T is not a multiple of Δ, the sample interval that contains T is
    split at T with its torque held (so the quantities over [0, T] stay exact).

The per-sample function and its chain over K samples are built once per content key (the
models' keys, the integrator settings, K) and kept in :mod:`ocp_toolbox.cache` caches.
"""
from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from ..cache import cache, digest
from ..equations import optimality_conditions
from ..errors import InputError
from ..models.base import RobotModel
from .controller import Controller
from .plan import Plan, sample_grid
from .plant import Plant
from .result import TrackingResult

#: the CasADi function of one sample, by the content of what it is built from
_STEPS = cache("tracking: one controller sample", maxsize=16)
#: that function chained over a number of samples (mapaccum), by the step's key and the count
_CHAINS = cache("tracking: the closed loop over all samples", maxsize=32)


def _step_key(plant: Plant, ctrl_model: RobotModel, K: int) -> str:
    return digest(repr(plant.model.key), repr(ctrl_model.key), ctrl_model.dof, K,
                  plant.integrator, plant.abstol, plant.reltol)


def _step_function(plant: Plant, ctrl_model: RobotModel, K: int) -> ca.Function:
    """One controller sample, built once per content key (:data:`_STEPS`)."""
    return _STEPS.get(_step_key(plant, ctrl_model, K),
                      lambda: _build_step(plant, ctrl_model, K))


def _build_step(plant: Plant, ctrl_model: RobotModel, K: int) -> ca.Function:
    """One controller sample: (acc, r, th) -> (acc_next, quad).

    acc = [q, q̇, τ_exp, τ] (the state and the torques held), r = [q_h, q̇_h, ū_h, k_p, k_v,
    σ (hold), update, t_k, h] per sample, th = [F̂_C, F̂_v, comp on, ε_c, F_C plant, ε_plant,
    c, A, W, P] constant; quad = [∫ ½ τ_expᵀ M⁻¹ τ_exp, ∫ ½ τᵀ M⁻¹ τ] over the sample.
    """
    n = ctrl_model.dof
    oc_p = optimality_conditions(plant.model)
    oc_c = optimality_conditions(ctrl_model)
    # --- plant ODE over one sample, normalized time s in [0, 1]
    x = ca.SX.sym("x", 2 * n)
    s = ca.SX.sym("s")
    pp = ca.SX.sym("pp", 2 * n + 2 + n + 1 + n + 3 * n * K)
    tau_exp, tau = pp[:n], pp[n:2 * n]
    t0, h = pp[2 * n], pp[2 * n + 1]
    o = 2 * n + 2
    fc, eps = pp[o:o + n], pp[o + n]
    o += n + 1
    c = pp[o:o + n]
    o += n
    A = ca.reshape(pp[o:o + n * K], n, K)
    W = ca.reshape(pp[o + n * K:o + 2 * n * K], n, K)
    P = ca.reshape(pp[o + 2 * n * K:o + 3 * n * K], n, K)
    t = t0 + h * s
    d = c + ca.sum2(A * ca.sin(W * t + P))
    q, dq = x[:n], x[n:]
    ddq = oc_p.forward_dynamics(q, dq, tau_exp + d - fc * ca.tanh(dq / eps))
    quad = ca.vertcat(oc_c.cost_integrand(q, tau_exp), oc_c.cost_integrand(q, tau))
    dae = {"x": x, "t": s, "p": pp, "ode": h * ca.vertcat(dq, ddq), "quad": h * quad}
    integ = ca.integrator("plant", plant.integrator, dae, 0.0, 1.0,
                          {"abstol": plant.abstol, "reltol": plant.reltol,
                           "max_num_steps": 100000})
    # --- controller (Section V-A) and one sample
    acc = ca.MX.sym("acc", 4 * n)
    r = ca.MX.sym("r", 5 * n + 4)
    th = ca.MX.sym("th", 4 * n + 3 + 3 * n * K)
    xq, xdq = acc[:n], acc[n:2 * n]
    qh, dqh, uff, kp, kv = (r[i * n:(i + 1) * n] for i in range(5))
    sigma, update, tk, hk = r[5 * n], r[5 * n + 1], r[5 * n + 2], r[5 * n + 3]
    fc_hat, fv_hat, comp_on, eps_c = th[:n], th[n:2 * n], th[2 * n], th[2 * n + 1]
    law = uff + kp * (qh - xq) + kv * (dqh - xdq) + sigma * oc_c.gravity(xq)
    sgn = ca.if_else(eps_c > 0, ca.tanh(xdq / ca.fmax(eps_c, 1e-300)), ca.sign(xdq))
    comp = comp_on * (fc_hat * sgn + fv_hat * xdq)
    new_exp, new_tau = law + comp, law
    held_exp = ca.if_else(update > 0.5, new_exp, acc[2 * n:3 * n])
    held_tau = ca.if_else(update > 0.5, new_tau, acc[3 * n:4 * n])
    res = integ(x0=acc[:2 * n], p=ca.vertcat(held_exp, held_tau, tk, hk, th[2 * n + 2:]))
    return ca.Function("tracking_step", [acc, r, th],
                       [ca.vertcat(res["xf"], held_exp, held_tau), res["qf"]],
                       ["acc", "r", "th"], ["acc_next", "quad"])


def _sample_grid(T: float, t_hold: float, dt: float) -> np.ndarray:
    """The sample instants of [0, T + t_hold], with T among them (the interval that contains
    T is split there)."""
    grid = sample_grid(T + t_hold, dt)
    near = np.argmin(np.abs(grid - T))
    if abs(grid[near] - T) > 1e-9 * dt:
        return np.sort(np.r_[grid, T])
    grid[near] = T
    return grid


def _inputs(plan: Plan, controller: Controller, starts: np.ndarray, h: np.ndarray):
    """The per-sample controller inputs R (see :func:`_build_step`) and q_h, q̇_h, ū_h."""
    T, dt = plan.T, controller.sample_time
    on_sample = np.abs(starts / dt - np.round(starts / dt)) < 1e-9
    update = on_sample.astype(float)          # starts[0] = 0 is a sample
    # the torque of sample t_k acts on [t_k, t_k + Δ): the reaching law while that interval
    # lies in [0, T] (t_k < T), the holding law from t_k = T on — the switch of the
    # continuous-time law at T, sampled. (Holding u_h(T) over [T, T + Δ] would apply the
    # plan's acceleration M q̈_h(T) ≠ 0 past T and start a transient of the holding phase.)
    reach = starts < T - 1e-9 * dt
    qT = plan.q(T)[:, 0]
    qh = np.where(reach, plan.q(starts), qT[:, None])
    dqh = np.where(reach, plan.q(starts, 1), 0.0)
    uff = plan.u_mean(starts, dt) if controller.feedforward == "average" else plan.u(starts)
    uff = np.where(reach, uff, 0.0)
    kp = np.where(reach, controller.kp[:, None], controller.kp_hold[:, None])
    kv = np.where(reach, controller.kv[:, None], controller.kv_hold[:, None])
    R = np.vstack([qh, dqh, uff, kp, kv, (~reach)[None, :].astype(float), update[None, :],
                   starts[None, :], h[None, :]])
    return R, qh, dqh, uff


def _constants(plant: Plant, controller: Controller, n: int) -> np.ndarray:
    c, A, W, P = plant.disturbance.coefficients(n)
    return np.r_[controller.coulomb, controller.viscous, float(controller.friction_compensation),
                 controller.coulomb_epsilon, plant.coulomb, plant.coulomb_epsilon, c,
                 A.ravel(order="F"), W.ravel(order="F"), P.ravel(order="F")]


def _run_chain(step_key: str, step: ca.Function, acc0, R, th):
    """All samples in one mapaccum call; sample by sample after an integrator error."""
    steps = R.shape[1]
    try:
        chain = _CHAINS.get((step_key, steps), lambda: step.mapaccum("tracking", steps))
        accs, quads = chain(acc0, R, np.tile(th[:, None], (1, steps)))
        return np.array(accs), np.array(quads), 0, ""
    except RuntimeError:
        return _simulate_stepwise(step, acc0, R, th)


def simulate(plan: Plan, model: RobotModel, plant: Plant, controller: Controller) -> TrackingResult:
    """Simulate the closed loop of Section V-A on [0, T + t_hold].

    Parameters
    ----------
    plan : Plan
        The reference (q_h, u_h) on [0, T].
    model : RobotModel
        The controller's model: g(q) of the holding phase, and the M of the PIs.
    plant : Plant
    controller : Controller

    The plan's PI (``pi_input`` of the result) is ``plan.pi``, else :meth:`Plan.performance_index`.
    Returns a :class:`TrackingResult`; an integrator failure gives status 5 (never raises).
    Raises InputError when the joints differ, the sample period exceeds T or the number of
    samples is absurd.
    """
    n = model.dof
    if plan.n != n or plant.model.dof != n:
        raise InputError(f"the plan has {plan.n} joints, the model {n}, the plant "
                         f"{plant.model.dof}", "<python>", "plan")
    T, dt, t_hold = plan.T, controller.sample_time, controller.t_hold
    if dt > T:
        raise InputError(f"expected a sample period <= T = {T:g} s, got {dt:g} s", "<python>",
                         "controller.sample_time")
    controller.check_size(T, n, plant.disturbance.terms)
    grid = _sample_grid(T, t_hold, dt)
    starts, h = grid[:-1], np.diff(grid)
    R, qh, dqh, uff = _inputs(plan, controller, starts, h)
    th = _constants(plant, controller, n)
    x0 = np.r_[plan.q(0.0)[:, 0] + plant.q0_offset, plan.q(0.0, 1)[:, 0] + plant.v0_offset]
    acc0 = np.r_[x0, np.zeros(2 * n)]
    key = _step_key(plant, model, plant.disturbance.terms)
    step = _step_function(plant, model, plant.disturbance.terms)
    accs, quads, status, message = _run_chain(key, step, acc0, R, th)
    message = message or f"simulated to t = {grid[-1]:g} s"
    if accs.shape[1] and not np.all(np.isfinite(accs)):
        bad = int(np.argmax(~np.all(np.isfinite(accs), axis=0)))
        accs, quads = accs[:, :bad], quads[:, :bad]
        status, message = 5, f"non-finite plant state after sample {bad} (t = {starts[bad]:g} s)"
    m, steps = accs.shape[1], starts.size
    qT = plan.q(T)[:, 0]
    xs = np.hstack([x0[:, None], accs[:2 * n]])
    qh_all = np.hstack([qh[:, :m], qT[:, None] if m == steps else qh[:, m:m + 1]])
    dqh_all = np.hstack([dqh[:, :m], np.zeros((n, 1)) if m == steps else dqh[:, m:m + 1]])
    if m == steps and T + t_hold == T:  # no holding phase: the last point is q_h(T)
        dqh_all[:, -1] = plan.q(T, 1)[:, 0]
    pi_input = plan.pi if plan.pi is not None else plan.performance_index(model)
    return TrackingResult(t=grid[:m + 1], q=xs[:n], dq=xs[n:], q_ref=qh_all, dq_ref=dqh_all,
                          tau_exp=accs[2 * n:3 * n], tau=accs[3 * n:], u_ff=uff[:, :m],
                          quad=quads, T=T, t_hold=t_hold, sample_time=dt, status=status,
                          message=message, pi_input=pi_input, plan=plan)


def _simulate_stepwise(step, acc0, R, th):
    """Fallback after an integrator error: sample by sample, to report where it failed."""
    accs, quads, acc = [], [], acc0
    for k in range(R.shape[1]):
        try:
            acc, qd = step(acc, R[:, k], th)
        except RuntimeError as exc:
            msg = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else "error"
            return (np.array(accs).T.reshape(acc0.size, -1), np.array(quads).T.reshape(2, -1),
                    5, f"the integrator failed in sample {k} (t = {R[-2, k]:g} s): {msg}")
        acc = np.array(acc).ravel()
        accs.append(acc)
        quads.append(np.array(qd).ravel())
    return np.array(accs).T, np.array(quads).T, 0, "simulated (sample by sample)"


#: a plan's boundary values must be the problem's to this (relative above 1): a solution meets
#: them to 1e-8, a saved plan keeps them to its file's digits
PLAN_BOUNDARY_TOL = 1e-6


def check_plan_fits(plan: Plan, problem) -> None:
    """Refuse a plan for another robot, another horizon or other boundary values than
    ``problem``'s: a plan made for T = 1 s tracked on a T = 2 s problem, or for another q0,
    would simulate the wrong motion without a word."""
    if plan.n != problem.n:
        raise InputError(f"the plan has {plan.n} joints, the problem's model {problem.n}",
                         plan.source, "--plan")
    if abs(plan.T - problem.T) > 1e-9 * max(1.0, problem.T):
        raise InputError(f"the plan's horizon is T = {plan.T:g} s, the problem's "
                         f"boundary.T = {problem.T:g} s; track it on a problem with that T "
                         f"(--set boundary.T={plan.T:g}) or plan again for T = {problem.T:g} s",
                         plan.source, "--plan")
    b = problem.boundary
    ends = [("q0", plan.q(0.0, 0), b.q0), ("v0", plan.q(0.0, 1), b.v0)]
    if not problem.is_ivp:
        ends += [("qT", plan.q(plan.T, 0), b.qT), ("vT", plan.q(plan.T, 1), b.vT)]
    for key, value, wanted in ends:
        value, wanted = np.asarray(value, float)[:, 0], np.asarray(wanted, float)
        if not np.all(np.abs(value - wanted) <= PLAN_BOUNDARY_TOL
                      * np.maximum(1.0, np.abs(wanted))):
            shown = (np.round(value, 9) + 0.0).tolist()
            raise InputError(f"the plan's boundary value {key} = {shown} is not the problem's "
                             f"boundary.{key} = {wanted.tolist()}: it plans another motion; "
                             "plan again for this problem", plan.source, "--plan")


def track(problem, plan: Plan | None = None, backend: str | None = None,
          nodes: int | None = None, plant: Plant | None = None,
          controller: Controller | None = None, **options):
    """Plan (or take ``plan``) and simulate: returns ``(solution or None, result or None)``.

    The plant and controller come from the problem's ``[plant]`` and ``[controller]`` tables
    unless given. When the planner does not converge the result is None (a plan that does not
    solve the problem is not tracked). A given plan must have the problem's joints and horizon
    (:func:`check_plan_fits`).
    """
    from ..api import solve
    plant = plant or Plant.from_problem(problem)
    controller = controller or Controller.from_problem(problem, plant)
    sol = None
    if plan is None:
        sol = solve(problem, backend=backend, nodes=nodes, **options)
        if not sol.converged:
            return sol, None
        plan = Plan.from_solution(sol)
    else:
        check_plan_fits(plan, problem)
    return sol, simulate(plan, problem.model, plant, controller)


def disturbance_sweep(plan: Plan, model: RobotModel, plant: Plant, controller: Controller,
                      bounds: Sequence[float], window: float = 1.0,
                      reach_from: float | None = None) -> list[dict]:
    """The ultimate bound of the state error x = [q̃; q̃̇] against the disturbance bound δ_d.

    For each δ_d in ``bounds`` the closed loop is simulated with the plant's disturbance shape
    scaled to that bound, and two measured bounds are reported (Section V-B):

    * ``hold_bound`` — max ‖x(t_k)‖₂ over the last ``window`` seconds of the holding phase,
      [T + t_hold − window, T + t_hold] (the set of eq. 28);
    * ``reach_bound`` — max ‖x(t_k)‖₂ over [reach_from, T] (eq. 25; default reach_from = T/2).
    """
    if window > controller.t_hold:
        raise InputError(f"expected window <= t_hold = {controller.t_hold:g} s, got {window:g}",
                         "<python>", "window")
    return [disturbance_bound(plan, model, plant, controller, float(d), window, reach_from)
            for d in bounds]


def disturbance_bound(plan: Plan, model: RobotModel, plant: Plant, controller: Controller,
                      bound: float, window: float = 1.0, reach_from: float | None = None) -> dict:
    """One point of :func:`disturbance_sweep`: the measured bounds for δ_d = ``bound``."""
    T, t_end = plan.T, plan.T + controller.t_hold
    reach_from = 0.5 * T if reach_from is None else reach_from
    shape = plant.disturbance.shape if plant.disturbance.shape != "none" else "constant"
    res = simulate(plan, model, plant.with_disturbance(shape=shape, bound=bound), controller)
    return {"bound": bound, "shape": shape,
            "hold_bound": res.max_state_norm(t_end - window, t_end) if res.ok else None,
            "reach_bound": res.max_state_norm(reach_from, T) if res.ok else None,
            "max_tracking_error": res.metrics["max_tracking_error"],
            "final_error": res.metrics["final_error"],
            "status": res.status, "message": res.message}
