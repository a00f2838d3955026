"""SIGINT and SIGTERM during `ocp-toolbox study`, in a real subprocess with real signals.

The study is a collocation sweep of two_link whose solves take 0.1-1 s each, so that cases are in
flight when the signal comes. The child runs in its own session, so that "no process left
behind" is checked on its whole process group (workers and multiprocessing's resource tracker
inherit it); a terminal's Ctrl-C reaches the whole group, which os.killpg reproduces.
"""
import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from conftest import PROBLEMS, ROOT

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

STUDY = """
    name = "slow"
    backends = ["collocation"]
    starts = ["cold"]
    [[problem]]
    file = "@PROBLEMS@/two_link.toml"
    T = { start = 4.0, stop = 7.0, step = 0.5 }
    nodes = { per_second = 30, min = 60 }
"""
# what a resumed and a fresh run must share, row for row (timings differ)
SAME = ("case_id", "problem", "backend", "T", "nodes", "start", "status", "converged", "pi",
        "f_m", "f_c", "iterations", "extremal", "pi_excess", "boundary_error", "message")


def _study(tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text(textwrap.dedent(STUDY).replace("@PROBLEMS@", PROBLEMS.as_posix()))
    return path


def _rows(path):
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _start(study, out, jobs=2):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "ocp_toolbox.cli", "study", str(study),
                             "--out", str(out), "--jobs", str(jobs), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)


def _wait_for_rows(proc, csv_path, n, timeout=90.0):
    """Until ``n`` cases are done (cases.csv is rewritten after each)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if len([r for r in _rows(csv_path) if r["status"] == "converged"]) >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    pytest.fail("the study did not get going")


def _group_gone(pgid, timeout=10.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def _interrupt(tmp_path, send, jobs=2):
    study, out = _study(tmp_path), tmp_path / "out"
    proc = _start(study, out, jobs)
    csv_path = out / "slow" / "cases.csv"
    try:
        _wait_for_rows(proc, csv_path, 2)
        send(proc)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    gone = _group_gone(proc.pid)
    if not gone:
        os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, stderr, gone, study, out, csv_path


def _ctrl_c_twice(proc, delay=1.0):
    os.killpg(proc.pid, signal.SIGINT)      # what a terminal's Ctrl-C does
    time.sleep(delay)
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:              # already gone: the first one was enough
        pass


def test_ctrl_c_twice_saves_rows_leaves_nothing_and_resumes_to_the_fresh_result(tmp_path):
    code, stderr, gone, study, out, csv_path = _interrupt(tmp_path, _ctrl_c_twice)
    assert code == 130, stderr
    assert "Traceback" not in stderr, stderr
    saved = _rows(csv_path)
    assert f"interrupted: {len(saved)} cases saved, rerun to resume" in stderr, stderr
    assert 2 <= len(saved) < 7
    assert gone, "a worker or the resource tracker outlived the study"
    assert not [p for p in (out / "slow").iterdir() if p.name.startswith(".")]  # no temp files
    # the rerun computes only the rest and gives the rows of a fresh run
    from ocp_toolbox.studies import run_study
    res = run_study(study, out=out, jobs=1, progress=False)
    assert (res.run, res.reused) == (7 - len(saved), len(saved))
    fresh = run_study(study, out=tmp_path / "fresh", jobs=1, progress=False)
    key = lambda rows: [tuple(str(r.get(k)) for k in SAME) for r in rows]
    assert key(_rows(csv_path)) == key(_rows(tmp_path / "fresh" / "slow" / "cases.csv"))
    assert [r["status"] for r in res.rows] == [r["status"] for r in fresh.rows]


@pytest.mark.parametrize("delay", [0.02, 0.1, 0.3])
def test_a_second_ctrl_c_at_any_moment_exits_130_with_the_rows_saved(tmp_path, delay):
    """The second Ctrl-C may come during the cleanup (the process ends at once, workers first)
    or during Python's finalization, which restores the default handlers: there it killed the
    process by SIGINT (status -2) after the message (a CI run, second signal 1 s after the
    first); :func:`ocp_toolbox.cli.entry` now ends the process before the finalization."""
    code, stderr, gone, _, out, csv_path = _interrupt(tmp_path,
                                                      lambda p: _ctrl_c_twice(p, delay))
    assert code == 130, stderr
    assert "Traceback" not in stderr, stderr
    assert f"interrupted: {len(_rows(csv_path))} cases saved, rerun to resume" in stderr, stderr
    assert gone, "a worker or the resource tracker outlived the study"
    assert not [p for p in (out / "slow").iterdir() if p.name.startswith(".")]


def test_sigterm_exits_143_and_ends_every_worker(tmp_path):
    code, stderr, gone, *_ , csv_path = _interrupt(tmp_path,
                                                   lambda p: os.kill(p.pid, signal.SIGTERM))
    assert code == 143, stderr
    assert "Traceback" not in stderr, stderr
    assert f"interrupted: {len(_rows(csv_path))} cases saved, rerun to resume" in stderr
    assert gone, "a worker or the resource tracker outlived the study"
    # the report is of the rows saved, not the previous run's
    import json
    summary = json.loads((csv_path.parent / "summary.json").read_text())
    assert summary["cases"] == len(_rows(csv_path)) and "interrupted" in summary


def test_sigterm_during_an_in_process_ipopt_solve_is_an_interrupt_not_a_failure(tmp_path):
    """With --jobs 1 the signal comes during IPOPT's solve in this process, where CasADi
    catches the exception of the study's handler and ends the solve as a failure
    (NonIpopt_Exception_Thrown): the study must stop with 143 all the same and save no row
    for the interrupted case."""
    code, stderr, gone, *_, csv_path = _interrupt(
        tmp_path, lambda p: os.kill(p.pid, signal.SIGTERM), jobs=1)
    assert code == 143, stderr
    saved = _rows(csv_path)
    assert f"interrupted: {len(saved)} cases saved, rerun to resume" in stderr, stderr
    assert 2 <= len(saved) < 7
    assert [r["status"] for r in saved] == ["converged"] * len(saved), saved
