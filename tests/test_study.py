"""The study runner: resumable, --fresh, failures and exceptions recorded, atomic outputs, bad
study files -> exit 2 naming file and key, executors (serial, processes, dask)."""
import csv
import json
import textwrap

import pytest

import ocp_toolbox as ot

from ocp_toolbox.cli import main
from ocp_toolbox.studies import load_study, run_study
from ocp_toolbox.studies.executors import SerialExecutor
from ocp_toolbox.studies.results import COLUMNS, flag_extremals

REQUIRED = ["problem", "backend", "T", "nodes", "start", "status", "converged", "pi", "f_m",
            "f_c", "iterations", "solve_time_s"]


def study_file(tmp_path, body, name="tiny"):
    from conftest import PROBLEMS
    text = textwrap.dedent(body).replace("@PROBLEMS@", str(PROBLEMS).replace("\\", "/"))
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


# two_link at 20 elements per second: T = 1 s converges cold in 5 steps, T = 7 s does not
# (the perturbation iterates blow up: diverged, ~0.1 s), so the study has a success and a
# failure and runs in ~1 s.
TINY = """
    name = "tiny"
    backends = ["chfe"]
    starts = ["cold"]
    [options.chfe]
    globalization = "none"      # the paper's single Newton iteration (auto solves T = 7)
    [[problem]]
    file = "@PROBLEMS@/two_link.toml"
    T = [1.0, 7.0]
    nodes = { per_second = 20, min = 20 }
"""


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_runner_records_failures_writes_outputs_and_resumes(tmp_path, capsys):
    spec = study_file(tmp_path, TINY)
    out = tmp_path / "res"
    assert main(["study", str(spec), "--out", str(out), "--jobs", "1", "-q"]) == 0
    d = out / "tiny"
    rows = read_csv(d / "cases.csv")
    with open(d / "cases.csv") as fh:
        header = fh.readline().strip().split(",")
    assert header[:len(REQUIRED)] == REQUIRED
    assert [r["status"] for r in rows] == ["converged", "diverged"]
    ok, bad = rows
    assert ok["converged"] == "true" and abs(float(ok["pi"]) / 32.0009123 - 1) < 1e-4
    assert bad["converged"] == "false" and bad["pi"] == "" and "diverged" in bad["message"]
    summary = json.loads((d / "summary.json").read_text())
    assert summary["cases"] == 2 and summary["status_counts"] == {"converged": 1,
                                                                   "diverged": 1}
    assert (d / "pi_vs_T.png").stat().st_size > 1000 and (d / "table.md").is_file()
    assert not [p for p in d.iterdir() if p.name.startswith(".")]      # no temporary files
    before = (d / "cases.csv").read_text()
    capsys.readouterr()
    # rerun: everything is reused, nothing recomputed, same table
    res = run_study(spec, out=out, jobs=1, progress=False)
    assert (res.run, res.reused) == (0, 2)
    assert (d / "cases.csv").read_text() == before
    # --fresh recomputes everything
    res = run_study(spec, out=out, jobs=1, fresh=True, progress=False)
    assert (res.run, res.reused) == (2, 0)
    # a longer sweep reuses the cases already done (ids are stable) and runs only the new one
    spec.write_text(spec.read_text().replace("T = [1.0, 7.0]", "T = [1.0, 2.0, 7.0]"))
    res = run_study(spec, out=out, jobs=1, progress=False)
    assert (res.run, res.reused) == (1, 2)


def test_exception_in_a_case_is_recorded_and_the_study_goes_on(tmp_path, monkeypatch, capsys):
    from ocp_toolbox.studies import worker
    spec = study_file(tmp_path, TINY.replace('["chfe"]', '["chfe", "qhfe"]'))
    real = worker._solve

    def boom(case, T, start):
        if case.backend == "qhfe":
            raise RuntimeError("injected failure")
        return real(case, T, start)
    monkeypatch.setattr(worker, "_solve", boom)
    code = main(["study", str(spec), "--out", str(tmp_path / "res"), "--jobs", "1", "-q"])
    assert code == 1                       # an error (exception) makes the exit status 1
    rows = read_csv(tmp_path / "res" / "tiny" / "cases.csv")
    by = {(r["backend"], r["T"]): r for r in rows}
    assert by["chfe", "1.0"]["status"] == "converged"
    assert by["qhfe", "1.0"]["status"] == "error"
    assert "RuntimeError: injected failure" in by["qhfe", "1.0"]["message"]
    # errors are retried on the next run (they are not results)
    monkeypatch.setattr(worker, "_solve", real)
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    assert res.run == 2 and res.errors == 0


class _DyingExecutor(SerialExecutor):
    """Every task's worker 'dies' (as a BrokenProcessPool would report)."""

    def wait(self):
        key, _, _ = self._queue.popleft()
        return [(key, RuntimeError("worker process died"))]


def test_worker_failure_is_recorded_as_error(tmp_path):
    spec = study_file(tmp_path, TINY)
    res = run_study(spec, out=tmp_path / "res", executor=_DyingExecutor(), progress=False)
    assert [r["status"] for r in res.rows] == ["error", "error"]
    assert all("worker failed: RuntimeError: worker process died" in r["message"]
               for r in res.rows)


class _InterruptedExecutor(SerialExecutor):
    """Runs the first task, then the study is interrupted (Ctrl-C)."""

    calls = 0

    def wait(self):
        self.calls += 1
        if self.calls > 1:
            raise KeyboardInterrupt
        return super().wait()


def test_interrupted_study_keeps_finished_cases_and_resumes(tmp_path):
    spec = study_file(tmp_path, TINY)
    out = tmp_path / "res"
    with pytest.raises(KeyboardInterrupt):
        run_study(spec, out=out, executor=_InterruptedExecutor(), progress=False)
    rows = read_csv(out / "tiny" / "cases.csv")
    assert len(rows) == 1                     # the finished task was written (atomically)
    assert not [p for p in (out / "tiny").iterdir() if p.name.startswith(".")]
    res = run_study(spec, out=out, jobs=1, progress=False)
    assert (res.run, res.reused) == (1, 1)


def test_known_optional_backend_is_unavailable_and_retried(tmp_path, capsys, monkeypatch):
    """A backend the toolbox knows but whose extra is not installed: its cases are
    'unavailable', with the pip install that brings it, and computed once it is there."""
    from ocp_toolbox.studies import fields
    monkeypatch.setitem(fields.OPTIONAL_BACKENDS, "not-yet", "peers")
    spec = study_file(tmp_path, TINY.replace('["chfe"]', '["chfe", "not-yet"]'))
    assert main(["study", str(spec), "--out", str(tmp_path / "res"), "--jobs", "1", "-q"]) == 0
    assert "pip install 'ocp-toolbox[peers]'" in capsys.readouterr().err
    rows = read_csv(tmp_path / "res" / "tiny" / "cases.csv")
    assert [r["status"] for r in rows if r["backend"] == "not-yet"] == ["unavailable"] * 2
    assert all("[peers]" in r["message"] for r in rows if r["backend"] == "not-yet")
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    assert res.reused == 2 and res.run == 0     # unavailable rows are re-derived, not reused
    assert sum(1 for r in res.rows if r["status"] == "unavailable") == 2


def test_continuation_halves_failed_steps_and_warm_start_adds_its_source(tmp_path):
    # A 1 s continuation step of two_link from T = 1 to 2 fails; halving gets there.
    spec = study_file(tmp_path, """
        name = "warm"
        backends = ["qhfe"]
        starts = ["continuation", "warm:chfe"]
        [options.qhfe]
        globalization = "none"      # the paper's iteration, whose 1 s step fails
        [continuation]
        min_step = 0.05
        [[problem]]
        file = "@PROBLEMS@/two_link.toml"
        T = [1.0, 2.0]
        nodes = { per_second = 20, min = 20 }
    """)
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    by = {(r["backend"], r["start"], r["T"]): r for r in res.rows}
    cont = by["qhfe", "continuation", 2.0]
    assert cont["converged"] and cont["substeps"] >= 1 and cont["reached_T"] == 2.0
    assert cont["start_from"] == "T=1 (continuation)"
    src = by["chfe", "cold", 2.0]
    assert src["role"] == "warm-source" and src["converged"]
    warm = by["qhfe", "warm:chfe", 2.0]
    assert warm["converged"] and warm["iterations"] < by["qhfe", "continuation", 1.0][
        "iterations"] + 2
    assert abs(warm["pi"] / cont["pi"] - 1) < 1e-9 and warm["extremal"] == "min"
    # interrupted after the source finished: the rerun takes the source's cached start data
    from ocp_toolbox.studies.results import read_cases, write_cases
    from ocp_toolbox.studies.runner import plan
    d = tmp_path / "res" / "warm"
    cache = d / "starts"
    assert (cache / ".gitignore").is_file() and (cache / f"{src['case_id']}.npz").is_file()
    path = d / "cases.csv"
    kept = [r for r in read_cases(path) if r["case_id"] != warm["case_id"]]
    write_cases(path, kept)
    pl = plan(load_study(spec), read_cases(path), d)
    assert [[c.case_id for c in t.cases] for t in pl.tasks] == [[warm["case_id"]]]
    assert pl.cached[src["case_id"]] is not None
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    again = next(r for r in res.rows if r["case_id"] == warm["case_id"])
    assert res.run == 1 and abs(again["pi"] / warm["pi"] - 1) < 1e-12


def test_stop_after_failures_skips_the_rest_of_a_series(tmp_path):
    spec = study_file(tmp_path, TINY.replace('T = [1.0, 7.0]', 'T = [1.0, 7.0, 8.0, 9.0]')
                      .replace('starts = ["cold"]', 'starts = ["cold"]\nstop_after_failures = 2'))
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    assert [r["status"] for r in res.rows] == ["converged", "diverged", "diverged", "skipped"]
    assert "2 consecutive failures" in res.rows[-1]["message"]


def test_process_pool_gives_the_serial_results(tmp_path):
    spec = study_file(tmp_path, TINY.replace('["chfe"]', '["chfe", "qhfe"]'))
    serial = run_study(spec, out=tmp_path / "a", jobs=1, progress=False)
    pool = run_study(spec, out=tmp_path / "b", jobs=2, progress=False)
    assert pool.spec.run_info["workers"] == 2
    key = lambda rows: [(r["case_id"], r["status"], r["pi"]) for r in rows]
    assert key(serial.rows) == key(pool.rows)


def test_dask_executor(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = study_file(tmp_path, TINY)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = run_study(spec, out=tmp_path / "res", scheduler=cluster.scheduler_address,
                        progress=False)
    assert [r["status"] for r in res.rows] == ["converged", "diverged"]
    assert json.loads((tmp_path / "res" / "tiny" / "summary.json").read_text())[
        "executor"] == "dask"


def test_extremal_flag():
    rows = [{"problem": "p", "T": 5.0, "qT": None, "converged": True, "pi": 5.0},
            {"problem": "p", "T": 5.0, "qT": None, "converged": True, "pi": 5.0 * 1.0004},
            {"problem": "p", "T": 5.0, "qT": None, "converged": True, "pi": 5.0 * 1.02},
            {"problem": "p", "T": 5.0, "qT": None, "converged": False, "pi": None},
            {"problem": "p", "T": 6.0, "qT": None, "converged": True, "pi": 9.0}]
    flag_extremals(rows, 1e-3)
    assert [r["extremal"] for r in rows] == ["min", "min", "non-min", "", "min"]
    assert abs(rows[2]["pi_excess"] - 0.02) < 1e-12 and rows[3]["pi_excess"] is None


def test_case_ids_are_stable_and_follow_their_starts(tmp_path):
    body = TINY.replace('starts = ["cold"]', 'starts = ["cold", "continuation"]')
    a = {(c.start, c.T): c.case_id for c in load_study(study_file(tmp_path, body)).cases()}
    b = {(c.start, c.T): c.case_id for c in load_study(study_file(tmp_path, body)).cases()}
    assert a == b
    c = {(c.start, c.T): c.case_id for c in load_study(study_file(
        tmp_path, body.replace("T = [1.0, 7.0]", "T = [2.0, 7.0]"))).cases()}
    assert c["cold", 7.0] == a["cold", 7.0]                  # cold: independent of the sweep
    assert c["continuation", 7.0] != a["continuation", 7.0]  # continuation: another path


def test_convergence_and_period_kinds(tmp_path):
    conv = study_file(tmp_path, """
        name = "conv"
        kind = "convergence"
        backends = ["chfe"]
        [reference]
        backend = "qhfe"
        nodes = 200
        [[problem]]
        file = "@PROBLEMS@/one_link.toml"
        nodes = [10, 20, 40]
    """, "conv")
    res = run_study(conv, out=tmp_path / "res", jobs=1, progress=False)
    assert res.run > 0
    fit = json.loads(
        (tmp_path / "res" / "conv" / "summary.json").read_text())["analysis"]["one_link/chfe"]
    assert abs(fit["rates"]["q"] - 4) < 0.25 and abs(fit["rates"]["f_m"] - 2) < 0.25
    assert (tmp_path / "res" / "conv" / "convergence.png").is_file()
    per = study_file(tmp_path, """
        name = "per"
        kind = "period"
        backends = ["chfe"]
        [[problem]]
        file = "@PROBLEMS@/pendulum.toml"
        nodes = [50, 100]
    """, "per")
    res = run_study(per, out=tmp_path / "res", jobs=1, progress=False)
    exact = res.rows[0]["period_exact"]
    assert abs(exact - 2.0607891710026305) < 1e-13      # 4/omega K(sin^2(pi/12))
    assert abs(res.rows[1]["period_error"]) < 1e-7       # CHFE N = 100: 1.3e-8


BAD = {
    # edit of a good study file: (old, new, key expected in the message, words expected)
    "unknown top key": ('starts = ["cold"]', 'starts = ["cold"]\nbackend = "chfe"', "[backend]",
                        "unknown key"),
    "unknown problem key": ("T = [1.0, 7.0]", "T = [1.0, 7.0]\nhorizon = 3", "[problem[0].horizon]",
                            "unknown key"),
    "bad start": ('["cold"]', '["hot"]', "[starts[0]]", "warm:BACKEND"),
    "range without step": ("T = [1.0, 7.0]", "T = { start = 1, stop = 3 }",
                           "[problem[0].T.step]", "missing key"),
    "T not positive": ("T = [1.0, 7.0]", "T = [0.0]", "[problem[0].T]", "T > 0"),
    "problem not found": ("two_link.toml", "nope.toml", "[problem[0].file]", "not found"),
    "nodes rule": ("per_second = 20", "per_secnd = 20", "[problem[0].nodes.per_secnd]",
                   "unknown key"),
    "bad kind": ('name = "tiny"', 'name = "tiny"\nkind = "plot"', "[kind]", "expected one of"),
    "bad option": ('globalization = "none"', 'globalization = "none"\ntol = -1',
                   "[options.chfe.tol]", "> 0"),
    "no problems": ("[[problem]]", "[[problemz]]", "[problemz]", "unknown key"),
    "warm with nodes sweep": ('starts = ["cold"]', 'starts = ["warm:qhfe"]',
                              "[problem[0].nodes]", "not a sweep"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_study_file_exit_2_names_file_and_key(tmp_path, capsys, case):
    old, new, key, words = BAD[case]
    body = TINY
    if case == "warm with nodes sweep":
        body = body.replace("nodes = { per_second = 20, min = 20 }",
                            "nodes = [10, 20]")
    assert old in body
    spec = study_file(tmp_path, body.replace(old, new))
    code = main(["study", str(spec), "--out", str(tmp_path / "res"), "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert str(spec) in err and key in err and words in err, err
    assert not (tmp_path / "res").exists()          # nothing ran, nothing was written


def test_results_readme_tables_are_generated():
    """Every table of results/README.md is a copy of a committed table.md (ocp-toolbox report)."""
    from conftest import ROOT
    from ocp_toolbox.studies import report
    readme = ROOT / "results" / "README.md"
    if not readme.is_file():
        pytest.skip("no results/README.md")
    assert report.blocks(readme), "results/README.md has no generated blocks"
    assert report.stale_blocks(readme) == [], "run: ocp-toolbox report"


def test_top_readme_summary_is_generated():
    """README.md's results and benchmark summaries are the generated files, and
    results/highlights.md is what `ocp-toolbox report` makes of the committed summaries."""
    from conftest import ROOT
    from ocp_toolbox.studies import highlights, report
    readme = ROOT / "README.md"
    assert {highlights.PATH, "results/bench/summary.md"} <= set(report.blocks(readme))
    assert (ROOT / highlights.PATH).read_text(encoding="utf-8") == highlights.render(ROOT), \
        "run: ocp-toolbox report --readme README.md"
    assert report.stale_blocks(readme) == [], "run: ocp-toolbox report --readme README.md"


def test_report_copies_tables_into_blocks(tmp_path, capsys):
    (tmp_path / "results" / "s").mkdir(parents=True)
    table = tmp_path / "results" / "s" / "table.md"
    table.write_text("| a |\n|---|\n| 1 |\n")
    readme = tmp_path / "results" / "README.md"
    readme.write_text("intro\n<!-- BEGIN results/s/table.md -->\nold\n"
                      "<!-- END results/s/table.md -->\nend\n")
    assert main(["report", "--readme", str(readme), "--check"]) == 1
    assert main(["report", "--readme", str(readme)]) == 0
    assert readme.read_text() == ("intro\n<!-- BEGIN results/s/table.md -->\n| a |\n|---|\n"
                                  "| 1 |\n<!-- END results/s/table.md -->\nend\n")
    assert main(["report", "--readme", str(readme), "--check"]) == 0
    table.write_text("| a |\n|---|\n| 2 |\n")
    assert main(["report", "--readme", str(readme), "--check"]) == 1
    capsys.readouterr()


def test_columns_start_with_the_documented_ones():
    assert [c for c, _ in COLUMNS][:len(REQUIRED)] == REQUIRED


def test_study_command_runs_a_tracking_study(tmp_path, capsys):
    """The closed-loop kinds are kinds of the one runner: cases.csv, summary.json, resume, and
    their own tables (bound.csv: the committed one; the plan is converged to ‖Δq‖ < 1e-10 and
    the loop integrated at 1e-10, and the most sensitive entry, the δ_d = 0 residual of 1e-6
    rad, moves by 1e-9 relative when the plan's Newton iterates change at roundoff)."""
    from conftest import ROOT
    from ocp_toolbox.cli import main
    code = main(["study", str(ROOT / "studies" / "disturbance.toml"), "--out", str(tmp_path),
                 "--jobs", "1", "-q"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "7 cases (7 run, 0 reused): 7 converged" in out
    d = tmp_path / "disturbance"
    committed = read_csv(ROOT / "results" / "disturbance" / "bound.csv")
    ours = read_csv(d / "bound.csv")
    assert [list(r) for r in ours] == [list(r) for r in committed]
    for a, b in zip(ours, committed):
        assert a["shape"] == b["shape"] and a["status"] == b["status"]
        for k in ("bound", "hold_bound", "reach_bound", "max_tracking_error", "final_error"):
            assert float(a[k]) == pytest.approx(float(b[k]), rel=1e-6, abs=1e-12), k
    assert len(read_csv(d / "cases.csv")) == 7 and (d / "bound.png").is_file()
    res = run_study(ROOT / "studies" / "disturbance.toml", out=tmp_path, jobs=1,
                    progress=False)
    assert (res.run, res.reused) == (0, 7)


def test_committed_results_are_complete():
    """Each committed cases.csv holds the rows its summary.json counts, with the same statuses.

    cases.csv is rewritten after every finished case (resume), so an interrupted regeneration
    leaves a partial table beside an older summary; this catches committing one."""
    import collections
    import csv
    import json
    from conftest import ROOT
    checked = 0
    for summary_path in sorted((ROOT / "results").glob("*/summary.json")):
        summary = json.loads(summary_path.read_text())
        cases = summary_path.parent / "cases.csv"
        if "cases" not in summary or not cases.is_file():
            continue
        with open(cases, newline="") as f:
            rows = list(csv.DictReader(f))
        assert len(rows) == summary["cases"], f"{cases}: {len(rows)} rows, summary counts " \
                                              f"{summary['cases']}"
        counts = collections.Counter(r["status"] for r in rows)
        assert dict(counts) == summary["status_counts"], cases
        checked += 1
    if checked == 0:
        pytest.skip("no committed study results")


def test_study_problems_follow_their_urdf_content(tmp_path):
    """The problems of a study are cached by content, the robot's URDF included: an edited
    URDF is read again (and its cases get other ids), an unchanged one is not."""
    import shutil
    from conftest import PROBLEMS
    from ocp_toolbox.studies import problems
    (tmp_path / "problems").mkdir()
    (tmp_path / "robots").mkdir()
    shutil.copy(PROBLEMS / "two_link_urdf.toml", tmp_path / "problems")
    urdf = tmp_path / "robots" / "two_link_arm.urdf"
    shutil.copy(PROBLEMS.parent / "robots" / "two_link_arm.urdf", urdf)
    file = tmp_path / "problems" / "two_link_urdf.toml"
    a = problems.load(file, {})
    assert problems.load(file, {}) is a
    text = urdf.read_text()
    assert 'mass value="' in text
    urdf.write_text(text.replace('mass value="', 'mass value="1', 1))
    b = problems.load(file, {})
    assert b is not a and b.model.key != a.model.key
    assert problems.problem_hash(file, {}, b) != problems.problem_hash(file, {}, a)


def test_a_new_kind_is_one_class(tmp_path, monkeypatch):
    """A study kind is one class (columns, validate, measure, report) and one registry line:
    the loader, the expansion, the worker, the resume and cases.csv need no change."""
    import numpy as np
    from ocp_toolbox.io import write_text
    from ocp_toolbox.studies import kinds
    from ocp_toolbox.studies.kinds.base import StudyKind
    from ocp_toolbox.studies.kinds.common import md_table
    from ocp_toolbox.validate import as_int

    class PeakTorque(StudyKind):
        name = "peak_torque"
        summary = "max |u| of every converged case: table.md"
        columns = (("u_peak", "float"),)
        analysis_keys = ("points",)

        @classmethod
        def validate(cls, spec, analysis, paper):
            spec.analysis = {"points": as_int(analysis.get("points", 101), str(spec.source),
                                              "analysis.points", minimum=2)}
            spec.paper = {}

        @classmethod
        def measure(cls, case, sol, ref, analysis):
            if not sol.converged:
                return {}
            t = np.linspace(0.0, sol.T, analysis["points"])
            return {"u_peak": float(np.max(np.abs(sol.u(t))))}

        @classmethod
        def report(cls, spec, rows, outdir, samples_dir):
            write_text(outdir / "table.md", md_table(["T", "max |u|"],
                                                     [[r["T"], r["u_peak"]] for r in rows]))
            return {"peaks": [r["u_peak"] for r in rows]}

    monkeypatch.setitem(kinds.KINDS, "peak_torque", PeakTorque)
    spec = study_file(tmp_path, TINY.replace('name = "tiny"', 'name = "tiny"\nkind = '
                                             '"peak_torque"') + "[analysis]\npoints = 201\n")
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    rows = read_csv(tmp_path / "res" / "tiny" / "cases.csv")
    assert float(rows[0]["u_peak"]) > 0 and rows[1]["u_peak"] == ""     # the failed case
    assert json.loads((tmp_path / "res" / "tiny" / "summary.json").read_text())[
        "analysis"]["peaks"][0] == res.rows[0]["u_peak"]
    assert run_study(spec, out=tmp_path / "res", jobs=1, progress=False).reused == 2


def test_a_backend_variant_is_its_own_row(tmp_path):
    """``NAME@TAG`` runs backend NAME with the options of [options."NAME@TAG"]: here the paper's
    single iteration beside the default globalization, on the same T."""
    spec = study_file(tmp_path, """
        name = "variants"
        backends = ["chfe", "chfe@paper"]
        starts = ["cold"]
        [options."chfe@paper"]
        globalization = "none"
        [[problem]]
        file = "@PROBLEMS@/two_link.toml"
        T = [7.0]
        nodes = { per_second = 20, min = 20 }
    """)
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    by = {r["backend"]: r for r in res.rows}
    assert set(by) == {"chfe", "chfe@paper"}
    assert by["chfe"]["converged"] and by["chfe"]["minimality"] == "local-minimum"
    assert not by["chfe@paper"]["converged"] and by["chfe@paper"]["status"] == "diverged"


def test_an_option_can_grow_with_T(tmp_path):
    """[options.B] key = {per_second, min, max} gives each case max(min, ceil(per_second·T)),
    at most max; a NAME@TAG label inherits the rule unless it sets the option itself, and the
    tables say the rule."""
    from ocp_toolbox.studies.kinds.common import nodes_text
    spec = load_study(study_file(tmp_path, """
        name = "rules"
        backends = ["indirect-shooting", "indirect-shooting@a", "indirect-shooting@b"]
        starts = ["cold"]
        [options.indirect-shooting]
        steps = { per_second = 100, min = 1000, max = 4000 }
        [options."indirect-shooting@b"]
        steps = 500
        [[problem]]
        file = "@PROBLEMS@/two_link.toml"
        T = [1.0, 30.0, 50.0]
    """))
    steps = {(c.backend, c.T): json.loads(c.options)["steps"] for c in spec.cases()}
    assert [steps["indirect-shooting", T] for T in (1.0, 30.0, 50.0)] == [1000, 3000, 4000]
    assert [steps["indirect-shooting@a", T] for T in (1.0, 30.0, 50.0)] == [1000, 3000, 4000]
    assert {steps["indirect-shooting@b", T] for T in (1.0, 30.0, 50.0)} == {500}
    text = nodes_text(spec, spec.problems[0])
    assert "indirect-shooting: the backend's default, steps = max(1000, ceil(100·T)), at most " \
        "4000;" in text and text.endswith("indirect-shooting@b: the backend's default")


@pytest.mark.parametrize("rule, key, words", [
    ("{ min = 10 }", "[options.indirect-shooting.steps.per_second]", "missing key"),
    ("{ per_second = 10, mni = 1 }", "[options.indirect-shooting.steps.mni]", "unknown key"),
    ("{ per_second = 10, max = 1e12 }", "[options.indirect-shooting.steps.max]", "integer"),
])
def test_a_bad_option_rule_names_its_key(tmp_path, rule, key, words):
    spec = study_file(tmp_path, TINY.replace('backends = ["chfe"]',
                                             'backends = ["indirect-shooting"]')
                      .replace("[options.chfe]\n    globalization",
                               f"[options.indirect-shooting]\n    steps = {rule}\n    "
                               f"globalization"))
    with pytest.raises(ot.ConfigError) as err:
        load_study(spec)
    assert key in str(err.value) and words in str(err.value)


def test_an_unknown_variant_base_is_refused(tmp_path):
    spec = study_file(tmp_path, TINY.replace('backends = ["chfe"]', 'backends = ["chfee@x"]'))
    with pytest.raises(ot.InputError, match="unknown backend 'chfee'"):
        load_study(spec)


def test_a_renamed_label_relabels_the_reused_rows(tmp_path):
    """The label is no part of a case id: after renaming it, the reused rows kept the old one
    and the tables, which select rows by label, came out empty."""
    text = TINY.replace('file = "@PROBLEMS@/two_link.toml"',
                        'file = "@PROBLEMS@/two_link.toml"\n    label = "first"')
    out = tmp_path / "res"
    assert main(["study", str(study_file(tmp_path, text)), "--out", str(out), "--jobs", "1",
                 "-q"]) == 0
    renamed = study_file(tmp_path, text.replace('"first"', '"second"'))
    assert main(["study", str(renamed), "--out", str(out), "--jobs", "1", "-q"]) == 0
    rows = read_csv(out / "tiny" / "cases.csv")
    assert {r["group"] for r in rows} == {"second"}
    assert "32.00" in (out / "tiny" / "table.md").read_text()


def test_files_that_share_a_problem_name_are_not_compared(tmp_path):
    """Two [[problem]] entries whose files both call their problem one_link, one arm heavier:
    the heavier arm's PI was flagged "another local minimum, 2.17x the lowest"."""
    from conftest import PROBLEMS
    heavy = tmp_path / "heavy"
    heavy.mkdir()
    text = (PROBLEMS / "one_link.toml").read_text()
    assert "inertia = 1.384" in text
    (heavy / "one_link.toml").write_text(text.replace("inertia = 1.384", "inertia = 3.0"))
    body = f"""
        name = "pair"
        backends = ["chfe"]
        starts = ["cold"]
        [[problem]]
        file = "{(PROBLEMS / 'one_link.toml').as_posix()}"
        label = "light"
        T = [1.0]
        nodes = 30
        [[problem]]
        file = "{(heavy / 'one_link.toml').as_posix()}"
        label = "heavy"
        T = [1.0]
        nodes = 30
    """
    out = tmp_path / "res"
    assert main(["study", str(study_file(tmp_path, body, "pair")), "--out", str(out), "--jobs",
                 "1", "-q"]) == 0
    rows = read_csv(out / "pair" / "cases.csv")
    assert len({r["pi"] for r in rows}) == 2 and [r["extremal"] for r in rows] == ["min", "min"]


@pytest.mark.parametrize("axis, labels", [
    ("nodes = [8, 16]", ["N = 8", "N = 16"]),
    ("nodes = 12\n    qT = [[1.0, 1.0], [0.6, 0.9]]", ["q(T) = (1, 1)", "q(T) = (0.6, 0.9)"]),
    ("pi_tol = [1e-4, 1e-6]", ["pi_tol = 0.0001", "pi_tol = 1e-06"]),
])
def test_every_swept_axis_has_its_own_series_in_the_reports(tmp_path, axis, labels):
    """A sweep entry with a list of nodes, of q(T) or of pi_tol has one series per value in
    table.md, summary.json and the figure; the tables took the first row of each T (and
    summary.json the last), so all but one value of the axis were hidden."""
    spec = study_file(tmp_path, f"""
        name = "axes"
        kind = "sweep"
        backends = ["chfe"]
        starts = ["cold"]
        [[problem]]
        file = "@PROBLEMS@/two_link.toml"
        T = [1.0, 1.5]
        {axis}
    """)
    res = run_study(spec, out=tmp_path / "res", jobs=1, progress=False)
    assert len(res.rows) == 4 and all(r["converged"] for r in res.rows)
    table = (res.outdir / "table.md").read_text()
    pis = json.loads((res.outdir / "summary.json").read_text())["analysis"]["two_link"]["pi"]
    assert sorted(pis) == sorted(f"chfe/cold ({v})" for v in labels)
    for v in labels:
        assert f"chfe cold ({v})" in table
        assert f"| cold ({v}) |" in table                 # its limit row
    for T in ("1", "1.5"):                               # each value's own PI at each T
        got = sorted(series[T] for series in pis.values())
        want = sorted(r["pi"] for r in res.rows if abs(r["T"] - float(T)) < 1e-9)
        assert got == want and got[0] != got[1]


def test_two_entries_that_pose_the_same_problem_each_have_their_rows(tmp_path):
    """Two [[problem]] entries of one file with different labels (and T sweeps that overlap
    at T = 1): their common case was one row, with the first label, and the second entry's
    table lacked it."""
    body = """
        name = "twice"
        kind = "sweep"
        backends = ["chfe"]
        starts = ["cold"]
        [[problem]]
        file = "@PROBLEMS@/two_link.toml"
        label = "short"
        T = [1.0]
        nodes = 20
        [[problem]]
        file = "@PROBLEMS@/two_link.toml"
        label = "long"
        T = [1.0, 1.5]
        nodes = 20
    """
    res = run_study(study_file(tmp_path, body, "twice"), out=tmp_path / "res", jobs=1,
                    progress=False)
    by_group = {g: sorted(r["T"] for r in res.rows if r["group"] == g) for g in
                ("short", "long")}
    assert by_group == {"short": [1.0], "long": [1.0, 1.5]}
    pis = json.loads((res.outdir / "summary.json").read_text())["analysis"]
    assert pis["short"]["pi"]["chfe/cold"]["1"] == pis["long"]["pi"]["chfe/cold"]["1"]
