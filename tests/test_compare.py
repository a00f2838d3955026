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


def test_compare_flags_a_worse_extremal(problems_dir):
    """From its cubic start, direct shooting with 20 intervals ends at a local minimum
    (PI 17.309) of experiment 2, where collocation finds the minimum 16.863."""
    p = ot.load_problem(problems_dir / "two_link.toml",
                        overrides={"boundary.T": 3.0, "boundary.qT": [1.1, 1.2]})
    rows = compare(p, ["collocation", "direct-shooting"], nodes=20)
    assert all(r["converged"] for r in rows)
    assert rows[0]["note"] == ""
    assert "another extremal" in rows[1]["note"], rows[1]


def test_compare_bad_backend_is_bad_input(problems_dir, capsys):
    code = main(["compare", str(problems_dir / "one_link.toml"), "--backends", "chfe,nope"])
    assert code == 2 and "unknown backend 'nope'" in capsys.readouterr().err
