"""The targets of issues 14, 12 and 13 as ``ocp-toolbox bench`` measures them: each with its
goal, the measured value and whether it is met (None: a report without a goal, or not
measured at the target's conditions; ``detail`` says which and why). A missed target is
reported as missed."""
from __future__ import annotations

from .endtoend import AFTER_CHFE_LABEL, EXACT_LOOP_LABEL, HEAD_TO_HEAD, SWEEP_DT, TOL, \
    ratios


QUICK = "--quick: not the target's conditions"


def target(id: str, text: str, goal: str, measured, limit: float | None = None,
           strict: bool = False, valid: bool = True, detail: str = "",
           why_invalid: str = QUICK) -> dict:
    """One target row: met is ``measured <= limit`` (``<`` if ``strict``), None without a
    limit, without a measurement or when ``valid`` is False (not measured at the target's
    conditions: ``why_invalid``, by default a --quick run)."""
    if measured is None:
        met = None
        detail = detail or "not measured"
    elif limit is None or not valid:
        met = None
    else:
        met = bool(measured < limit if strict else measured <= limit)
    if not valid:
        detail = (detail + "; " if detail else "") + why_invalid
    return {"id": id, "target": text, "goal": goal, "measured": measured, "met": met,
            "detail": detail}


def _row(rows, label) -> dict:
    return next((r for r in rows if r["label"] == label), {})


def _h2h_detail(rows, a: str, b: str) -> str:
    parts = []
    for label in (a, b):
        r = _row(rows, label)
        if "median_wall_s" not in r:
            parts.append(f"{label}: {r.get('status', 'not run')}")
            continue
        err = "n/a" if r.get("pi_rel_error") is None else f"{r['pi_rel_error']:.1e}"
        opts = f" {r['options']}" if r.get("options") else ""
        parts.append(f"{label} N = {r['nodes']}{opts}: {r['median_wall_s'] * 1e3:.3g} ms "
                     f"(PI error {err}, {r['solves']} solves)")
    return "; ".join(parts)


def _accurate(rows, *labels) -> bool:
    """Whether every timed one of ``labels`` met the head-to-head's PI error (a ratio at
    another accuracy is not the target's measure: then there is no verdict)."""
    errs = [_row(rows, lb).get("pi_rel_error") for lb in labels
            if "median_wall_s" in _row(rows, lb)]
    return all(e is not None and e <= TOL for e in errs)


def _versus(id, text, goal, value, limit, rows, a, b) -> dict:
    return target(id, text, goal, value, limit, detail=_h2h_detail(rows, a, b),
                  valid=_accurate(rows, a, b) or value is None,
                  why_invalid="a PI error above 1e-6: not the target's accuracy")


def head_to_head_targets(rows: list[dict], sweep: bool) -> list[dict]:
    """CHFE against tuned collocation (<= 0.1), the best rockit method (<= 0.05), and, as
    reports, the Opti Hermite–Simpson baseline and scipy-bvp."""
    r = ratios(rows)
    where = f"T sweep 1 + {SWEEP_DT:g} k" if sweep else "repeated T = 1"
    tag = "sweep" if sweep else "repeated"
    rock = [lb for lb in HEAD_TO_HEAD if "rockit" in lb and "median_wall_s" in _row(rows, lb)]
    best_rock = min(rock, key=lambda lb: _row(rows, lb)["median_wall_s"]) if rock else \
        "rockit collocation (peer)"
    opti, bvp = HEAD_TO_HEAD[2], "scipy-bvp (peer)"
    out = [
        _versus(f"chfe_vs_collocation_{tag}", f"CHFE / collocation, ot.solve().pi, PI err <= "
                f"1e-6, two_link, {where}", "<= 0.1", r["collocation"], 0.1, rows, "chfe",
                "collocation"),
        _versus(f"chfe_vs_rockit_{tag}", f"CHFE / best rockit method (peer), {where}",
                "<= 0.05", r["best rockit"], 0.05, rows, "chfe", best_rock),
        _versus(f"chfe_vs_opti_{tag}", f"(report) CHFE / Opti Hermite-Simpson baseline, "
                f"{where}", "report", r[opti], None, rows, "chfe", opti),
        _versus(f"chfe_vs_scipy_bvp_{tag}", f"(report) CHFE / scipy-bvp (peer), {where}",
                "report", r[bvp], None, rows, "chfe", bvp),
        _versus(f"collocation_vs_opti_{tag}", f"(report) collocation / Opti Hermite-Simpson, "
                f"{where}", "report", r["collocation / opti"], None, rows, "collocation",
                opti)]
    if not sweep:
        out.append(target("chfe_exact_loop", "(context) CHFE with every step exact "
                          "(last_step = newton) / CHFE", "report", r[EXACT_LOOP_LABEL],
                          detail=_h2h_detail(rows, "chfe", EXACT_LOOP_LABEL)))
        out.append(target("chfe_after_chfe", "(context) CHFE after collocation / CHFE after "
                          "CHFE (what alternating costs)", "report",
                          r[AFTER_CHFE_LABEL],
                          detail=_h2h_detail(rows, "chfe", AFTER_CHFE_LABEL)))
    return out


def metrics_targets(ms: list[dict]) -> list[dict]:
    out = []
    for r in ms:
        sweep = r["T"] == "sweep"
        detail = (f"ot.solve().pi {r['median_wall_with_pi_s'] * 1e3:.3g} ms, without reading "
                  f"the PI {r['median_wall_without_pi_s'] * 1e3:.3g} ms, solve_time_s "
                  f"{r['median_solve_time_s'] * 1e3:.3g} ms ({r['solves']} pairs); the "
                  f"metrics alone: {r['share_metrics']:.2f}")
        out.append(target("metrics_share" + ("_sweep" if sweep else ""),
                          ("(context) " if sweep else "") + "Solution + metrics share of a CHFE "
                          f"ot.solve().pi, N = {r['nodes']}, " + ("T sweep" if sweep else
                                                                  "repeated T"),
                          "<= 0.2" if not sweep else "report", r["share_outside_solve"],
                          None if sweep else 0.2, detail=detail))
    return out


def scaling_targets(ls: dict, nl: list[dict], quick: bool) -> list[dict]:
    valid = (ls["small"], ls["large"]) == (100, 3200)
    out = [target("linear_scaling", f"CHFE end-to-end t({ls['large']}) / t({ls['small']}), "
                  "in alternation", "<= 40", ls["ratio"], 40.0, valid=valid,
                  detail=f"{ls['large_median_wall_s'] * 1e3:.3g} ms against "
                         f"{ls['small_median_wall_s'] * 1e3:.3g} ms ({ls['pairs']} pairs); "
                         f"solve_time_s ratio {ls['solve_time_ratio']:.3g}")]
    chfe = [r for r in nl if r["backend"] == "chfe"]
    big = next((r for r in chfe if r["N"] == 3200), max(chfe, key=lambda r: r["N"],
                                                         default=None))
    if big is not None:
        out.append(target("newton_step_over_bare", f"CHFE Newton step / bare factorization + "
                          f"solve at N = {big['N']}", "<= 3", big["step_over_bare"], 3.0,
                          valid=big["N"] == 3200,
                          detail=f"step {big['newton_step_s'] * 1e3:.3g} ms, banded "
                                 f"{big['factor_solve_banded_s'] * 1e3:.3g} ms"))
    return out


def build_targets(bt: dict) -> list[dict]:
    second = target("second_solve_rebuilds_nothing", "second solve in the same process "
                    "rebuilds nothing [s]", "build 0 s", bt["build_second_solve_s"], 0.0,
                    detail=f"transcription reused: {bt['second_solve_reused']}")
    if not bt["second_solve_reused"]:
        second["met"] = False
    return [target("build_cold", "two_link build time, empty compile cache [s]", "< 1",
                   bt["build_cold_s"], 1.0, strict=True,
                   detail=f"background compile {bt['background_compile_s'] or 0:.3g} s"),
            second]


def first_call_targets(cli: list[dict]) -> list[dict]:
    out = []
    for r in cli:
        if r["mode"] == "import only":
            continue
        key = "cli_first_call_" + ("warm_disk" if "warm" in r["mode"] else "empty_cache")
        out.append(target(key, f"(report) ocp-toolbox solve --json as a process, "
                          f"{r['mode'].split(', ')[1]} [s]", "report", r["median_wall_s"],
                          detail=f"{r['processes']} processes, status {r['status']}; "
                                 f"{r['command']}"))
    return out


def dof_targets(speed: list[dict], quick: bool) -> list[dict]:
    row = next((r for r in speed if r.get("case") == "ur5"), None)
    valid = row is not None and not quick
    if row is None:
        row = speed[-1] if speed else {}
    case = row.get("case", "ur5")
    common = f"{case}, N = {row.get('nodes')}, T = {row.get('T')}: {row.get('status')}"
    return [
        target("ur5_compiled", "UR5 (6 joints) CHFE ot.solve, compiled [s]", "<= 0.05",
               row.get("t_solve_median_s"), 0.05, valid=valid,
               detail=f"{common}; {row.get('repeats')} solves, jit {row.get('jit')}"),
        target("ur5_build_empty_cache", "UR5 first build on an empty cache [s]", "<= 60",
               row.get("t_build_empty_cache_s"), 60.0, valid=valid,
               detail=f"{common}; first solve (interpreted) {_s(row.get('t_first_s'))}, "
                      f"first from the disk cache {_s(row.get('t_first_disk_cache_s'))}"),
        target("ur5_interpreted", "(report) UR5 CHFE ot.solve without a compiler "
               "(OCP_TOOLBOX_JIT=0) [s]", "report", row.get("t_interpreted_median_s"),
               valid=valid, detail=common)]


def _s(x) -> str:
    return "n/a" if x is None else f"{x:.3g} s"


def globalization_targets(rows: list[dict], quick: bool) -> list[dict]:
    out = []
    for r in rows:
        detail = r.get("status", "")
        if "ratio" in r:
            detail = (f"auto {r['median_wall_auto_s']:.3g} s ({r['iterations_auto']} "
                      f"iterations), warm {r['median_wall_warm_s'] * 1e3:.3g} ms, warm with "
                      f"globalization = none {r['median_wall_warm_none_s'] * 1e3:.3g} ms "
                      f"(ratio {r['ratio_to_warm_none']:.3g}); {r['pairs']} pairs, "
                      f"status {r['status']}")
        chain = bool(r.get("warm_ran_chain"))
        out.append(target(f"globalization_cost_{r['backend']}",
                          f"{r['backend'].upper()} auto / warm-started, two_link T = "
                          f"{r['T']:g}, N = {r['N']}", "<= 30", r.get("ratio"), 30.0,
                          valid=not quick and not chain, detail=detail,
                          why_invalid=("the warm solve did not converge from its start and "
                                       "ran auto's chain: no warm solve" if chain else QUICK)))
    return out


def pi_tol_targets(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        if "error" in r:
            detail = f"error: {r['error']}"
        else:
            detail = (f"pi_tol solve {r['time_pi_tol_s'] * 1e3:.3g} ms (levels "
                      f"{r['levels']}, achieved {_e(r['achieved'])}), uniform "
                      f"{r['resolution_key']} = {r['smallest_uniform']} "
                      f"{_ms(r['time_uniform_s'])}")
        out.append(target(f"pi_tol_cost_{r['backend']}_{r['pi_tol']:g}",
                          f"{r['backend']} pi_tol = {r['pi_tol']:g} / smallest uniform N",
                          "<= 3", r.get("ratio"), 3.0, detail=detail))
    return out


def _e(x) -> str:
    return "n/a" if x is None else f"{x:.1e}"


def _ms(x) -> str:
    return "n/a" if x is None else f"{x * 1e3:.3g} ms"


def all_targets(res: dict, quick: bool) -> list[dict]:
    """Every target, from the results of :func:`ocp_toolbox.bench.run`."""
    return (head_to_head_targets(res["head_to_head"], False)
            + head_to_head_targets(res["head_to_head_sweep"], True)
            + metrics_targets(res["metrics_share"])
            + scaling_targets(res["linear_scaling"], res["newton_limit"], quick)
            + dof_targets(res["dof_speed"], quick)
            + first_call_targets(res["first_call"])
            + build_targets(res["build"])
            + globalization_targets(res["globalization_cost"], quick)
            + pi_tol_targets(res["pi_tol_cost"]))


def format_targets(targets: list[dict]) -> str:
    """The table that ``ocp-toolbox bench`` prints: target, goal, measured, met; and each
    target's detail below it."""
    w = max([len(t["target"]) for t in targets] + [6])
    lines = [f"{'target':<{w}} {'goal':<9} {'measured':<10} met"]
    for t in targets:
        m = t["measured"]
        ms = "n/a" if m is None else (f"{m:.3g}" if isinstance(m, float) else str(m))
        met = {True: "yes", False: "NO", None: "n/a"}[t["met"]]
        lines.append(f"{t['target']:<{w}} {t['goal']:<9} {ms:<10} {met}")
        if t.get("detail"):
            lines.append(f"    {t['detail']}")
    return "\n".join(lines)
