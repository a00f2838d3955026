"""CI regression of the golden PI values in results/reference_pi.csv (``ocp-toolbox regress``).

Each row is recomputed from its problem file (cold start, the row's nodes) and must agree with
the golden PI within the row's rtol; the rtol of each backend is justified in
studies/regression.toml (1e-8 for the Newton backends, 1e-7 for IPOPT and CVODES-based ones).
"""
import shutil

import pytest

from ocp_toolbox.cli import main
from ocp_toolbox.studies import regression

from conftest import PROBLEMS, ROOT

GOLDEN = ROOT / "results" / "reference_pi.csv"
ROWS = regression.read_golden(GOLDEN) if GOLDEN.is_file() else []

pytestmark = pytest.mark.regression


@pytest.mark.parametrize("row", ROWS, ids=[g.label().replace(" ", "-") for g in ROWS])
def test_golden_pi(row):
    c = regression.check_row(row, PROBLEMS)
    assert c.ok, c.text()


def test_golden_file_covers_both_robots_for_every_backend_it_names():
    assert ROWS, f"{GOLDEN} is missing: run ocp-toolbox regress --update"
    for b in {g.backend for g in ROWS}:
        assert {g.problem for g in ROWS if g.backend == b} == {"one_link", "two_link"}, b


def test_one_percent_drift_fails_and_restoring_passes(tmp_path, capsys):
    """The check is not vacuous: a golden PI changed by 1 % is reported as drift (exit 1)."""
    row = next(g for g in ROWS if g.backend == "chfe" and g.problem == "two_link" and g.T == 1)
    path = tmp_path / "reference_pi.csv"
    regression.write_golden(path, [row])
    assert all(c.ok for c in regression.check(path, PROBLEMS))
    drifted = regression.Golden(**{**row.__dict__, "pi": row.pi * 1.01})
    regression.write_golden(path, [drifted])
    checks = regression.check(path, PROBLEMS)
    assert not checks[0].ok and "DRIFT" in checks[0].text()
    assert main(["regress", "--file", str(path), "--problems", str(PROBLEMS)]) == 1
    regression.write_golden(path, [row])
    assert main(["regress", "--file", str(path), "--problems", str(PROBLEMS)]) == 0
    capsys.readouterr()


def test_update_rewrites_deliberately_and_reports_changes(tmp_path, capsys):
    spec = tmp_path / "regression.toml"
    spec.write_text('backends = ["chfe"]\n[nodes]\ndefault = 60\n[rtol]\ndefault = 1e-8\n'
                    '[[point]]\nproblem = "two_link"\nT = 1.0\n')
    path = tmp_path / "reference_pi.csv"
    row = next(g for g in ROWS if g.backend == "chfe" and g.problem == "two_link" and g.T == 1)
    regression.write_golden(path, [regression.Golden(**{**row.__dict__, "pi": row.pi * 1.01})])
    code = main(["regress", "--update", "--file", str(path), "--spec", str(spec),
                 "--problems", str(PROBLEMS)])
    out = capsys.readouterr().out
    assert code == 0 and "changed  two_link chfe T=1 N=60" in out
    assert regression.read_golden(path)[0].pi == pytest.approx(row.pi, rel=1e-8)


def test_bad_golden_file_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    shutil.copy(GOLDEN, path)
    path.write_text(path.read_text().replace("problem,backend", "problem,solver", 1))
    assert main(["regress", "--file", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "[header]" in err


def test_a_broken_backend_cannot_erase_its_goldens(tmp_path, capsys):
    """--update with a solve that fails keeps the old row and exits 1 (it wrote a header-only
    file and exited 0, and the next check passed with 0 of 0 rows); a file without rows fails."""
    problems = tmp_path / "problems"
    problems.mkdir()
    text = (PROBLEMS / "two_link.toml").read_text()
    (problems / "two_link.toml").write_text(text + '\n[solver.chfe]\nmax_iterations = 1\n'
                                            'globalization = "none"\n')
    spec = tmp_path / "regression.toml"
    spec.write_text('backends = ["chfe"]\n[nodes]\ndefault = 60\n[rtol]\ndefault = 1.2345678e-8\n'
                    '[[point]]\nproblem = "two_link"\nT = 1.0\n')
    path = tmp_path / "reference_pi.csv"
    row = next(g for g in ROWS if g.backend == "chfe" and g.problem == "two_link" and g.T == 1)
    regression.write_golden(path, [row])
    args = ["regress", "--update", "--file", str(path), "--spec", str(spec), "--problems",
            str(problems)]
    assert main(args) == 1
    out, err = capsys.readouterr()
    assert "kept     two_link chfe T=1 N=60: the solve failed" in out and "1 solves failed" in err
    assert regression.read_golden(path) == [row]
    path.write_text(",".join(regression.COLUMNS) + "\n")
    assert main(["regress", "--file", str(path), "--problems", str(PROBLEMS)]) == 1
    assert "no golden PI values to check" in capsys.readouterr().err


def test_update_keeps_rtol_to_the_bit(tmp_path, capsys):
    """rtol was written with %g: 1.2345678e-8 became 1.23457e-08 and every later --update
    reported a change."""
    spec = tmp_path / "regression.toml"
    spec.write_text('backends = ["chfe"]\n[nodes]\ndefault = 60\n[rtol]\ndefault = 1.2345678e-8\n'
                    '[[point]]\nproblem = "two_link"\nT = 1.0\n')
    path = tmp_path / "reference_pi.csv"
    args = ["regress", "--update", "--file", str(path), "--spec", str(spec), "--problems",
            str(PROBLEMS)]
    assert main(args) == 0 and regression.read_golden(path)[0].rtol == 1.2345678e-8
    assert main(args) == 0 and "changed" not in capsys.readouterr().out
