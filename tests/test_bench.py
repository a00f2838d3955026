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
