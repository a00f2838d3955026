"""``ocp-toolbox compare``: every backend on one problem, refused combinations reported."""
import json

from ocp_toolbox.cli import main
from ocp_toolbox.commands.compare import compare
import ocp_toolbox as ot


def test_compare_json_lists_every_backend(problems_dir, capsys):
    from ocp_toolbox.backends import BACKENDS
    code = main(["compare", str(problems_dir / "one_link.toml"), "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["backend"] for r in rows] == list(BACKENDS)
    assert code == 0 and all(r["converged"] for r in rows)
    pis = [r["pi"] for r in rows]
    assert max(pis) - min(pis) < 1e-4 * min(pis)


def test_compare_table_and_refusals(problems_dir, capsys):
    p = ot.load_problem(problems_dir / "two_link.toml",
                        overrides={"constraints.torque_max": [30.0, 30.0]})
    rows = compare(p, ["chfe", "collocation"])
    assert rows[0]["status"] == "refused" and "torque_max" in rows[0]["message"]
    assert rows[1]["converged"]
    code = main(["compare", str(problems_dir / "two_link.toml"), "--backends", "qhfe,chfe"])
    out = capsys.readouterr().out
    assert code == 0 and "‖fᵐ‖" in out and out.count("converged") == 2


def test_compare_flags_another_local_minimum(problems_dir):
    """From its cubic start, direct shooting with 20 intervals ends at a local minimum
    (PI 17.309) of experiment 2, where collocation finds the minimum 16.863: both certified,
    so the comparison calls the first another local minimum, by the studies' rule."""
    p = ot.load_problem(problems_dir / "two_link.toml",
                        overrides={"boundary.T": 3.0, "boundary.qT": [1.1, 1.2]})
    rows = compare(p, ["collocation", "direct-shooting"], nodes=20)
    assert all(r["converged"] and r["minimality"] == "local-minimum" for r in rows)
    assert rows[0]["note"] == "" and rows[0]["extremal"] == "min"
    assert rows[1]["extremal"] == "local-min" and rows[1]["pi_excess"] > 0.02
    assert rows[1]["note"].startswith("another local minimum: PI 1.026x the lowest found")


def test_compare_shows_a_saddle_and_the_error_estimates(problems_dir, capsys):
    """The paper's method from the straight start stays on the one-link arm held horizontal at
    T = 2.9 s, a saddle (tests/test_minimality.py); qhfe's default finds the minimum, a swing
    with 1/1449 of its PI. The table shows the verdicts, the PI error estimates and why the
    first row is not the minimum."""
    args = ["--set", "boundary.T=2.9", "--set", "boundary.q0=[1.5707963267948966]",
            "--set", "boundary.qT=[1.5707963267948966]", "--set", "solver.chfe.start=straight",
            "--set", "solver.chfe.globalization=none", "--set", "solver.chfe.nodes=116"]
    code = main(["compare", str(problems_dir / "one_link.toml"), "--backends", "chfe,qhfe",
                 "--json", *args])
    rows = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [r["minimality"] for r in rows] == ["not-a-minimum", "local-minimum"]
    assert [r["extremal"] for r in rows] == ["non-min", "min"]
    assert rows[0]["note"].startswith("not a minimum: second variation indefinite")
    assert rows[0]["pi"] > 1000 * rows[1]["pi"]
    assert all(0 < r["pi_error_estimate"] < 1e-5 for r in rows)
    main(["compare", str(problems_dir / "one_link.toml"), "--backends", "chfe,qhfe", *args])
    out = capsys.readouterr().out
    assert "err. est." in out and "minimality" in out
    assert out.count("not-a-minimum") == 1 and out.count("local-minimum") == 1
    assert "chfe: not a minimum: second variation indefinite" in out


def test_compare_bad_backend_is_bad_input(problems_dir, capsys):
    code = main(["compare", str(problems_dir / "one_link.toml"), "--backends", "chfe,nope"])
    assert code == 2 and "unknown backend 'nope'" in capsys.readouterr().err


def test_compare_on_an_initial_value_problem_has_no_verdicts(problems_dir, capsys):
    code = main(["compare", str(problems_dir / "pendulum.toml"), "--backends", "chfe,qhfe"])
    out = capsys.readouterr().out
    assert code == 0 and out.count("converged") == 2
    assert "unknown" not in out and "minimum" not in out
