"""The benchmark's figures: work-precision (fixed resolutions and requested tolerances, peers
and the baseline labelled as such) and the scaling in N."""
from __future__ import annotations

import numpy as np

from ..io import save_figure
from .common import fit_slope
from .methods import METHODS

#: line styles per kind of method: the toolbox's backends solid, the peers dashed, the
#: user's own Opti transcription dotted
STYLE = {"toolbox": "o-", "peer": "s--", "baseline": "^:"}


def _color(label: str):
    """One colour per method in every panel (tab10, then tab20's light shades)."""
    import matplotlib
    labels = [m.label for m in METHODS]
    k = labels.index(label) if label in labels else len(labels)
    return matplotlib.colormaps["tab10" if k < 10 else "tab20"](k if k < 10 else 2 * (k - 10) + 1)


def _cases(wp, tol):
    return list(dict.fromkeys([(r["problem"], r["T"]) for r in wp] +
                              [(r["problem"], r["T"]) for r in tol]))


def _ladder_panel(ax, wp, name, T) -> None:
    for label in dict.fromkeys(r["method"] for r in wp):
        rows = [r for r in wp if r["problem"] == name and r["T"] == T and r["method"] == label
                and r.get("pi_rel_error") is not None]
        if rows:
            x = [r["wall_s"] for r in rows]
            y = np.maximum([r["pi_rel_error"] for r in rows], 1e-16)
            ax.loglog(x, y, STYLE[rows[0]["kind"]], ms=3, color=_color(label), label=label)
    ax.set_title(f"{name}, T = {T:g} s: fixed resolutions (ladders)", fontsize=9)
    ax.set_xlabel("wall time of ot.solve(...).pi [s]")
    ax.set_ylabel("relative PI error")


def _tolerance_panel(ax, tol, wp, name, T) -> None:
    """pi_tol solves: time against the requested (open) and the achieved (filled) PI
    tolerance; and scipy-bvp (peer) against its requested residual tolerance (its ladder:
    rockit takes no tolerance, only a resolution)."""
    for label in ("scipy-bvp (peer)", "scipy-bvp, collocation seed (peer)"):
        bvp = [r for r in wp if r["problem"] == name and r["T"] == T and r["method"] == label
               and r.get("wall_s") and r.get("pi_rel_error") is not None]
        if not bvp:
            continue
        tols = [float(r["options"].split("tol=")[1].split()[0]) for r in bvp]
        x, c = [r["wall_s"] for r in bvp], _color(label)
        ax.loglog(x, tols, STYLE["peer"], ms=3, mfc="none", color=c,
                  label=f"{label}: requested residual tol")
        ax.loglog(x, np.maximum([r["pi_rel_error"] for r in bvp], 1e-16), STYLE["peer"], ms=3,
                  color=c, label=f"{label}: achieved PI error")
    for backend in dict.fromkeys(r["backend"] for r in tol):
        rows = [r for r in tol if r["problem"] == name and r["T"] == T
                and r["backend"] == backend and r.get("time_s") is not None]
        if not rows:
            continue
        c = _color(backend)
        ax.loglog([r["time_s"] for r in rows], [r["pi_tol"] for r in rows], "o:", ms=3,
                  mfc="none", color=c, label=f"{backend}: requested")
        ok = [r for r in rows if r.get("achieved") is not None]
        if ok:
            ax.loglog([r["time_s"] for r in ok], np.maximum([r["achieved"] for r in ok], 1e-16),
                      "o-", ms=3, color=c, label=f"{backend}: achieved")
    ax.set_title(f"{name}, T = {T:g} s: requested (open) and achieved (filled) tolerance",
                 fontsize=9)
    ax.set_xlabel("wall time of ot.solve(..., pi_tol=…) [s] (bench.tolerance.work_precision)")
    ax.set_ylabel("tolerance requested / relative PI error achieved")


def work_precision_figure(path, wp: list[dict], tol: list[dict]) -> None:
    """Top row: the ladders of every method (peers dashed, the Opti baseline dotted); bottom
    row: pi_tol solves, time against the requested and the achieved tolerance, with scipy-bvp's
    ladder against its own requested tolerance."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cases = _cases(wp, tol)
    fig, axes = plt.subplots(2, len(cases), figsize=(5.5 * len(cases), 8.5), squeeze=False)
    for k, (name, T) in enumerate(cases):
        _ladder_panel(axes[0][k], wp, name, T)
        _tolerance_panel(axes[1][k], tol, wp, name, T)
        for ax in axes[:, k]:
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def scaling_figure(path, sn: list[dict]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for backend in ("chfe", "qhfe"):
        pts = [(r["N"], r["wall_s"], r["solve_time_s"], r["time_per_iteration_s"]) for r in sn
               if r["backend"] == backend]
        if len(pts) < 2:
            continue
        N, w, t, ti = map(np.array, zip(*pts))
        ax.loglog(N, w, "o-", label=f"{backend} ot.solve().pi (slope {fit_slope(N, w):.2f})")
        ax.loglog(N, t, "d-.", label=f"{backend} solve_time_s (slope {fit_slope(N, t):.2f})")
        ax.loglog(N, ti, "s--", label=f"{backend} per iteration (slope {fit_slope(N, ti):.2f})")
    ax.set_xlabel("N (elements)")
    ax.set_ylabel("time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
