"""The backend registry: one line per backend.

Each backend implements :class:`~ocp_toolbox.backends.base.Backend`.
"""
from __future__ import annotations

from ..errors import ConfigError
from .base import Backend, Option, clear_cache, transcription
from .collocation import Collocation
from .direct_shooting import DirectShooting
from .hermite_fe import CHFE, QHFE
from .indirect_shooting import IndirectShooting
from .rockit_peer import Rockit
from .scipy_bvp import ScipyBVP

BACKENDS: dict[str, type[Backend]] = {
    "chfe": CHFE,
    "qhfe": QHFE,
    "collocation": Collocation,
    "direct-shooting": DirectShooting,
    "indirect-shooting": IndirectShooting,
    "scipy-bvp": ScipyBVP,
    "rockit": Rockit,
}


def backend_class(name: str, source: str = "<python>", key: str = "solver.backend") -> type[Backend]:
    """The backend class registered as ``name``, or a ConfigError naming the choices."""
    if name not in BACKENDS:
        raise ConfigError(f"unknown backend {name!r}; expected one of: {', '.join(BACKENDS)}",
                          source, key)
    return BACKENDS[name]


__all__ = ["BACKENDS", "Backend", "Option", "backend_class", "transcription", "clear_cache"]
