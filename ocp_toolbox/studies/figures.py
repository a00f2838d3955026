"""Figures of studies (matplotlib, Agg; written atomically through :func:`ocp_toolbox.io.save_figure`).

Conventions shared by the figures: one colour per backend (in the study's backend order), one
marker per start strategy (cold ●, continuation ▲, warm ■/◆/…); a converged case on a
non-minimal extremal is drawn as a large ★ in its backend's colour; a case that did not
converge is an × in a strip below the data, one row of the strip per series, so that failures
are never hidden.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

from ..io import save_figure  # noqa: E402
from .kinds.common import series_name  # noqa: E402

_COLORS = plt.get_cmap("tab10").colors
_WARM_MARKERS = ("s", "D", "P", "X", "v", "h")


def backend_color(backend: str, backends: Sequence[str]) -> tuple:
    i = list(backends).index(backend) if backend in backends else len(backends)
    return _COLORS[i % len(_COLORS)]


def start_marker(start: str, starts: Sequence[str]) -> str:
    if start == "cold":
        return "o"
    if start == "continuation":
        return "^"
    warm = [s for s in starts if s.startswith("warm:")]
    i = warm.index(start) if start in warm else 0
    return _WARM_MARKERS[i % len(_WARM_MARKERS)]


#: markers of the second, third, ... series of one backend and start (a swept q(T), nodes list
#: or pi_tol: ``split``)
_VARIANT_MARKERS = ("^", "v", "D", "P", "X", "<", ">")


def _series(rows, backends, starts, label=None, split=None):
    """(backend, start, variant label, variant index) -> rows sorted by T, in the study's
    order; ``split(label, rows, backend, start)`` -> [(variant label, rows)] separates the
    series of an entry that sweeps more than T
    (:func:`~ocp_toolbox.studies.kinds.common.series_of`)."""
    out = {}
    for b in backends:
        for s in starts:
            if split is not None:
                parts = split(label, rows, b, s)
            else:
                parts = [("", sorted((r for r in rows if r["backend"] == b and r["start"] == s),
                                     key=lambda r: r["T"]))]
            for j, (v, sel) in enumerate(parts):
                if sel:
                    out[(b, s, v, j)] = sel
    return out


def pi_vs_T(panels: list[tuple[str, list[dict]]], path: Path | str, backends, starts,
            paper_points: dict | None = None, log_y: bool = True, split=None) -> None:
    """PI against T, one panel per problem (Fig. 4); one legend below the panels, so that it
    covers no data. ``split``: see :func:`_series`."""
    paper_points = paper_points or {}
    fig, axes = plt.subplots(1, len(panels), figsize=(6.8 * len(panels), 5.6), squeeze=False)
    legend: dict[str, object] = {}
    for ax, (label, rows) in zip(axes[0], panels):
        series = _series(rows, backends, starts, label, split)
        conv = [r["pi"] for r in rows if r["converged"] and r.get("pi")]
        lo = min(conv) if conv else 1.0
        hi = max(conv) if conv else 10.0
        Ts = sorted({r["T"] for r in rows})
        dT = min(np.diff(Ts)) if len(Ts) > 1 else 1.0
        strip = 0            # rows of the "not converged" strip, one per series that needs one
        for k, ((b, s, v, j), sel) in enumerate(series.items()):
            color, marker = backend_color(b, backends), start_marker(s, starts)
            if j:
                marker = _VARIANT_MARKERS[(j - 1) % len(_VARIANT_MARKERS)]
            off = (k - (len(series) - 1) / 2) * 0.08 * dT     # keeps coincident markers apart
            ok = [r for r in sel if r["converged"] and r["extremal"] == "min"]
            nonmin = [r for r in sel if r["converged"] and r["extremal"] == "non-min"]
            bad = [r for r in sel if not r["converged"] and r["status"] not in
                   ("unavailable", "skipped")]
            skipped = [r for r in sel if r["status"] == "skipped"]
            h, = ax.plot([r["T"] + off for r in ok], [r["pi"] for r in ok], marker=marker,
                         color=color, ls="none", ms=6, mfc=color if s == "cold" else "none")
            legend.setdefault(series_name(b, s, v, ", "), h)
            if nonmin:
                ax.plot([r["T"] + off for r in nonmin], [r["pi"] for r in nonmin], marker="*",
                        color=color, mec="k", mew=0.6, ls="none", ms=13, zorder=5)
            if bad or skipped:
                y = (lo / 2.2 / 1.35 ** strip) if log_y else lo - 0.06 * (hi - lo) * (strip + 1)
                strip += 1
                ax.plot([r["T"] + off for r in bad], [y] * len(bad), marker="x", color=color,
                        ls="none", ms=6, mew=1.5)
                ax.plot([r["T"] + off for r in skipped], [y] * len(skipped), marker="_",
                        color=color, ls="none", ms=7, mew=1.5)
                ax.annotate(series_name(b, s, v, ", "), (1.0, y),
                            xycoords=("axes fraction", "data"),
                            xytext=(3, 0), textcoords="offset points", fontsize=6,
                            color=color, va="center", annotation_clip=False)
        pts = paper_points.get(label, [])
        if pts:
            h, = ax.plot([p["T"] for p in pts], [p["pi"] for p in pts], "k+", ms=11, mew=1.5,
                         zorder=6)
            legend.setdefault("paper (printed values)", h)
        if log_y:
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
            ax.yaxis.set_minor_formatter(FuncFormatter(
                lambda y, _: f"{y:g}" if f"{y:.1e}"[0] in "25" else ""))
            if strip:
                ax.axhline(lo / 1.6, color="0.7", lw=0.8)
                ax.axhspan(lo / 2.2 / 1.35 ** (strip - 0.5), lo / 1.6, color="0.95", zorder=0)
                ax.text(Ts[0] if Ts else 0, lo / 1.75, "not converged", fontsize=7,
                        va="top", color="0.3")
        ax.set_xlabel("T [s]")
        ax.set_ylabel("PI = ∫ ½ uᵀM⁻¹u dt")
        ax.set_title(label, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    legend["non-minimal extremal"] = Line2D([], [], marker="*", color="0.5", mec="k", ls="none",
                                            ms=12)
    legend["not converged"] = Line2D([], [], marker="x", color="0.3", ls="none", ms=7)
    legend["skipped (its start failed)"] = Line2D([], [], marker="_", color="0.3", ls="none",
                                                  ms=7, mew=1.5)
    fig.legend(list(legend.values()), list(legend.keys()), loc="lower center", fontsize=7,
               ncol=min(5, len(legend)), frameon=False)
    rows_of_legend = math.ceil(len(legend) / min(5, len(legend)))
    fig.tight_layout(rect=(0, 0.035 * rows_of_legend + 0.02, 1, 1))
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def outcome_map(panels: list[tuple[str, list[dict]]], path: Path | str, backends, starts,
                split=None) -> None:
    """Which case converged where: one row per (backend, start) series, T along x (stiffness
    study). ``split``: see :func:`_series`."""
    nrow = max(1, max(len(_series(rows, backends, starts, label, split))
                      for label, rows in panels))
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 0.45 * nrow + 1.6),
                             squeeze=False)
    for ax, (label, rows) in zip(axes[:, 0], panels):
        series = _series(rows, backends, starts, label, split)
        names = []
        for k, ((b, s, v, _), sel) in enumerate(series.items()):
            color = backend_color(b, backends)
            names.append(series_name(b, s, v, ", "))
            for r in sel:
                if r["status"] == "unavailable":
                    ax.plot(r["T"], k, marker=".", color="0.75", ls="none")
                elif r["converged"] and r["extremal"] == "min":
                    ax.plot(r["T"], k, marker="o", color=color, ls="none", ms=6)
                elif r["converged"]:
                    ax.plot(r["T"], k, marker="*", color=color, mec="k", ls="none", ms=11)
                elif r["status"] == "skipped":
                    ax.plot(r["T"], k, marker="_", color=color, ls="none", ms=8)
                else:
                    ax.plot(r["T"], k, marker="x", color=color, ls="none", ms=7, mew=1.5)
                if r.get("reached_T") and not r["converged"] and r["status"] != "skipped":
                    ax.annotate(f"stalled at {r['reached_T']:.3g} s", (r["T"], k),
                                textcoords="offset points", xytext=(4, 4), fontsize=6)
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.set_ylim(-0.7, max(len(names), 1) - 0.3)
        Ts = sorted({r["T"] for r in rows})
        if Ts and Ts[-1] / Ts[0] > 20:
            ax.set_xscale("log")
        ax.set_xlabel("T [s]")
        ax.set_title(f"{label}: ● minimum  ★ non-minimal extremal  × not converged  "
                     f"– skipped (continuation stopped)  · backend not installed", fontsize=8)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def error_panels(panels: list[tuple[str, dict, dict]], path: Path | str, ylabel: str) -> None:
    """log–log error against h, one panel per (problem, backend) (Fig. 6).

    ``panels``: (title, {quantity: (h list, err list, used-in-fit mask)}, {quantity: rate})."""
    n = len(panels)
    ncol = min(n, 3) or 1
    nrow = max(1, math.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.8 * nrow), squeeze=False)
    for ax, (title, data, rates) in zip(axes.ravel(), panels):
        for j, (q, (h, e, used)) in enumerate(data.items()):
            h, e, used = np.asarray(h), np.asarray(e), np.asarray(used, dtype=bool)
            c = _COLORS[j % len(_COLORS)]
            rate = rates.get(q)
            lab = f"{q}: h^{rate:.2f}" if rate is not None and math.isfinite(rate) else q
            ax.loglog(h, e, "-", color=c, lw=0.8)
            ax.loglog(h[used], e[used], "o", color=c, label=lab)
            if (~used).any():
                ax.loglog(h[~used], e[~used], "o", mfc="none", color=c)
        ax.set_title(title, fontsize=9)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        hs = sorted({x for (hh, _, _) in data.values() for x in hh})
        if hs:
            ax.set_xticks(hs)
        ax.set_xlabel("h = T/N [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def trajectories(curves: list[tuple[str, dict]], path: Path | str, joint_names) -> None:
    """q_i(t) and u_i(t) for several horizons (Fig. 5): panels (q1, u1), (q2, u2), ..."""
    n = len(joint_names)
    fig, axes = plt.subplots(n, 2, figsize=(11, 3.2 * n), squeeze=False)
    for k, (label, s) in enumerate(curves):
        c = _COLORS[k % len(_COLORS)]
        for i in range(n):
            axes[i, 0].plot(s["t"], s["q"][i], color=c, label=label)
            axes[i, 1].plot(s["t"], s["u"][i], color=c, label=label)
    for i, name in enumerate(joint_names):
        extra = "" if name == f"q{i + 1}" else f" ({name})"
        axes[i, 0].set_ylabel(f"q{i + 1}{extra} [rad]")
        axes[i, 1].set_ylabel(f"u{i + 1} [N m]")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
