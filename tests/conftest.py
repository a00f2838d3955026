from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "studies" / "problems"


@pytest.fixture
def problems_dir() -> Path:
    return PROBLEMS


# the shipped problems, loaded once per test module (a module may define its own, e.g. with
# overrides, under the same name)
@pytest.fixture(scope="module")
def one_link():
    import ocp_toolbox as ot
    return ot.load_problem(PROBLEMS / "one_link.toml")


@pytest.fixture(scope="module")
def two_link():
    import ocp_toolbox as ot
    return ot.load_problem(PROBLEMS / "two_link.toml")


@pytest.fixture(scope="module")
def pendulum():
    import ocp_toolbox as ot
    return ot.load_problem(PROBLEMS / "pendulum.toml")
