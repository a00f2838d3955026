"""ocp-toolbox: optimal control of robot manipulators on one problem definition.

>>> import ocp_toolbox as ot
>>> problem = ot.load_problem("studies/problems/two_link.toml", overrides={"boundary.T": 3})
>>> sol = ot.solve(problem, backend="chfe", nodes=60)
>>> sol.converged, sol.pi
"""
from .api import solve
from .config import load_problem, problem_from_dict
from .errors import ConfigError, InputError, ModelError
from .problem import Boundary, Problem
from .solution import Solution

__version__ = "0.1.0"

__all__ = ["load_problem", "problem_from_dict", "solve", "Problem", "Boundary", "Solution",
           "InputError", "ConfigError", "ModelError", "__version__"]
