"""Figures of solutions (matplotlib, no screen needed)."""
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
