"""The outcome of one closed-loop simulation and what is measured on it.

Measures (:meth:`TrackingResult.to_dict`, ``ocp-toolbox track --json``)
    * ``max_tracking_error`` — max over the sample instants t_k ∈ [0, T] of ‖q_h − q‖∞;
      ``rms_tracking_error`` — (mean over those instants and the joints of q̃²)^½;
    * ``final_error`` — ‖q(T) − q(T + t_hold)‖∞ (q_h(T) = qT);
    * ``pi_input`` — the PI (6) of the plan, ∫₀ᵀ ½ u_hᵀ M⁻¹ u_h dt (the Solution's ``pi``; for a
      plan read from a file, the same integral of the interpolated plan);
    * ``pi_applied`` — ∫₀ᵀ ½ τ_expᵀ M(q)⁻¹ τ_exp dt over the reaching phase [0, T] only, along
      the simulated q(t), with M the controller's model (the metric of ``pi_input``, so the two
      are comparable; it equals the plant's M unless parameter errors are simulated);
    * ``pi_applied_without_friction`` — the same for τ = τ_exp − (F̂_C sgn q̇ + F̂_v q̇), the
      torques with the friction-compensation term subtracted (Table 3, column 4);
    * ``pi_applied_hold`` and ``pi_applied_total`` — the applied PI over (T, T + t_hold] and
      over [0, T + t_hold].

    Why [0, T] for the Table-3 columns: the PI of u_h (column 5) is over [0, T], and the paper's
    column 4 (PI without compensation: 53.9, 75.1, 70.5) is smaller than the holding cost
    ½ g(qT)ᵀ M⁻¹ g(qT) of even a fraction of a second at qT (``pi_applied_hold`` / t_hold
    measures it; ``results/experiments/table3.csv``), so the paper's figures cannot include the
    holding phase.

Status codes: 0 the simulation reached T + t_hold; 5 the integrator failed (``message`` says at
which sample; the measures then describe the part simulated and ``pi_*`` are None).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..io import json_safe
from .plan import Plan


@dataclass
class TrackingResult:
    """A closed-loop simulation (see the module docstring for the measures and statuses).

    Attributes
    ----------
    t : ndarray (K + 1,)
        Sample instants from 0 to T + t_hold (T included).
    q, dq : ndarray (n, K + 1)
        The plant's state at those instants.
    q_ref, dq_ref : ndarray (n, K + 1)
        q_h, q̇_h there (q(T) and 0 in the holding phase).
    tau_exp, tau, u_ff : ndarray (n, K)
        Applied torque, torque without the friction-compensation term and the feed-forward
        held on [t_k, t_k+1) (u_ff = 0 in the holding phase).
    T, t_hold, sample_time : float
    status : int, message : str
        0 simulated to the end, 5 integrator failure.
    pi_input : float or None
    metrics : dict
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_ref: np.ndarray
    dq_ref: np.ndarray
    tau_exp: np.ndarray
    tau: np.ndarray
    u_ff: np.ndarray
    quad: np.ndarray
    T: float
    t_hold: float
    sample_time: float
    status: int = 0
    message: str = ""
    pi_input: float | None = None
    plan: Plan | None = field(default=None, repr=False)
    metrics: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.metrics:
            self.metrics = self._measure()

    @property
    def ok(self) -> bool:
        return self.status == 0

    def state_error(self) -> np.ndarray:
        """x = [q̃; q̃̇] at every sample instant, (2n, K + 1)."""
        return np.vstack([self.q_ref - self.q, self.dq_ref - self.dq])

    def max_state_norm(self, t_from: float, t_to: float | None = None) -> float:
        """max ‖x(t_k)‖₂ over the sample instants in [t_from, t_to] (Section V-B, eq. 25, 28)."""
        t_to = self.t[-1] if t_to is None else t_to
        sel = (self.t >= t_from - 1e-12) & (self.t <= t_to + 1e-12)
        if not np.any(sel):
            return float("nan")
        return float(np.max(np.linalg.norm(self.state_error()[:, sel], axis=0)))

    def _measure(self) -> dict:
        reach = self.t <= self.T + 1e-12
        err = (self.q_ref - self.q)[:, reach]
        starts = self.t[:-1][: self.quad.shape[1]]
        in_reach = starts < self.T - 1e-12
        ok = self.ok
        final = (float(np.max(np.abs(self.q_ref[:, -1] - self.q[:, -1])))
                 if ok else None)
        out = {
            "max_tracking_error": float(np.max(np.abs(err))),
            "rms_tracking_error": float(np.sqrt(np.mean(err ** 2))),
            "max_velocity_error": float(np.max(np.abs((self.dq_ref - self.dq)[:, reach]))),
            "error_at_T": float(np.max(np.abs(err[:, -1]))),
            "final_error": final,
            "pi_input": self.pi_input,
            "pi_applied": float(np.sum(self.quad[0, in_reach])) if ok else None,
            "pi_applied_without_friction": float(np.sum(self.quad[1, in_reach])) if ok else None,
            "pi_applied_hold": float(np.sum(self.quad[0, ~in_reach])) if ok else None,
            "pi_applied_total": float(np.sum(self.quad[0])) if ok else None,
            "max_torque": float(np.max(np.abs(self.tau_exp))) if self.tau_exp.size else 0.0,
        }
        return out

    def to_dict(self) -> dict:
        d = {k: json_safe(v) for k, v in self.metrics.items()}
        d.update({"T": self.T, "t_hold": self.t_hold, "sample_time": self.sample_time,
                  "samples": int(self.t.size - 1), "status_code": self.status,
                  "simulated": self.ok, "message": self.message,
                  "plan": None if self.plan is None else self.plan.source})
        return d

    def trace(self, points: int = 400) -> dict[str, np.ndarray]:
        """The arrays a figure of this run needs (Fig. 9's panels), as plain data that a
        study stores beside its rows: t, q, q_ref, tau_exp, tau, T and the plan's u_h on
        ``points`` times of [0, T] (t_plan, u_plan; empty without a plan)."""
        tt = np.linspace(0.0, self.T, points)
        has_plan = self.plan is not None
        return {"t": self.t, "q": self.q, "q_ref": self.q_ref, "tau_exp": self.tau_exp,
                "tau": self.tau, "T": np.array(self.T),
                "t_plan": tt if has_plan else np.zeros(0),
                "u_plan": self.plan.u(tt) if has_plan else np.zeros((self.q.shape[0], 0))}

    def summary(self) -> str:
        m = self.metrics
        fmt = lambda v: "n/a" if v is None else f"{v:.6g}"
        return "\n".join([
            f"tracking: T = {self.T:g} s + hold {self.t_hold:g} s, sample {self.sample_time:g} s"
            f" ({self.t.size - 1} samples): {self.message}",
            f"max |q_h - q| on [0, T] = {fmt(m['max_tracking_error'])} rad   rms = "
            f"{fmt(m['rms_tracking_error'])} rad   final |qT - q| = {fmt(m['final_error'])} rad",
            f"PI input u_h = {fmt(m['pi_input'])}   PI applied [0, T] = {fmt(m['pi_applied'])}"
            f"   without friction compensation = {fmt(m['pi_applied_without_friction'])}",
            f"PI applied over the hold = {fmt(m['pi_applied_hold'])}   max |tau| = "
            f"{fmt(m['max_torque'])} N m"])
