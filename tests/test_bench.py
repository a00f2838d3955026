"""Smoke test of the benchmark: it runs and writes its files (no timing assertions)."""
import json

from ocp_toolbox.cli import main


def test_bench_quick_writes_its_files(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    for name in ("work_precision.csv", "scaling_nodes.csv", "newton_limit.csv",
                 "summary.json", "work_precision.png", "scaling_nodes.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert {t["target"] for t in summary["targets"]} >= {
        "second solve in the same process rebuilds nothing"}
    text = capsys.readouterr().out
    assert "goal" in text and "measured" in text


def test_head_to_head_times_the_fastest_settings_in_alternation():
    from ocp_toolbox.bench import head_to_head, targets
    ref = 32.0009123091085      # QHFE N = 200, two_link T = 1 (results/bench/work_precision.csv)
    row = {"problem": "two_link", "T": 1.0, "options": "", "pi_ref": ref}
    wp = [dict(row, backend="chfe", nodes=25, pi_rel_error=5e-7, solve_time_s=1e-3),
          dict(row, backend="chfe", nodes=10, pi_rel_error=2e-5, solve_time_s=5e-4),
          dict(row, backend="collocation", nodes=10, pi_rel_error=3e-7, solve_time_s=7e-3)]
    hh = head_to_head(wp, quick=True)
    by = {r["label"]: r for r in hh}
    assert set(by) == {"chfe", "collocation", "chfe last_step=newton"}
    assert by["chfe"]["nodes"] == 25                  # the fastest row that reaches 1e-6
    assert all(r["converged"] and r["pi_rel_error"] < 1e-6 for r in hh)
    assert (by["chfe"]["solves"], by["collocation"]["solves"]) == (3, 6)   # one before each CHFE
    # the exact loop takes as many steps, the last one exact instead of simplified, same PI
    exact = by["chfe last_step=newton"]
    assert exact["options"] == "last_step=newton"
    assert exact["iterations"] == by["chfe"]["iterations"]
    assert abs(exact["pi_rel_error"] - by["chfe"]["pi_rel_error"]) < 1e-12
    t = {x["target"]: x for x in targets([], {"build_cold_s": 0.1, "build_second_solve_s": 0.0,
                                              "second_solve_reused": True}, hh)}
    ratio = t["CHFE time / collocation time to PI error <= 1e-6 (two_link, T = 1)"]["measured"]
    assert ratio == by["chfe"]["median_solve_time_s"] / by["collocation"]["median_solve_time_s"]
