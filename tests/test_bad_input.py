"""Every kind of bad input gets one clear line naming the file and key, and exit status 2."""
import json

import pytest

import ocp_toolbox as ot
from conftest import problem_text
from ocp_toolbox.cli import main

GOOD = "\n" + problem_text(nodes=20)


def write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def run_cli(capsys, *args):
    code = main(list(map(str, args)))
    out = capsys.readouterr()
    return code, out.out, out.err


CASES = {
    # kind: (edit of the good file, extra CLI args, key expected in the message, words expected)
    "missing key": (lambda s: s.replace("T = 1.0\n", ""), [], "[boundary.T]", "missing key"),
    "missing table": (lambda s: s.split("[boundary]")[0], [], "[boundary]", "missing table"),
    "wrong length": (lambda s: s.replace("qT = [0.8, 1.0]", "qT = [0.8]"), [], "[boundary.qT]",
                     "length 2"),
    "T not positive": (lambda s: s.replace("T = 1.0", "T = 0.0"), [], "[boundary.T]", "T > 0"),
    "non-finite": (lambda s: s.replace("v0 = [0.0, 0.0]", "v0 = [nan, 0.0]"), [],
                   "[boundary.v0]", "finite"),
    "non-finite parameter": (lambda s: s.replace("38.465", "inf"), [], "[robot.theta]", "finite"),
    "unknown backend": (lambda s: s.replace('"chfe"', '"magic"'), [], "[solver.backend]",
                        "unknown backend 'magic'"),
    "unknown model": (lambda s: s.replace('"two_link"', '"three_link"'), [], "[robot.model]",
                      "unknown model 'three_link'"),
    "not positive definite": (lambda s: s.replace("2.351, 0.084", "0.1, 0.084"), [],
                              "[robot.theta]", "not positive definite"),
    "wrong type": (lambda s: s.replace("nodes = 20", 'nodes = "twenty"'), [], "[solver.nodes]",
                   "expected an integer"),
    "unknown key": (lambda s: s.replace("T = 1.0", "T = 1.0\nqt = [1, 2]"), [], "[boundary.qt]",
                    "unknown key"),
    "unknown option": (lambda s: s.replace("nodes = 20", "nodes = 20\ntolerance = 1e-8"), [],
                       "[solver.tolerance]", "unknown option"),
    "bad option value": (lambda s: s.replace("nodes = 20", 'nodes = 20\nstart = "random"'), [],
                         "[solver.start]", "expected one of"),
    "qT without vT": (lambda s: s.replace("vT = [0.0, 0.0]\n", ""), [], "[boundary.vT]",
                      "both qT and vT"),
    "invalid TOML": (lambda s: s + "\n[robot\n", [], "", "not valid TOML"),
    "bad --set value": (lambda s: s, ["--set", "boundary.T=-3"], "[boundary.T]", "--set"),
    "bad --set syntax": (lambda s: s, ["--set", "boundary.T"], "", "KEY=VALUE"),
    "--set wrong length": (lambda s: s, ["--set", "boundary.q0=[0, 0, 0]"], "[boundary.q0]",
                           "length 2"),
    "negative friction": (lambda s: s.replace('model = "two_link"',
                                              'model = "two_link"\nviscous_friction = [-1, 0]'),
                          [], "[robot.viscous_friction]", ">= 0"),
}


@pytest.mark.parametrize("kind", list(CASES))
def test_bad_problem_file(kind, tmp_path, capsys):
    edit, extra, key, words = CASES[kind]
    path = write(tmp_path, edit(GOOD))
    code, out, err = run_cli(capsys, "solve", path, *extra)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1, err          # one line
    assert "error" in err and words in err, err
    if key:
        assert key in err, err
    if "--set" not in kind and "syntax" not in kind:
        assert str(path) in err, err


def test_missing_file(tmp_path, capsys):
    code, out, err = run_cli(capsys, "solve", tmp_path / "absent.toml")
    assert code == 2 and "absent.toml: file not found" in err


def test_unknown_backend_on_command_line(tmp_path, capsys):
    code, _, err = run_cli(capsys, "solve", write(tmp_path, GOOD), "--backend", "nope")
    assert code == 2 and "unknown backend 'nope'" in err


def test_bad_nodes_on_command_line(tmp_path, capsys):
    code, _, err = run_cli(capsys, "solve", write(tmp_path, GOOD), "--nodes", "0")
    assert code == 2 and "--nodes" in err
    code, _, err = run_cli(capsys, "solve", write(tmp_path, GOOD), "--nodes", "x")
    assert code == 2 and "invalid int value" in err


def test_one_link_inertia_must_be_positive(tmp_path, capsys):
    text = GOOD.replace('model = "two_link"\ntheta = [2.351, 0.084, 0.102, 38.465, 1.825]',
                        'model = "one_link"\ninertia = -1.0').replace("[0.0, 0.0]", "[0.0]") \
        .replace("[0.8, 1.0]", "[1.0]")
    code, _, err = run_cli(capsys, "solve", write(tmp_path, text))
    assert code == 2 and "[robot.inertia]" in err and "positive definite" in err


def test_python_api_errors_name_the_key(tmp_path):
    path = write(tmp_path, GOOD)
    with pytest.raises(ot.ConfigError, match=r"\[boundary.T\].*T > 0"):
        ot.load_problem(path, overrides={"boundary.T": -1})
    p = ot.load_problem(path)
    with pytest.raises(ot.InputError, match="unknown option"):
        ot.solve(p, backend="chfe", tolerance=1)
    # an option of another backend says whose it is (no table advice for a keyword argument)
    with pytest.raises(ot.InputError, match=r"\('segments' is an option of "
                                            r"'indirect-shooting'\)$"):
        ot.solve(p, backend="chfe", segments=4)
    with pytest.raises(ot.InputError, match=r"\[boundary.qT\].*length 2"):
        p.with_boundary(qT=[1.0, 2.0, 3.0])


def test_non_convergence_exit_status_1(tmp_path, capsys):
    code, out, err = run_cli(capsys, "solve", write(tmp_path, GOOD), "--json",
                             "--set", "solver.max_iterations=1")
    assert code == 1
    d = json.loads(out)
    assert d["converged"] is False and d["status"] == "max_iterations" and d["pi"] is None


def test_a_solver_option_of_the_files_backend_with_another_backend_is_refused(tmp_path,
                                                                             capsys):
    """``[solver]`` options belong to the file's backend (chfe here): with ``--backend qhfe``,
    ``--set solver.globalization=...`` would not reach the solve. It is refused (exit 2, the
    key named, the right spelling given); the backend's own table, or the file's backend,
    works."""
    path = write(tmp_path, GOOD)
    code, out, err = run_cli(capsys, "solve", path, "--backend", "qhfe", "--json",
                             "--set", "solver.globalization='none'")
    assert code == 2 and out == ""
    assert "solver.globalization" in err and "--set solver.qhfe.globalization=" in err
    for ok in (["--backend", "qhfe", "--set", "solver.qhfe.globalization='none'"],
               ["--backend", "chfe", "--set", "solver.globalization='none'"],
               ["--backend", "qhfe", "--set", "solver.nodes=10"]):
        code, out, _ = run_cli(capsys, "solve", path, "--json", *ok)
        assert code == 0 and json.loads(out)["converged"], ok


def test_json_keys(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "solve", write(tmp_path, GOOD), "--json")
    assert code == 0
    d = json.loads(out)
    for key in ("backend", "status", "converged", "pi", "f_m", "f_c", "iterations", "nodes",
                "build_time_s", "solve_time_s", "message"):
        assert key in d
    assert d["converged"] is True and d["nodes"] == 20


def test_json_has_the_globalization_record(tmp_path, capsys):
    """``globalization`` in --json: auto's notes and events (JSON types), None for a backend
    without it."""
    path = write(tmp_path, GOOD)
    code, out, _ = run_cli(capsys, "solve", path, "--backend", "chfe", "--json")
    assert code == 0
    record = json.loads(out)["globalization"]
    assert record["strategy"] == "auto" and record["steps"][0].startswith("Newton (none")
    first = record["events"][0]
    assert first["event"] == "attempt" and first["status"] == "converged"
    assert first["jacobi"] == "positive definite" and isinstance(first["seconds"], float)
    code, out, _ = run_cli(capsys, "solve", path, "--backend", "collocation", "--json")
    assert code == 0 and json.loads(out)["globalization"] is None


def test_plot_is_written(tmp_path, capsys):
    target = tmp_path / "fig.png"
    code, _, _ = run_cli(capsys, "solve", write(tmp_path, GOOD), "--plot", target)
    assert code == 0 and target.stat().st_size > 1000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temp leftovers


# -- the Python API: the same class of mistake raises an InputError, not AttributeError etc. --
def _api_cases(path):
    from ocp_toolbox.commands.compare import compare
    from ocp_toolbox.config import parse_override, problem_from_dict
    from ocp_toolbox.models import model_from_config
    p = ot.load_problem(path)
    return {
        # kind: (call, fragment of the message)
        "overrides with an int key": (lambda: ot.load_problem(path, overrides={5: 1}),
                                      "[overrides]: expected dotted string keys"),
        "overrides not a mapping": (lambda: ot.load_problem(path, overrides=[("boundary.T", 1)]),
                                    "[overrides]: expected a mapping"),
        "override key with an empty part": (lambda: ot.load_problem(path,
                                                                    overrides={"boundary.": 1}),
                                            "expected a dotted key"),
        "override value None": (lambda: ot.load_problem(path, overrides={"boundary.T": None}),
                                "[boundary.T]: expected a TOML value"),
        "override value an object": (lambda: ot.load_problem(path,
                                                             overrides={"boundary.T": object()}),
                                     "[boundary.T]: expected a TOML value"),
        "override T absurd": (lambda: ot.load_problem(path, overrides={"boundary.T": 1e300}),
                              "T <= 100000 s"),
        "path an int": (lambda: ot.load_problem(5), "<python> [path]: expected a file path"),
        "path None": (lambda: ot.load_problem(None), "[path]: expected a file path"),
        "path empty": (lambda: ot.load_problem(""), "[path]: expected a file path"),
        "data not a mapping": (lambda: problem_from_dict([1, 2]), "[data]: expected a mapping"),
        "source not a string": (lambda: problem_from_dict({}, source=5), "[source]"),
        "base_dir None": (lambda: problem_from_dict({}, base_dir=None), "[base_dir]"),
        "robot table not a mapping": (lambda: model_from_config(5), "[robot]: expected a table"),
        "--set text not a string": (lambda: parse_override(5), "expected a string KEY=VALUE"),
        "with_boundary T a string": (lambda: p.with_boundary(T="x"), "[boundary.T]: expected a "
                                                                     "number"),
        "with_boundary qT garbage": (lambda: p.with_boundary(qT="garbage"),
                                     "[boundary.qT]: expected a list of numbers"),
        "with_boundary unknown key": (lambda: p.with_boundary(t=1.0), "unknown boundary value"),
        "with_horizon 1e300": (lambda: p.with_horizon(1e300), "T <= 100000 s"),
        "solve backend empty": (lambda: ot.solve(p, backend=""), "unknown backend ''"),
        "compare no backends": (lambda: compare(p, []), "expected a non-empty list"),
        "compare a string of backends": (lambda: compare(p, "chfe"), "expected a non-empty list"),
        "compare unknown backend": (lambda: compare(p, ["nope"]), "unknown backend 'nope'"),
    }


API_KINDS = ["overrides with an int key", "overrides not a mapping",
             "override key with an empty part", "override value None",
             "override value an object", "override T absurd", "path an int", "path None",
             "path empty", "data not a mapping", "source not a string", "base_dir None",
             "robot table not a mapping", "--set text not a string", "with_boundary T a string",
             "with_boundary qT garbage", "with_boundary unknown key", "with_horizon 1e300",
             "solve backend empty", "compare no backends", "compare a string of backends",
             "compare unknown backend"]


@pytest.mark.parametrize("kind", API_KINDS)
def test_python_api_mistakes_raise_input_errors(kind, tmp_path):
    call, fragment = _api_cases(write(tmp_path, GOOD))[kind]
    with pytest.raises(ot.InputError) as info:
        call()
    assert fragment in str(info.value)


def test_every_api_case_is_listed(tmp_path):
    assert sorted(_api_cases(write(tmp_path, GOOD))) == sorted(API_KINDS)


# -- --allow-large ---------------------------------------------------------------------------
def test_plan_size_guard_and_allow_large(tmp_path, capsys, monkeypatch):
    """With a 1 KiB memory limit a 101-sample plan (about 90 kB by the estimate) is refused
    before the solve; --allow-large lets it through and the plan is written."""
    path = write(tmp_path, GOOD)
    plan = tmp_path / "plan.csv"
    monkeypatch.setenv("OCP_TOOLBOX_MAX_MEMORY", "1K")
    code, out, err = run_cli(capsys, "solve", path, "--save", plan, "--sample", "0.01")
    assert code == 2 and "would need about" in err and "--allow-large" in err, err
    assert not plan.exists()
    code, out, err = run_cli(capsys, "solve", path, "--save", plan, "--sample", "0.01",
                             "--allow-large")
    assert code == 0, err
    assert len(plan.read_text().splitlines()) == 1 + 101        # header + t = 0, 0.01, ..., 1


@pytest.mark.parametrize("command", ["solve", "compare"])
def test_allow_large_reaches_the_solves(command, tmp_path, capsys, monkeypatch):
    """--allow-large turns the guards off for every solve the command makes (and only then)."""
    import ocp_toolbox.api
    from ocp_toolbox import guards
    seen = []
    real = ocp_toolbox.api.solve

    def spy(*args, **kwargs):
        seen.append(guards.large_allowed())
        return real(*args, **kwargs)
    monkeypatch.setattr(ocp_toolbox.api, "solve", spy)
    path = write(tmp_path, GOOD)
    extra = ["--backends", "chfe"] if command == "compare" else []
    assert run_cli(capsys, command, path, *extra)[0] == 0
    assert run_cli(capsys, command, path, *extra, "--allow-large")[0] == 0
    assert seen == [False, True]


# -- the Python API's arguments ------------------------------------------------------------------
def test_numpy_integers_are_integers(two_link):
    """nodes from np.arange is a resolution, as every integer option already took it."""
    import numpy as np
    sols = [ot.solve(two_link, backend="chfe", nodes=n) for n in np.arange(10, 12)]
    assert [s.nodes for s in sols] == [10, 11] and all(s.converged for s in sols)
    assert all(type(s.nodes) is int for s in sols)


@pytest.mark.parametrize("t, words", [(1.5, "times in [0, T] = [0, 1] s, got 1.5"),
                                      (-0.1, "got -0.1"), (float("nan"), "got nan"),
                                      ([[0.1, 0.2]], "1-D array of times")])
def test_trajectories_are_evaluated_on_the_horizon_only(two_link, t, words):
    """Beyond [0, T] each backend's interpolant extrapolated differently (chfe, qhfe and
    indirect shooting gave three different q(1.5)), and a 2-D t gave 3-D arrays on some."""
    sol = ot.solve(two_link, backend="chfe", nodes=20)
    for evaluate in (sol.q, sol.u, sol.jet, sol.sample):
        with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
            evaluate(t)
    assert sol.q(1.0 + 1e-12).shape == (2,)           # rounding at the end is the end


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self"), reason="needs Linux's /proc")
@pytest.mark.parametrize("flag, target", [("--save", "/proc/plan.csv"), ("--plot", "/proc/p.png")])
def test_an_output_where_nothing_can_be_created_is_one_line_and_exit_2(tmp_path, capsys,
                                                                      flag, target):
    """/proc refuses new files even to root, for whom os.access (the check before the solve)
    says yes: the write fails after the solve, and says so in one line naming the file."""
    code, out, err = run_cli(capsys, "solve", write(tmp_path, GOOD), flag, target)
    assert code == 2 and f"error: {target}: cannot write:" in err, err
    assert "Traceback" not in err and err.count("\n") == 1


def test_a_write_that_fails_after_the_solve_is_one_line_and_exit_2(tmp_path, capsys,
                                                                   monkeypatch):
    """A disk that fills up during the command: no traceback, nothing half-written."""
    import errno
    from ocp_toolbox import io
    plan, problem = tmp_path / "plan.csv", write(tmp_path, GOOD)

    def full(tmp, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
    monkeypatch.setattr(io.Path, "write_text", full)
    code, out, err = run_cli(capsys, "solve", problem, "--save", plan)
    assert code == 2 and "cannot write: No space left on device" in err, err
    assert not plan.exists() and not list(tmp_path.glob(".plan.csv*"))


@pytest.mark.parametrize("args, kwargs, words", [
    ((None,), {}, "[problem]: expected a Problem, got NoneType"),
    (("two_link.toml",), {}, "[problem]: expected a Problem (a path: load it with "
                             "ot.load_problem first)"),
    (("@",), {"callback": 5}, "[callback]: expected a callable")])
def test_solve_checks_its_arguments_first(two_link, args, kwargs, words):
    """They raised AttributeError, or TypeError in the middle of a solve."""
    args = tuple(two_link if a == "@" else a for a in args)
    with pytest.raises(ot.InputError) as info:
        ot.solve(*args, **kwargs)
    assert words in str(info.value)


def test_set_takes_tomls_quoted_keys(tmp_path, capsys):
    """--set 'solver."qhfe".nodes=5' is TOML's spelling of solver.qhfe.nodes."""
    path = write(tmp_path, GOOD)
    code, out, err = run_cli(capsys, "solve", path, "--backend", "qhfe", "--set",
                             'solver."qhfe".nodes=5', "--json")
    assert code == 0 and json.loads(out)["nodes"] == 5, err
    code, out, err = run_cli(capsys, "solve", path, "--set", '"a.b".c=1')
    assert code == 2 and "no key of a problem file contains a dot" in err


def test_a_block_without_its_end_marker_is_refused(tmp_path, capsys):
    """report --check said "0 of 0 generated blocks up to date" for a README whose block had
    lost its END line; a marker quoted in prose (mid-line) is not a block."""
    readme = tmp_path / "README.md"
    readme.write_text("Blocks sit between `<!-- BEGIN … -->` and its END.\n\n"
                      "<!-- BEGIN results/a.md -->\nold\n")
    code, out, err = run_cli(capsys, "report", "--check", "--readme", readme)
    assert code == 2 and "<!-- BEGIN results/a.md --> has no matching" in err, err


def test_the_backend_listing_says_how_pi_tol_applies(capsys):
    code, out, err = run_cli(capsys, "backends")
    lines = [ln for ln in out.splitlines() if ln.strip().startswith("pi_tol")]
    assert code == 0 and len(lines) == len(ot.backends.BACKENDS)
    assert "max_nodes : int, default 6400" in lines[0]                # chfe
    assert any("none (its accuracy is set by its option tol" in ln for ln in lines)  # scipy-bvp


def test_a_files_pi_tol_refused_for_its_backend_names_the_file(tmp_path, capsys):
    """scipy-bvp takes no pi_tol: the file's [solver] pi_tol was refused as `<python> [pi_tol]`."""
    text = GOOD.replace('backend = "chfe"\nnodes = 20', 'backend = "scipy-bvp"\npi_tol = 1e-6')
    assert "pi_tol = 1e-6" in text
    path = write(tmp_path, text)
    code, out, err = run_cli(capsys, "solve", path)
    assert code == 2 and f"{path} [solver.pi_tol]: backend 'scipy-bvp' has no PI error" in err, err


@pytest.mark.parametrize("kwargs, key", [({"nodes": 10 ** 9}, "solver.nodes"),
                                         ({"start": "bogus"}, "start"),
                                         ({"nodes": 20, "max_iterations": 0},
                                          "solver.max_iterations")])
def test_an_argument_of_the_call_is_named_as_the_calls(two_link, kwargs, key):
    """The size guards and the start check named the problem's file for a value the call gave."""
    with pytest.raises(ot.InputError) as info:
        ot.solve(two_link, backend="chfe", **kwargs)
    assert (info.value.source, info.value.key) == ("<python>", key)


def test_a_flags_value_is_named_by_the_flag(tmp_path, capsys):
    code, out, err = run_cli(capsys, "solve", write(tmp_path, GOOD), "--nodes", 10 ** 9)
    assert code == 2 and err.startswith("ocp-toolbox: error: --nodes: backend 'chfe' with "
                                        "nodes = 1000000000 would need about"), err


def test_a_refusal_is_named_by_the_override_that_set_its_value_and_no_other():
    """``--set solver.nodes`` and ``--set solver.chfe.nodes`` both set chfe's nodes; a
    ``--set`` of another backend's nodes did not give the value and is not named."""
    from ocp_toolbox.config import by_override
    from ocp_toolbox.errors import InputError
    exc = InputError("too large", "p.toml", "solver.chfe.nodes")
    for key in ("solver.chfe.nodes", "solver.nodes"):
        named = by_override(exc, ("boundary.T", key))
        assert (named.source, named.key) == (f"p.toml (--set {key})", key)
    assert by_override(exc, ("solver.collocation.nodes", "solver.chfe.tol")) is exc
    top = InputError("too large", "p.toml", "solver.nodes")
    assert by_override(top, ("solver.chfe.nodes",)).key == "solver.chfe.nodes"
