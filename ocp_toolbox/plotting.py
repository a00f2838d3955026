"""Figures of solutions and of closed-loop tracking (matplotlib, Agg; no screen needed). The
figures of studies are in :mod:`ocp_toolbox.studies.figures`. Every figure is written
atomically (:func:`ocp_toolbox.io.save_figure`)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .io import save_figure  # noqa: E402
from .solution import Solution  # noqa: E402


def plot_solutions(solutions: Sequence[Solution], path: Path | str, samples: int = 400) -> None:
    """q, q̇ and u against t, one column of panels, every solution overlaid."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for sol in solutions:
        t = np.linspace(0.0, sol.T, samples)
        label = f"{sol.backend} ({sol.status_name})"
        names = sol.problem.model.joint_names
        for row, (fn, ylabel) in enumerate(((sol.q, "q [rad]"), (sol.dq, "q̇ [rad/s]"),
                                            (sol.u, "u [N m]"))):
            vals = fn(t)
            for i in range(vals.shape[0]):
                axes[row].plot(t, vals[i], label=f"{label} {names[i]}")
            axes[row].set_ylabel(ylabel)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=7, loc="best")
    title = solutions[0].problem.describe() if solutions else ""
    fig.suptitle(title, fontsize=9)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_tracking(results: Sequence, path: Path | str, titles: Sequence[str] | None = None) -> None:
    """Fig. 9's panels for each run (one row each): q_h vs q; τ_exp vs u_h (with friction
    compensation); τ vs u_h (compensation subtracted).

    ``results``: :class:`~ocp_toolbox.tracking.TrackingResult` s, or their
    :meth:`~ocp_toolbox.tracking.TrackingResult.trace` dicts (as a study stores them)."""
    traces = [r if isinstance(r, dict) else r.trace() for r in results]
    rows = len(traces)
    fig, axes = plt.subplots(rows, 3, figsize=(13, 3.2 * rows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, tr in enumerate(traces):
        t, T = np.asarray(tr["t"]), float(tr["T"])
        n, steps = tr["q"].shape[0], tr["tau"].shape[1]
        steps_t = np.r_[t[:steps], t[steps]]
        for j in range(n):
            col = colors[j % len(colors)]
            axes[i, 0].plot(t, tr["q_ref"][j], "--", color=col, label=f"q_h{j + 1}")
            axes[i, 0].plot(t, tr["q"][j], color=col, lw=0.9, label=f"q{j + 1}")
            for ax, tau, name in ((axes[i, 1], tr["tau_exp"], "τ_exp"),
                                  (axes[i, 2], tr["tau"], "τ")):
                ax.stairs(tau[j], steps_t, baseline=None, color=col, lw=0.9,
                          label=f"{name}{j + 1}")
                if np.size(tr["t_plan"]):
                    ax.plot(tr["t_plan"], tr["u_plan"][j], "--", color=col, label=f"u_h{j + 1}")
        title = titles[i] if titles else f"T = {T:g} s"
        axes[i, 0].set_title(f"{title}: position", fontsize=8)
        axes[i, 1].set_title(f"{title}: torque with friction compensation", fontsize=8)
        axes[i, 2].set_title(f"{title}: torque without friction compensation", fontsize=8)
        axes[i, 0].set_ylabel("q [rad]")
        axes[i, 1].set_ylabel("τ [N m]")
        for ax in axes[i]:
            ax.axvline(T, color="0.6", lw=0.7)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def plot_disturbance_bound(rows: Sequence[dict], path: Path | str, window: float,
                           reach_label: str, T: float) -> None:
    """Section V-B: the measured ultimate bounds (``hold_bound``, ``reach_bound`` of
    :func:`ocp_toolbox.tracking.disturbance_sweep`) against the disturbance bound δ_d."""
    fig, ax = plt.subplots(figsize=(6, 4))
    b = np.array([r["bound"] for r in rows])
    for key, label in (("hold_bound", f"holding: last {window:g} s"),
                       ("reach_bound", reach_label)):
        ax.plot(b, [np.nan if r[key] is None else r[key] for r in rows], "o-", label=label)
    ax.set_xlabel("disturbance bound δ_d [N m]")
    ax.set_ylabel("max ‖x‖₂, x = [q̃; q̃̇]")
    ax.set_title(f"Section V-B: ultimate bound vs δ_d ({rows[0]['shape']}), T = {T:g} s",
                 fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
