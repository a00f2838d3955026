"""Hostile inputs to `ocp-toolbox study` and `ocp-toolbox track`: each gives one line on stderr
with the expected fragment, its exit status, no traceback, and writes nothing (every file under
the test's directory keeps its size and modification time; no new file appears).

The table has the shape of tests/test_hostile.py: name -> (setup, expected exit, fragment),
where setup(tmp_path) writes the input files and returns the argv.
"""
import os
import textwrap
import time

import pytest

from conftest import PROBLEMS, ROOT
from ocp_toolbox.cli import main

TINY = """
    name = "tiny"
    backends = ["chfe"]
    starts = ["cold"]
    [[problem]]
    file = "@PROBLEMS@/two_link.toml"
    T = [1.0]
    nodes = 20
"""
TRACKING = """
    kind = "disturbance"
    problem = "@PROBLEMS@/two_link.toml"
    backend = "qhfe"
    nodes = 20
    bounds = [0.0, 1.0]
"""


def _write(path, body):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(body).replace("@PROBLEMS@", PROBLEMS.as_posix()))
    return path


def study(body=TINY, edit=None, extra=(), name="tiny.toml"):
    """setup: a study file (TINY with ``edit`` = (old, new)) and ``study FILE --out OUT``."""
    def setup(tmp):
        text = body if edit is None else body.replace(*edit)
        assert edit is None or edit[0] in body
        path = _write(tmp / name, text)
        return ["study", path, "--out", tmp / "out", "-q", *extra]
    return setup


def track(*args):
    """setup: ``track two_link.toml ARGS``; "@TMP@" in an argument is the test's directory."""
    return lambda tmp: ["track", PROBLEMS / "two_link.toml",
                        *[str(a).replace("@TMP@", str(tmp)) for a in args]]


def _problem_file_sizes_too_large(tmp):
    """The case's own resolution is small, but its problem file's [solver.<backend>] options
    (which the case's solve uses) make it too large for the size guards."""
    text = (PROBLEMS / "two_link.toml").read_text().replace(
        "[controller]", "[solver.indirect-shooting]\nsteps = 90000000\n\n[controller]", 1)
    assert "steps = 90000000" in text
    (tmp / "big.toml").write_text(text)
    path = _write(tmp / "tiny.toml", TINY.replace('["chfe"]', '["indirect-shooting"]')
                  .replace("@PROBLEMS@/two_link.toml", "big.toml"))
    return ["study", path, "--out", tmp / "out", "-q"]


def _other_study_owns_out(tmp):
    """A shipped-like results directory written by another file with the same stem."""
    first = _write(tmp / "a" / "tiny.toml", TINY.replace("T = [1.0]", "T = [1.0, 1.5]"))
    assert main(["study", str(first), "--out", str(tmp / "out"), "--jobs", "1", "-q"]) == 0
    second = _write(tmp / "b" / "tiny.toml", TINY)
    return ["study", second, "--out", tmp / "out", "--jobs", "1", "-q"]


def _damaged_cases(tmp):
    path = _write(tmp / "tiny.toml", TINY.replace("T = [1.0]", "T = [1.0, 1.5]"))
    assert main(["study", str(path), "--out", str(tmp / "out"), "--jobs", "1", "-q"]) == 0
    cases = tmp / "out" / "tiny" / "cases.csv"
    lines = cases.read_text().splitlines()
    cells = lines[2].split(",")
    cells[lines[0].split(",").index("pi")] = "3.2.1"          # one unreadable cell
    lines[2] = ",".join(cells)
    cases.write_text("\n".join(lines) + "\n")
    return ["study", path, "--out", tmp / "out", "--jobs", "1", "-q"]


def _not_utf8_study(tmp):
    path = tmp / "latin1.toml"
    path.write_bytes(textwrap.dedent(TINY).replace("@PROBLEMS@", PROBLEMS.as_posix())
                     .replace('name = "tiny"', 'description = "café"').encode("latin-1"))
    return ["study", path, "--out", tmp / "out"]


def _not_utf8_golden(tmp):
    path = tmp / "golden.csv"
    path.write_bytes("problem,backend,T,qT,nodes,pi,rtol\ncafé,chfe,1.0,,20,1.0,1e-8\n"
                     .encode("latin-1"))
    return ["regress", "--file", path]


def _plan_for_another_horizon(tmp):
    plan = tmp / "plan.csv"
    assert main(["solve", str(PROBLEMS / "two_link.toml"), "--nodes", "20", "--save",
                 str(plan)]) == 0
    return ["track", PROBLEMS / "two_link.toml", "--plan", plan, "--set", "boundary.T=2"]


def _plan_for_other_boundary_values(tmp):
    plan = tmp / "plan.csv"
    assert main(["solve", str(PROBLEMS / "two_link.toml"), "--nodes", "20", "--save",
                 str(plan)]) == 0
    return ["track", PROBLEMS / "two_link.toml", "--plan", plan, "--set",
            "boundary.q0=[0.5, 0.5]"]


def _plan_and_a_planner(tmp):
    plan = tmp / "plan.csv"
    assert main(["solve", str(PROBLEMS / "two_link.toml"), "--nodes", "20", "--save",
                 str(plan)]) == 0
    return ["track", PROBLEMS / "two_link.toml", "--plan", plan, "--backend", "qhfe"]


def _not_utf8_plan(tmp):
    plan = tmp / "plan.csv"
    plan.write_bytes("t,q1,q2,dq1,dq2,ddq1,ddq2,u1,u2\n0,0,0,0,0,0,0,0,0 é\n".encode("latin-1"))
    return ["track", PROBLEMS / "two_link.toml", "--plan", plan]


def _plot_under_a_file(tmp):
    (tmp / "afile").write_text("x")
    return ["track", PROBLEMS / "two_link.toml", "--plot", tmp / "afile" / "fig.png"]


def _out_under_a_file(tmp):
    (tmp / "afile").write_text("x")
    path = _write(tmp / "tiny.toml", TINY)
    return ["study", path, "--out", tmp / "afile" / "res"]


HOSTILE = {
    # study files naming what does not exist
    "misspelt backend": (study(edit=('["chfe"]', '["chfe", "chfee"]')), 2,
                         "[backends[1]]: unknown backend 'chfee'; expected one of: chfe"),
    "misspelt warm start": (study(edit=('["cold"]', '["cold", "warm:colocation"]')), 2,
                            "[starts[1]]: unknown backend 'colocation'"),
    "misspelt options table": (study(edit=('starts = ["cold"]',
                                           'starts = ["cold"]\n[options.qhef]\ntol = 1e-8')),
                               2, "[options.qhef]: unknown backend 'qhef'"),
    "misspelt backend_nodes": (study(edit=("nodes = 20", "nodes = 20\nbackend_nodes = "
                                                         "{ chef = 10 }")),
                               2, "[problem[0].backend_nodes.chef]: unknown backend"),
    "misspelt stop_after": (study(edit=('starts = ["cold"]', 'starts = ["cold"]\n'
                                        'stop_after_failures = { chfee = 2 }')),
                            2, "[stop_after_failures.chfee]: unknown backend"),
    "backend_starts for another backend": (
        study(edit=('starts = ["cold"]', 'starts = ["cold"]\nbackend_starts = { qhfe = ["cold"] }')),
        2, "[backend_starts.qhfe]: not one of the study's backends (chfe)"),
    "backend_starts not among the starts": (
        study(edit=('starts = ["cold"]', 'starts = ["cold"]\n'
                    'backend_starts = { chfe = ["continuation"] }')),
        2, "[backend_starts.chfe]: 'continuation' is not one of the study's starts (cold)"),
    "misspelt override": (study(edit=("nodes = 20",
                                      'nodes = 20\noverrides = { "boundary.Tx" = 1 }')),
                          2, '[problem[0].overrides."boundary.Tx"]: unknown key'),
    "a resolution the size guards refuse": (study(edit=("nodes = 20", "nodes = 3000000")), 2,
                                            "[nodes]: chfe at T = 1 s: backend 'chfe' with "
                                            "nodes = 3000000 would need about"),
    "a problem file's options the size guards refuse": (
        _problem_file_sizes_too_large, 2, "indirect-shooting at T = 1 s: backend "
        "'indirect-shooting' with nodes = 20, steps = 90000000 would need about"),
    "warm source under a pi_tol sweep": (
        study(edit=('starts = ["cold"]', 'starts = ["cold", "warm:collocation"]'),
              body=TINY.replace("nodes = 20", "pi_tol = [1e-6, 1e-8]")), 2,
        "[problem[0].pi_tol]: start 'warm:collocation' needs one nodes value"),
    "empty variant tag": (study(edit=('["chfe"]', '["chfe", "chfe@"]')), 2,
                          "[backends[1]]: a backend variant is NAME@TAG"),
    "misspelt kind": (study(edit=('name = "tiny"', 'name = "tiny"\nkind = "sweeps"')), 2,
                      "[kind]: expected one of 'sweep'"),
    "study not UTF-8": (_not_utf8_study, 2, "not UTF-8"),
    "golden file not UTF-8": (_not_utf8_golden, 2, "not UTF-8"),
    # options of the run, refused before anything is written
    "jobs 0": (study(extra=("--jobs", "0")), 2, "--jobs: expected an integer >= 1, got 0"),
    "jobs -3": (study(extra=("--jobs", "-3")), 2, "expected an integer >= 1, got -3"),
    "unreachable scheduler": (study(extra=("--scheduler", "tcp://127.0.0.1:1")), 2,
                              "cannot connect to the dask scheduler"),
    "scheduler not an address": (study(extra=("--scheduler", "tcp://nowhere")), 2,
                                 "expected a scheduler address tcp://HOST:PORT"),
    "out under a file": (_out_under_a_file, 2, "is a file"),
    # results that must not be lost
    "results of another study file": (_other_study_owns_out, 2,
                                      "holds the results of another study file"),
    "damaged cases.csv": (_damaged_cases, 2, "[line 3]: cannot read the pi cell '3.2.1'"),
    # tracking inputs
    "sample_time longer than T": (track("--set", "controller.sample_time=2"), 2,
                                  "[controller.sample_time]: expected a sample period <= T"),
    "t_hold of 1e6 s": (track("--set", "controller.t_hold=1e6"), 2,
                        "[controller.t_hold]: 4e+08 samples"),
    "sample_time of 1e-9 s": (track("--set", "controller.sample_time=1e-9"), 2,
                              "[controller.sample_time]: 2e+09 samples"),
    "plan for another horizon": (_plan_for_another_horizon, 2,
                                 "the plan's horizon is T = 1 s, the problem's boundary.T = 2"),
    "plan for other boundary values": (_plan_for_other_boundary_values, 2,
                                       "the plan's boundary value q0 = [0.0, 0.0] is not the "
                                       "problem's boundary.q0 = [0.5, 0.5]"),
    "plan and a planner": (_plan_and_a_planner, 2, "--backend: --backend sets the planner, "
                                                   "and --plan takes a plan instead"),
    "misspelt planner backend": (track("--backend", "qhef"), 2,
                                 "--backend: unknown backend 'qhef'"),
    "plan not UTF-8": (_not_utf8_plan, 2, "not UTF-8"),
    "plot into a missing directory": (track("--plot", "@TMP@/missing/fig.png"), 2,
                                      "does not exist"),
    "plot with an unknown ending": (track("--plot", "@TMP@/fig.xyz"), 2, "unknown file ending"),
    "plot under a file": (_plot_under_a_file, 2, "afile is a file, so nothing can be written under it"),
    "tracking study sample_time > T": (
        study(TRACKING, ("bounds = [0.0, 1.0]", "bounds = [0.0, 1.0]\n[controller]\nkp = 30\n"
                                                "kv = 5\nsample_time = 2.0"), name="dist.toml"),
        2, "[controller.sample_time]: expected a sample period"),
    "tracking study with an absurd hold": (
        study(TRACKING, ("bounds", "t_hold = 1e7\nbounds"), name="dist.toml"), 2,
        "samples of [0, 1e+07"),
    "tracking study misspelt backend": (study(TRACKING, ('"qhfe"', '"qhef"'), name="dist.toml"),
                                        2, "[backend]: unknown backend 'qhef'"),
}


def _snapshot(root):
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in filenames + dirnames:
            p = os.path.join(dirpath, name)
            st = os.stat(p)
            out[p] = (st.st_size, st.st_mtime_ns) if name in filenames else "dir"
    return out


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_input(tmp_path, capsys, name):
    setup, code, fragment = HOSTILE[name]
    argv = [str(a) for a in setup(tmp_path)]
    capsys.readouterr()
    before = _snapshot(tmp_path)
    t0 = time.perf_counter()
    got = main(argv)
    elapsed = time.perf_counter() - t0
    out = capsys.readouterr()
    assert got == code, out.err
    assert "Traceback" not in out.err + out.out
    assert len(out.err.strip().splitlines()) == 1, out.err
    assert fragment in out.err, out.err
    assert _snapshot(tmp_path) == before, "something was written"
    assert elapsed < 5, f"refused only after {elapsed:.1f} s"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root may write anywhere")
def test_unwritable_out_is_refused_before_anything_is_written(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        path = _write(tmp_path / "tiny.toml", TINY)
        assert main(["study", str(path), "--out", str(locked)]) == 2
        assert "cannot write" in capsys.readouterr().err
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


def test_the_shipped_results_are_owned_by_the_shipped_studies():
    """Every committed study results directory names its study file, so that a user's own
    pi_vs_T.toml run with the default --out is refused instead of erasing them."""
    import json
    owned = 0
    for marker in sorted((ROOT / "results").glob("*/study.json")):
        owner = (marker.parent / json.loads(marker.read_text())["study_file"]).resolve()
        assert owner.is_file() and owner.parent == ROOT / "studies", marker
        owned += 1
    for cases in (ROOT / "results").glob("*/cases.csv"):
        assert (cases.parent / "study.json").is_file(), cases.parent
    assert owned >= 9
