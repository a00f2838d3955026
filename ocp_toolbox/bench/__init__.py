"""Benchmarks: what a user pays for a solve, against tuned baselines and peers, and the targets
of issues 14, 12 and 13.

Run ``ocp-toolbox bench [--quick] [--repeats R] [--out results/bench]`` or ``python -m
ocp_toolbox.bench``. Most of a full run goes to the ladders, then to the fresh processes of
the n-DOF speed (the 6-joint UR5's C build on an empty cache among them) and to the
globalization costs at T = 100 s; ``summary.json`` records the wall time of every family
(``family_wall_s``), the load average around it (``machine``) and the commit measured
(``source``: :func:`~.common.source_revision`), and ``summary.md`` the total and the commit.
``--quick`` runs every family on small problems with one repeat (``tests/test_bench.py``); its
figures are not the targets' and its targets have no verdict
where they are not measured at the targets' conditions.

What is timed
    The headline figures are the wall time of the call a user makes and of what the user
    reads: ``ot.solve(problem, ...)`` and its ``.pi`` (the metrics are computed on first
    access, so ``ot.solve(...).pi`` is timed), and ``ocp-toolbox solve FILE --json`` as a
    process for the first call. ``Solution.solve_time_s`` (the backend's solve alone) and the
    Newton-step parts are breakdowns. Every timed call follows an untimed warm-up (the
    transcription built, the background compilers finished, one solve with the compiled
    code). Every ratio is measured side by side in one run, in alternation, call for call, and
    medians are reported: the machine may be shared, and its 1-minute load average at the start
    and end of each family is recorded (``summary.json``, ``machine``).

Families and outputs (written atomically into ``--out``; each is a function of a submodule)
* ``work_precision.csv`` (:func:`~.precision.ladders`): every method on ladders of fixed
  resolutions, on two_link T = 1 and 5 s and one_link T = 1 s: the toolbox's five backends,
  the peers ``rockit`` (collocation and multiple shooting) and ``scipy-bvp`` (resolution: its
  ``tol``), and a competent user's CasADi Opti Hermite–Simpson transcription
  (:class:`ocp_toolbox.baselines.OptiHermiteSimpson`, the baseline), column ``kind``
  (toolbox, peer, baseline). PI errors against ``results/references.csv``.
* ``work_precision_tol.csv`` (:func:`~.precision.tolerances`): pi_tol = 1e-4 … 1e-10 solves
  of every toolbox backend (:func:`ocp_toolbox.bench.tolerance.work_precision`): time
  against the requested and the achieved tolerance. ``work_precision.png``: both, peers
  dashed, the baseline dotted.
* ``head_to_head.csv`` (:func:`~.endtoend.head_to_head`): the fastest ladder setting of CHFE,
  collocation, the Opti baseline, each rockit method and scipy-bvp that reaches a PI error of
  1e-6 on two_link, T = 1, timed in alternation (41 rounds; each CHFE call follows a
  collocation call), at a repeated T = 1 (``timing = repeated``) and in a sweep with
  T = 1 + 0.001 k in round k (``timing = sweep``); plus CHFE with every step exact as context.
* ``metrics_share.csv`` (:func:`~.endtoend.metrics_share`): CHFE at N = 25, the call with and
  without reading the PI, in alternation (101 pairs), repeated T and sweep.
* ``scaling_nodes.csv`` / ``.png`` (:func:`~.scaling.scaling_nodes`): CHFE and QHFE at
  N = 50 … 6400, end to end, solve time and time per Newton iteration, with log-log slopes;
  the linearity target t(3200) / t(100) is timed apart in alternation (21 pairs;
  ``summary.json``, ``linear_scaling``).
* ``newton_limit.csv`` (:func:`~.scaling.newton_limit`): one Newton step beside the banded and
  sparse factorization and solve of its matrix alone.
* ``first_call.csv`` (:func:`~.firstcall.cli_first_call`): ``ocp-toolbox solve --json`` as a
  process with the compile cache filled and empty, and the bare ``import ocp_toolbox``.
* ``scaling_dof.csv`` (:func:`~.firstcall.dof_speed`, ``studies/dof_scaling.py``'s ``speed``):
  one_link, two_link, ur5_arm3 and the 6-joint UR5, N = 60, T = 1, each in fresh processes:
  compiled, first build on an empty cache, first solve from the disk cache, interpreted.
* ``globalization_cost.csv`` (:func:`~.costs.globalization_cost`, issue 12): at T = 100 s, a
  default (``globalization = "auto"``) CHFE solve at N = 4000 and QHFE at N = 2000 against
  the same call warm-started from the converged solution.
* ``pi_tol_cost.csv`` (:func:`~.costs.pi_tol_costs`, issue 13): a pi_tol = 1e-6 and 1e-8 solve
  of every toolbox backend against a solve at the smallest uniform resolution meeting it.
* ``summary.json`` / ``summary.md``: every target (:mod:`~.targets`) with its goal, the
  measured value and whether it is met, and the breakdowns above.

The full run regenerates every file of ``results/bench/`` and the figures that README.md's
performance table quotes.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

#: the files :func:`run` writes into ``--out`` (``ocp-toolbox bench`` checks them first)
OUTPUTS = ("work_precision.csv", "work_precision_tol.csv", "work_precision.png",
           "head_to_head.csv", "metrics_share.csv", "scaling_nodes.csv", "scaling_nodes.png",
           "newton_limit.csv", "first_call.csv", "scaling_dof.csv", "globalization_cost.csv",
           "pi_tol_cost.csv", "summary.json", "summary.md")


def _measure(quick: bool, repeats: int, load, log) -> dict:
    """Every family, in an order that puts the cold measurements first and the fresh
    processes that compile the UR5 last."""
    from . import costs, endtoend, firstcall, precision, scaling
    res = {}
    steps = (
        ("build", "build times", lambda: firstcall.build_times()),
        ("first_call", "ocp-toolbox solve as a process",
         lambda: firstcall.cli_first_call(quick)),
        ("work_precision", "work-precision ladders (peers and baseline included)",
         lambda: precision.ladders(quick, repeats, log)),
        ("work_precision_tol", "work-precision at requested tolerances",
         lambda: precision.tolerances(quick, repeats)),
        ("head_to_head", "head to head at PI error <= 1e-6, repeated T",
         lambda: endtoend.head_to_head(res["work_precision"], quick)),
        ("head_to_head_sweep", "head to head at PI error <= 1e-6, T sweep",
         lambda: endtoend.head_to_head(res["work_precision"], quick, sweep=True)),
        ("metrics_share", "the Solution and its metrics in a CHFE call",
         lambda: endtoend.metrics_share(quick)),
        ("linear_scaling", "CHFE t(3200) / t(100) in alternation",
         lambda: endtoend.linear_scaling(quick)),
        ("scaling_nodes", "scaling in N", lambda: scaling.scaling_nodes(quick, repeats)),
        ("newton_limit", "Newton step against bare factorization",
         lambda: scaling.newton_limit(quick, repeats)),
        ("globalization_cost", "issue 12: globalization cost at T = 100 s",
         lambda: costs.globalization_cost(quick)),
        ("pi_tol_cost", "issue 13: pi_tol cost", lambda: costs.pi_tol_costs(quick)),
        ("dof_speed", "n-DOF speed in fresh processes (UR5)",
         lambda: firstcall.dof_speed(quick)),
    )
    for key, text, fn in steps:
        log(f"{text} ...")
        with load.family(key):
            res[key] = fn()
    return res


def _write(out: Path, res: dict, summary: dict) -> None:
    from ..io import write_csv, write_json, write_text
    from .figures import scaling_figure, work_precision_figure
    h2h = [dict(r, timing="repeated") for r in res["head_to_head"]] + \
          [dict(r, timing="sweep") for r in res["head_to_head_sweep"]]
    for name, rows in (("work_precision", res["work_precision"]),
                       ("work_precision_tol", res["work_precision_tol"]),
                       ("head_to_head", h2h), ("metrics_share", res["metrics_share"]),
                       ("scaling_nodes", res["scaling_nodes"]),
                       ("newton_limit", res["newton_limit"]),
                       ("first_call", res["first_call"]), ("scaling_dof", res["dof_speed"]),
                       ("globalization_cost", res["globalization_cost"]),
                       ("pi_tol_cost", res["pi_tol_cost"])):
        write_csv(out / f"{name}.csv", rows)
    work_precision_figure(out / "work_precision.png", res["work_precision"],
                          res["work_precision_tol"])
    scaling_figure(out / "scaling_nodes.png", res["scaling_nodes"])
    write_json(out / "summary.json", summary)
    write_text(out / "summary.md", summary_markdown(summary))


def run(out: Path, quick: bool = False, repeats: int | None = None, log=print) -> dict:
    """Run every family (module docstring), write the outputs into ``out``; the summary."""
    from .common import Load, fit_slope, source_revision
    from .endtoend import ratios
    from .precision import speedups
    from .targets import all_targets
    repeats = repeats or (1 if quick else 5)
    out, load, t0 = Path(out), Load(), time.perf_counter()
    res = _measure(quick, repeats, load, log)
    sn = res["scaling_nodes"]
    slopes = {b: {k: fit_slope([r["N"] for r in sn if r["backend"] == b],
                               [r[k] for r in sn if r["backend"] == b])
                  for k in ("wall_s", "solve_time_s")} for b in ("chfe", "qhfe")}
    summary = {"quick": quick, "repeats": repeats,
               "machine": {**load.record(), "python": sys.version.split()[0]},
               "source": source_revision(),
               "targets": all_targets(res, quick), "build": res["build"],
               "head_to_head": res["head_to_head"],
               "head_to_head_sweep": res["head_to_head_sweep"],
               "ratios": {"repeated": ratios(res["head_to_head"]),
                          "sweep": ratios(res["head_to_head_sweep"])},
               "metrics_share": res["metrics_share"], "linear_scaling": res["linear_scaling"],
               "node_slopes": slopes, "node_range": [min(r["N"] for r in sn),
                                                     max(r["N"] for r in sn)],
               "speedup_over_collocation": speedups(res["work_precision"]),
               "first_call": res["first_call"], "dof_speed": res["dof_speed"],
               "globalization_cost": res["globalization_cost"],
               "pi_tol_cost": res["pi_tol_cost"],
               "skipped": sorted({r["status"] for r in res["work_precision"]
                                  if str(r.get("status", "")).startswith("skipped")}),
               "wall_time_s": None}
    summary["wall_time_s"] = time.perf_counter() - t0
    _write(out, res, summary)
    return summary


def format_summary(summary: dict) -> str:
    """The targets table and the context lines that ``ocp-toolbox bench`` prints."""
    from .targets import format_targets
    m = summary["machine"]
    lines = [format_targets(summary["targets"]), "",
             "machine: {} CPUs; 1-minute load average before/after each family: {}".format(
                 m["cpus"], ", ".join(f"{k} {a:.2f}/{b:.2f}"
                                      for k, (a, b) in m["load_1min"].items()))]
    lines += [f"peer {s}" for s in summary.get("skipped", [])]
    lo, hi = summary["node_range"]
    lines.append(f"log-log slope in N ({lo} ... {hi}), end to end / solve_time_s: " + ", ".join(
        f"{b} {s['wall_s']:.2f} / {s['solve_time_s']:.2f}"
        for b, s in summary["node_slopes"].items()))
    for b, sp in summary.get("speedup_over_collocation", {}).items():
        lines.append(f"{b}: collocation wall time / {b} wall time to PI error " + ", ".join(
            f"{tol}: {'n/a' if v is None else f'{v:.3g}'}" for tol, v in sp.items())
            + " (two_link, T = 1, ladders)")
    for r in summary["first_call"]:
        if r["mode"] == "import only":
            lines.append(f"python -c 'import ocp_toolbox' as a process: median "
                         f"{r['median_wall_s']:.3g} s ({r['processes']} processes)")
    lines.append(f"bench wall time: {summary['wall_time_s']:.0f} s (" + ", ".join(
        f"{k} {v:.0f} s" for k, v in m.get("family_wall_s", {}).items()) + ")")
    return "\n".join(lines)


def summary_markdown(summary: dict) -> str:
    flag = " --quick" if summary["quick"] else ""
    source = summary.get("source")
    at = f" at commit {source}" if source else ""
    return (f"Measured by `ocp-toolbox bench{flag}`{at} ({summary['repeats']} repeats, medians; "
            f"{summary['machine']['cpus']} CPUs). Each target: goal, measured value, met "
            "(n/a: a report without a goal, or not measured at the target's conditions; the "
            "line below says why).\n\n```\n" + format_summary(summary) + "\n```\n")


def add_arguments(p) -> None:
    p.add_argument("--quick", action="store_true",
                   help="every family on small problems, one repeat (a smoke test)")
    p.add_argument("--out", default="results/bench", help="output directory")
    p.add_argument("--repeats", type=int, help="timing repeats (median); default 5, quick 1")


def run_args(args) -> int:
    summary = run(Path(args.out), quick=args.quick, repeats=args.repeats,
                  log=lambda m: print(m, file=sys.stderr, flush=True))
    print(format_summary(summary))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ocp_toolbox.bench",
                                description=__doc__.split("\n")[0])
    add_arguments(p)
    return run_args(p.parse_args(argv))


__all__ = ["OUTPUTS", "add_arguments", "format_summary", "main", "run", "run_args"]
