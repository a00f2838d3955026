"""The study kinds: one class a module, one line each in :data:`KINDS`.

=============== =====================================================================
kind            what it measures and writes
=============== =====================================================================
sweep           PI against T per backend and start (Fig. 4)
stiffness       the longest T solved on the minimal branch per backend and start
convergence     errors against h and the fitted rates (Fig. 6, Table 2)
table           PI, ‖fᵐ‖, ‖fᶜ‖ per backend beside the paper's rows (Table 1)
trajectories    q and u at each T (Fig. 5)
period          the period of a free oscillation against the exact one (Section III-D)
experiments     Table 3 in simulation: plan, track with a friction plant (Section V-C)
disturbance     the ultimate bound of the tracking error against δ_d (Section V-B)
friction_model  friction in the plan against online compensation (Section V-C)
=============== =====================================================================

A new kind is a subclass of :class:`~ocp_toolbox.studies.kinds.base.StudyKind` in a module of
this package (its columns, ``validate``, ``measure`` and ``report``) and one line here.
"""
from __future__ import annotations

from ...errors import ConfigError
from .base import StudyKind
from .convergence import Convergence
from .disturbance import DisturbanceBound
from .experiments import Experiments
from .friction_model import FrictionModel
from .period import Period
from .stiffness import Stiffness
from .sweep import Sweep
from .table import Table
from .trajectories import Trajectories

KINDS: dict[str, type[StudyKind]] = {
    "sweep": Sweep,
    "stiffness": Stiffness,
    "convergence": Convergence,
    "table": Table,
    "trajectories": Trajectories,
    "period": Period,
    "experiments": Experiments,
    "disturbance": DisturbanceBound,
    "friction_model": FrictionModel,
}


def kind_class(name, source: str = "<python>", key: str = "kind") -> type[StudyKind]:
    """The kind registered as ``name``, or a ConfigError naming the choices."""
    if not isinstance(name, str) or name not in KINDS:
        raise ConfigError(f"expected one of {', '.join(map(repr, KINDS))}, got {name!r}",
                          source, key)
    return KINDS[name]


__all__ = ["KINDS", "StudyKind", "kind_class"]
