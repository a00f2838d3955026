"""Where a CHFE ``ot.solve(...).pi`` call spends its time, at the head-to-head's setting of
``ocp-toolbox bench`` (two_link, T = 1, N = 32, every call right after a collocation call, as
there), and how much of it is compiled or LAPACK work that no Python could avoid.

    python studies/call_breakdown.py [--rounds 200] [--nodes 32]
        # -> results/call_breakdown/breakdown.{md,csv}

Each round calls collocation (N = 10, the head-to-head's), CHFE, collocation again, and CHFE
with timers: wrappers around LAPACK's banded LU and solves (``dgbtrf``, ``dgbtrs``), the
workspace's CasADi residual and Jacobian evaluations, its sparse maps (``csr_into``: the jets,
the band assembly, the step norm's Gram product), the quick Jacobi test of auto
(``HermiteFE.is_minimum``) and the PI (``metrics.pi_only``), each counted only within the timed
CHFE call; the rest of the call is the Python around them (the API, the globalization's
records, the Newton loop, the Solution). Means per call over the rounds; the medians of the
plain and the timed call show what the timers add. "Compiled floor": the call's LAPACK, CasADi
and sparse-map work, the Jacobi test and the PI, i.e. what the call would cost with the Python
around them free (the Jacobi test and the PI hold some Python themselves, so this is an upper
bound of the floor, by their Python share)."""
from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np                                         # noqa: E402
import scipy.linalg.lapack                                 # noqa: E402

import ocp_toolbox as ot                                   # noqa: E402
from ocp_toolbox import metrics                            # noqa: E402
from ocp_toolbox.backends import hermite_fe, hfe_workspace  # noqa: E402
from ocp_toolbox.bench.common import problem, source_revision  # noqa: E402
from ocp_toolbox.io import write_csv, write_text           # noqa: E402
from ocp_toolbox.studies.kinds.common import md_table       # noqa: E402

OUT = ROOT / "results" / "call_breakdown"
#: the parts timed, in the table's order: (key, what it is)
PARTS = (("dgbtrf", "LAPACK banded LU (dgbtrf)"),
         ("dgbtrs", "LAPACK banded solves (dgbtrs)"),
         ("casadi", "CasADi residual and Jacobian evaluations (compiled)"),
         ("sparse", "sparse maps of the workspace (jets, band assembly, step norms)"),
         ("jacobi", "auto's Jacobi test (is_minimum: effort Hessian, banded Cholesky)"),
         ("pi", "the PI (metrics.pi_only)"))


class Timers:
    """Accumulated seconds per part, counted only while ``active``."""

    def __init__(self):
        self.active = False
        self.seconds = dict.fromkeys([k for k, _ in PARTS], 0.0)
        self.calls = dict.fromkeys(self.seconds, 0)

    def wrap(self, key, fun):
        @functools.wraps(fun)
        def timed(*args, **kwargs):
            if not self.active:
                return fun(*args, **kwargs)
            t0 = time.perf_counter()
            try:
                return fun(*args, **kwargs)
            finally:
                self.seconds[key] += time.perf_counter() - t0
                self.calls[key] += 1
        return timed


def install(timers: Timers) -> None:
    """The wrappers (before any solve, so that every workspace gets its evaluators wrapped)."""
    lapack = scipy.linalg.lapack
    lapack.dgbtrf = timers.wrap("dgbtrf", lapack.dgbtrf)
    lapack.dgbtrs = timers.wrap("dgbtrs", lapack.dgbtrs)
    hfe_workspace.csr_into = timers.wrap("sparse", hfe_workspace.csr_into)
    init = hfe_workspace.HFEWorkspace.__init__

    def workspace_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._eval_rj = timers.wrap("casadi", self._eval_rj)
        self._eval_r = timers.wrap("casadi", self._eval_r)
    hfe_workspace.HFEWorkspace.__init__ = workspace_init
    cls = hermite_fe.HermiteFE
    cls.is_minimum = timers.wrap("jacobi", cls.is_minimum)
    metrics.pi_only = timers.wrap("pi", metrics.pi_only)


def measure(rounds: int, nodes: int) -> dict:
    timers = Timers()
    install(timers)
    p = problem("two_link", 1.0)

    def chfe():
        return ot.solve(p, backend="chfe", nodes=nodes).pi

    def collocation():
        return ot.solve(p, backend="collocation", nodes=10).pi
    for _ in range(20):                     # compiled code in use, caches and pools filled
        collocation()
        chfe()
    time.sleep(2.0)                         # the background compilers are done
    for _ in range(5):
        collocation()
        chfe()
    plain, timed, coll = [], [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        collocation()
        coll.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        chfe()
        plain.append(time.perf_counter() - t0)
        collocation()
        timers.active = True
        t0 = time.perf_counter()
        chfe()
        timed.append(time.perf_counter() - t0)
        timers.active = False
    return {"rounds": rounds, "nodes": nodes, "timers": timers,
            "plain": float(np.median(plain)), "timed": float(np.median(timed)),
            "timed_mean": float(np.mean(timed)), "collocation": float(np.median(coll))}


def report(m: dict) -> tuple[list[dict], str]:
    R, mean = m["rounds"], m["timed_mean"]
    rows = []
    for key, what in PARTS:
        s = m["timers"].seconds[key] / R
        rows.append({"part": key, "what": what, "calls_per_solve": m["timers"].calls[key] / R,
                     "us_per_solve": s * 1e6, "share": s / mean})
    parts = sum(r["us_per_solve"] for r in rows) * 1e-6
    newton = sum(r["us_per_solve"] for r in rows
                 if r["part"] in ("dgbtrf", "dgbtrs", "casadi", "sparse")) * 1e-6
    rows.append({"part": "python", "what": "the rest: the Python around them",
                 "calls_per_solve": None, "us_per_solve": (mean - parts) * 1e6,
                 "share": (mean - parts) / mean})
    goal = 0.1 * m["collocation"]
    body = [[r["what"], "" if r["calls_per_solve"] is None else f"{r['calls_per_solve']:.1f}",
             f"{r['us_per_solve']:.0f}", f"{100 * r['share']:.1f} %"] for r in rows]
    text = "\n".join([
        "# Where a CHFE `ot.solve(...).pi` call spends its time", "",
        f"Regenerate: `python studies/call_breakdown.py` (measured at {source_revision()}). "
        f"two_link, T = 1, N = {m['nodes']}, each call right after a collocation call "
        f"(N = 10), {R} rounds; means per call of the timed calls.", "",
        md_table(["part", "calls per solve", "µs per solve", "share"], body), "",
        f"- CHFE call, median: {m['plain'] * 1e3:.3f} ms plain, {m['timed'] * 1e3:.3f} ms with "
        f"the timers (mean {mean * 1e3:.3f} ms); collocation: {m['collocation'] * 1e3:.2f} ms "
        f"(ratio {m['plain'] / m['collocation']:.3f}).",
        f"- The Newton iteration's LAPACK, CasADi and sparse-map calls: {newton * 1e3:.3f} ms, "
        f"{newton / m['collocation']:.3f} of collocation's call.",
        f"- Compiled floor (LAPACK, CasADi, sparse maps, Jacobi test, PI): "
        f"{parts * 1e3:.3f} ms, {parts / m['collocation']:.3f} of collocation's call; the "
        f"head-to-head goal of 0.1 is {goal * 1e3:.3f} ms."])
    return rows, text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=200)
    ap.add_argument("--nodes", type=int, default=32)
    args = ap.parse_args()
    m = measure(args.rounds, args.nodes)
    rows, text = report(m)
    OUT.mkdir(parents=True, exist_ok=True)
    write_csv(OUT / "breakdown.csv", rows)
    write_text(OUT / "breakdown.md", text + "\n")
    print(text)


if __name__ == "__main__":
    main()
