import math
from pathlib import Path

import pytest
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "studies" / "problems"


def study_script(name: str):
    """The module of the script ``studies/<name>.py`` (the studies are scripts, not a
    package)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, ROOT / "studies" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def problem_text(nodes: int = 10, name: str | None = None) -> str:
    """A valid two_link problem file (the shipped arm, T = 1 s), for tests that edit it."""
    return ((f'name = "{name}"\n' if name else "") + f"""\
[robot]
model = "two_link"
theta = [2.351, 0.084, 0.102, 38.465, 1.825]
[boundary]
T = 1.0
q0 = [0.0, 0.0]
v0 = [0.0, 0.0]
qT = [0.8, 1.0]
vT = [0.0, 0.0]
[solver]
backend = "chfe"
nodes = {nodes}
""")


#: the one-link arm held horizontal (tests/test_minimality.py, module docstring): its ω and
#: inertia (one_link.toml), and its conjugate points, where cos(ω t) cosh(ω t) = 1
OMEGA, HELD_INERTIA = 2.609, 1.384
T_CONJUGATE = [brentq(lambda x: math.cos(x) * math.cosh(x) - 1.0, a, b) / OMEGA
               for a, b in ((4, 5.5), (7, 8.5))]                 # 1.8130 s, 3.0100 s


def held(one_link, T):
    """The one-link arm held horizontal for T s: q0 = qT = π/2 at rest, an exact extremal (a
    local minimum for T < T_CONJUGATE[0], a saddle of Morse index 1 up to T_CONJUGATE[1])."""
    return one_link.with_boundary(T=T, q0=[math.pi / 2], qT=[math.pi / 2])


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
