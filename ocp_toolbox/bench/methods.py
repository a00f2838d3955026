"""The methods the benchmark times: the toolbox's backends, the peers (labelled as such) and a
competent user's own Opti transcription (the baseline), each as the one public call a user
makes, and the ladders of resolutions on which their work-precision curves are measured.

A method's timed call is the whole user-facing call and what the user reads:
``ocp_toolbox.solve(problem, ...)`` and its ``.pi`` (the metrics are computed on first access),
or :meth:`ocp_toolbox.baselines.OptiHermiteSimpson.solve` (whose PI is the NLP's cost).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from .common import Outcome, wait_compiled

#: CHFE/QHFE/collocation/direct-shooting: nodes per second of horizon, coarse to fine, in
#: steps of about 1.25, so that "the fastest run reaching an accuracy" is resolved equally
#: finely for every method
_FINE = (4, 5, 6, 8, 10, 13, 16, 20, 25, 32, 40, 50, 64, 80)


@dataclass(frozen=True)
class Method:
    """One timed method.

    ``ladder``: its rungs, coarse to fine; a rung is a dict of settings, of which the keys in
    ``per_second`` are multiplied by T (and rounded, at least 1) and ``nodes`` is the
    resolution (``fixed_nodes`` if the rung has none). ``options`` are given to every call.
    ``quick``: the indices of the rungs ``--quick`` runs (around the PI error of 1e-6 on
    two_link, T = 1, so that the quick head-to-head has something to time)."""

    label: str
    backend: str | None                 # None: the Opti Hermite–Simpson baseline
    ladder: tuple
    options: dict = field(default_factory=dict)
    per_second: tuple = ("nodes",)
    fixed_nodes: int | None = None
    peer: bool = False
    baseline: bool = False
    quick: tuple = ()

    @property
    def kind(self) -> str:
        return "peer" if self.peer else ("baseline" if self.baseline else "toolbox")

    def rungs(self, quick: bool) -> list[dict]:
        if not quick:
            return [dict(r) for r in self.ladder]
        return [dict(self.ladder[i]) for i in self.quick]

    def settings(self, T: float, rung: dict) -> tuple[int, dict]:
        """(nodes, options) of ``rung`` at horizon ``T``."""
        rung = dict(rung)
        for key in self.per_second:
            if key in rung:
                rung[key] = max(1, int(round(rung[key] * T)))
        nodes = rung.pop("nodes", self.fixed_nodes)
        return nodes, {**self.options, **rung}

    def skip_reason(self) -> str | None:
        """Why this method cannot run here (a peer whose extra is not installed), or None."""
        if self.backend == "rockit":
            from ..backends.rockit_peer import EXTRA, available
            if not available():
                return (f"skipped: rockit is not installed (the [{EXTRA}] extra: pip install "
                        f"'ocp-toolbox[{EXTRA}]')")
        return None

    def caller(self, problem, nodes: int, opts: dict) -> Callable:
        """The timed call ``call(p) -> Outcome`` for problems ``p`` of ``problem``'s model,
        after an untimed warm-up: transcription built, background compilers finished, one
        solve with the compiled code (what a user who solves repeatedly pays per call)."""
        if self.backend is None:
            from ..baselines import OptiHermiteSimpson
            opti = OptiHermiteSimpson(problem, nodes)

            def call(p=problem):
                d = opti.solve(p)
                return Outcome(d["pi"] is not None, d["pi"], d["iterations"],
                               d["return_status"], d["wall_time_s"])
        else:
            from ..api import solve
            backend = self.backend

            def call(p=problem):
                sol = solve(p, backend=backend, nodes=nodes, **opts)
                pi = sol.pi                       # what the user reads: the metrics
                return Outcome(sol.converged, pi, sol.niter, sol.status_name, sol.solve_time_s)
        call(problem)
        if self.backend is not None:
            wait_compiled(problem, self.backend, nodes, opts)
        call(problem)
        return call


def _nodes(values) -> tuple:
    return tuple({"nodes": v} for v in values)


TOOLBOX = (
    Method("chfe", "chfe", _nodes((10, 13, 16, 20, 25, 32, 40, 50, 64, 80, 100, 128, 160, 200,
                                   256, 320)), quick=(2, 4)),
    Method("qhfe", "qhfe", _nodes(_FINE), quick=(1, 3)),
    Method("collocation", "collocation", _nodes(_FINE), quick=(3, 4)),
    Method("direct-shooting", "direct-shooting", _nodes(_FINE[2:] + (100,)), quick=(3, 4)),
    # indirect shooting's accuracy is set by its RK4 steps; its output samples (nodes), through
    # which the metrics see the solution, grow with them so they do not limit the PI
    Method("indirect-shooting", "indirect-shooting",
           tuple({"nodes": k // 4, "steps": k} for k in (20, 40, 80, 160, 320, 640)),
           per_second=("nodes", "steps"), quick=(1, 2)),
)
BASELINES = (
    Method("opti hermite-simpson (baseline)", None, _nodes((8, 10, 13, 16, 20, 25, 32, 40, 50,
                                                            64, 80)),
           baseline=True, quick=(6, 7)),
)
_BVP_TOLS = tuple({"tol": t} for t in (1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7,
                                       1e-8))
PEERS = (
    # control_order = 1 (the peer's default): O(h^4) PI, see ocp_toolbox.backends.rockit_peer
    Method("rockit collocation (peer)", "rockit", _nodes((8, 10, 13, 16, 20, 25, 32, 40)),
           options={"method": "collocation"}, peer=True, quick=(4, 5)),
    Method("rockit multiple-shooting (peer)", "rockit", _nodes((16, 20, 25, 32, 40, 50, 64, 80)),
           options={"method": "multiple-shooting"}, peer=True, quick=(5, 6)),
    # resolution: solve_bvp's residual tol on a 50-interval initial mesh; start = "cubic" times
    # solve_bvp alone (the default start, a collocation solve, would add its time)
    Method("scipy-bvp (peer)", "scipy-bvp", _BVP_TOLS, options={"start": "cubic"},
           per_second=(), fixed_nodes=50, peer=True, quick=(3, 4)),
    # the same with its default start, a collocation solve (counted in its time): from the
    # cubic, solve_bvp does not converge on two_link at T = 5 s (ocp_toolbox.backends.scipy_bvp)
    Method("scipy-bvp, collocation seed (peer)", "scipy-bvp", _BVP_TOLS, per_second=(),
           fixed_nodes=50, peer=True, quick=(4,)),
)
METHODS = TOOLBOX + BASELINES + PEERS
BY_LABEL = {m.label: m for m in METHODS}
