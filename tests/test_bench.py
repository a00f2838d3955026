"""The benchmark: ``ocp-toolbox bench --quick`` runs every family and writes every file, every
target of issues 14, 12 and 13 is in summary.json with its goal, measured value and verdict,
and the head-to-head times what it says it times (no timing assertions: this machine is
shared, and the targets are judged by the full run)."""
import json
import re

import pytest

from ocp_toolbox.cli import main

#: every target the benchmark must report (issue 14 parts 1-5, issue 12's and 13's costs)
TARGET_IDS = {
    "chfe_vs_collocation_repeated", "chfe_vs_collocation_sweep",
    "chfe_vs_rockit_repeated", "chfe_vs_rockit_sweep",
    "chfe_vs_opti_repeated", "chfe_vs_opti_sweep",
    "chfe_vs_scipy_bvp_repeated", "chfe_vs_scipy_bvp_sweep",
    "collocation_vs_opti_repeated", "collocation_vs_opti_sweep", "chfe_exact_loop",
    "metrics_share", "metrics_share_sweep", "linear_scaling", "newton_step_over_bare",
    "ur5_compiled", "ur5_build_empty_cache", "ur5_interpreted",
    "cli_first_call_warm_disk", "cli_first_call_empty_cache",
    "build_cold", "second_solve_rebuilds_nothing",
    "globalization_cost_chfe", "globalization_cost_qhfe",
    *(f"pi_tol_cost_{b}_{tol}" for b in ("chfe", "qhfe", "collocation", "direct-shooting",
                                         "indirect-shooting") for tol in ("1e-06", "1e-08")),
}


def test_bench_quick_writes_every_file_and_reports_every_target(tmp_path, capsys):
    from ocp_toolbox.bench import OUTPUTS
    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    targets = {t["id"]: t for t in summary["targets"]}
    assert set(targets) >= TARGET_IDS
    for t in targets.values():
        assert {"target", "goal", "measured", "met", "detail"} <= t.keys(), t["id"]
        assert t["met"] in (True, False, None)
        if t["met"] is None and t["goal"] != "report":
            assert t["detail"], t["id"]                # why there is no verdict
    # a quick run is not measured at the targets' conditions: it claims no verdict there
    for key in ("linear_scaling", "ur5_compiled", "ur5_build_empty_cache",
                "globalization_cost_chfe", "globalization_cost_qhfe"):
        assert targets[key]["met"] is None and "--quick" in targets[key]["detail"], key
    # the families ran: the head-to-head timed the public call at both timings, with peers
    h2h = (out / "head_to_head.csv").read_text()
    assert "repeated" in h2h and "sweep" in h2h and "(peer)" in h2h and "baseline" in h2h
    assert summary["machine"]["load_1min"].keys() >= {"head_to_head", "head_to_head_sweep"}
    # the commit measured, quoted by summary.md (README's performance table)
    assert summary["source"] and summary["source"] in (out / "summary.md").read_text()
    text = capsys.readouterr().out
    assert "goal" in text and "measured" in text and "load average" in text


def test_target_verdicts():
    from ocp_toolbox.bench.targets import target
    assert target("a", "x", "<= 1", 2.0, 1.0)["met"] is False          # a miss is a miss
    assert target("a", "x", "<= 1", 1.0, 1.0)["met"] is True
    assert target("a", "x", "< 1", 1.0, 1.0, strict=True)["met"] is False
    missing = target("a", "x", "<= 1", None, 1.0)
    assert missing["met"] is None and missing["detail"] == "not measured"
    assert target("a", "x", "<= 1", 0.5, 1.0, valid=False)["met"] is None
    assert target("a", "x", "report", 0.5)["met"] is None


def t_of(targets: list[dict]) -> dict:
    return {x["id"]: x for x in targets}


def test_every_chfe_call_follows_a_collocation_call():
    from ocp_toolbox.bench.endtoend import AFTER_CHFE_LABEL, EXACT_LOOP_LABEL, _order
    labels = ["chfe", "collocation", "a (peer)", "b", EXACT_LOOP_LABEL, AFTER_CHFE_LABEL]
    order = _order(labels)
    for k, label in enumerate(order):
        if label in ("chfe", EXACT_LOOP_LABEL):
            assert order[k - 1] == "collocation"
    assert order[order.index(AFTER_CHFE_LABEL) - 1] == "chfe"
    assert sorted(set(order)) == sorted(labels)


def test_ladder_settings_scale_with_the_horizon():
    from ocp_toolbox.bench.methods import BY_LABEL
    assert BY_LABEL["chfe"].settings(5.0, {"nodes": 25}) == (125, {})
    shooting = BY_LABEL["indirect-shooting"].settings(2.0, {"nodes": 10, "steps": 40})
    assert shooting == (20, {"steps": 80})
    # scipy-bvp's resolution is its tol, on a fixed initial mesh; its start times it alone
    assert BY_LABEL["scipy-bvp (peer)"].settings(5.0, {"tol": 1e-3}) == \
        (50, {"start": "cubic", "tol": 1e-3})
    assert all(m.kind == "peer" for m in BY_LABEL.values() if "(peer)" in m.label)


def test_a_peer_without_its_extra_is_skipped_with_a_message(monkeypatch):
    from ocp_toolbox.backends import rockit_peer
    from ocp_toolbox.bench.methods import BY_LABEL
    from ocp_toolbox.bench.precision import ladders
    monkeypatch.setattr(rockit_peer, "available", lambda: False)
    rows = ladders(True, 1, log=lambda m: None,
                   methods=(BY_LABEL["rockit collocation (peer)"],))
    assert len(rows) == 1 and rows[0]["status"].startswith("skipped")
    assert "ocp-toolbox[peers]" in rows[0]["status"]


@pytest.mark.parametrize("sweep", [False, True])
def test_head_to_head_times_the_fastest_settings_in_alternation(sweep):
    from ocp_toolbox.bench.endtoend import AFTER_CHFE_LABEL, EXACT_LOOP_LABEL, head_to_head, \
        ratios
    from ocp_toolbox.bench.targets import head_to_head_targets
    row = {"problem": "two_link", "T": 1.0, "options": "", "kind": "toolbox"}
    wp = [dict(row, method="chfe", nodes=25, pi_rel_error=5e-7, wall_s=1e-3),
          dict(row, method="chfe", nodes=10, pi_rel_error=2e-5, wall_s=5e-4),
          dict(row, method="collocation", nodes=10, pi_rel_error=3e-7, wall_s=7e-3)]
    hh = head_to_head(wp, quick=True, sweep=sweep)
    by = {r["label"]: r for r in hh}
    assert by["chfe"]["nodes"] == 25                  # the fastest row that reaches 1e-6
    timed = {lb for lb, r in by.items() if "median_wall_s" in r}
    # the CHFE call right after a CHFE call: a context row of the repeated T only
    assert timed == {"chfe", "collocation", EXACT_LOOP_LABEL} | (set() if sweep else
                                                                 {AFTER_CHFE_LABEL})
    # the methods without a setting that reaches 1e-6 say so, and their targets have no value
    assert "no setting" in by["rockit collocation (peer)"]["status"]
    # one collocation call before each CHFE call: twice as many
    assert (by["chfe"]["solves"], by["collocation"]["solves"]) == (3, 6)
    # PI errors against the references (repeated T) or QHFE at every checked T (sweep): the
    # settings picked at T = 1 keep their accuracy over T = 1 ... 1.02
    assert all(by[lb]["converged"] and by[lb]["pi_rel_error"] < 1e-6 for lb in timed)
    assert by[EXACT_LOOP_LABEL]["iterations"] == by["chfe"]["iterations"]
    t = t_of(head_to_head_targets(hh, sweep))
    if not sweep:
        assert t["chfe_after_chfe"]["measured"] == \
            by["chfe"]["median_wall_s"] / by[AFTER_CHFE_LABEL]["median_wall_s"]
    tag = "sweep" if sweep else "repeated"
    ratio = t[f"chfe_vs_collocation_{tag}"]["measured"]
    assert ratio == by["chfe"]["median_wall_s"] / by["collocation"]["median_wall_s"]
    assert ratio == ratios(hh)["collocation"]
    assert t[f"chfe_vs_rockit_{tag}"]["measured"] is None
    assert t[f"chfe_vs_rockit_{tag}"]["met"] is None


def test_the_fastest_setting_is_not_picked_by_timing_noise():
    """Rows within TIMING_NOISE of the least time are not told apart: the fewest nodes wins;
    a row clearly faster wins whatever its nodes; rows missing the accuracy never count."""
    from ocp_toolbox.bench.precision import TIMING_NOISE, fastest
    row = {"problem": "two_link", "T": 1.0, "method": "chfe"}
    wp = [dict(row, nodes=25, pi_rel_error=5e-7, wall_s=1.83e-3),
          dict(row, nodes=40, pi_rel_error=8e-8, wall_s=1.53e-3),
          dict(row, nodes=20, pi_rel_error=1.3e-6, wall_s=1.0e-3)]
    assert fastest(wp, "chfe")["nodes"] == 25
    wp[1]["wall_s"] = 1.83e-3 / (1.0 + TIMING_NOISE) * 0.99      # clearly faster now
    assert fastest(wp, "chfe")["nodes"] == 40
    assert fastest(wp, "chfe", tol=1e-8) is None and fastest(wp, "qhfe") is None


def test_the_source_revision_names_a_commit_or_says_unknown(monkeypatch, tmp_path):
    from ocp_toolbox.bench import common
    rev = common.source_revision()
    assert rev == "unknown" or re.fullmatch(r"[0-9a-f]{7,}( \+ local changes)?", rev), rev
    monkeypatch.setattr(common, "ROOT", tmp_path)          # not a git checkout
    assert common.source_revision() == "unknown"


def test_a_warm_solve_that_ran_the_chain_does_not_meet_the_cost_target():
    """A bench run had the warm-started solve at T = 100 s fail its start and run auto's
    descent (1.9 s): auto / warm was 1.06, "met". Such a ratio is no measurement."""
    from ocp_toolbox.bench.targets import globalization_targets
    row = {"backend": "chfe", "T": 100.0, "N": 4000, "ratio": 1.06, "status": "converged",
           "median_wall_auto_s": 2.04, "median_wall_warm_s": 1.92, "iterations_auto": 17,
           "median_wall_warm_none_s": 0.0216, "ratio_to_warm_none": 94.4, "pairs": 3}
    good, = globalization_targets([row], quick=False)
    bad, = globalization_targets([dict(row, warm_ran_chain=True)], quick=False)
    assert good["met"] is True
    assert bad["met"] is None and "ran auto's chain: no warm solve" in bad["detail"]
