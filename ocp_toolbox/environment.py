"""The project's environment variables, read and checked in one place.

``check_environment`` reads every ``OCP_TOOLBOX_*`` variable, so that a bad value is refused at
the start of a command or of a build (one line naming the variable), never deep in a solve or
in a compiler thread.
"""
from __future__ import annotations

import os

from .codegen import DEFAULT_MAX_INSTRUCTIONS
from .errors import ConfigError, InputError
from .guards import large_allowed, limits
from .io import check_output_path
from .validate import env_flag, env_number


def check_environment() -> None:
    """Read every environment variable of the project once, so that a bad value is refused
    at the start of a command (one line naming the variable) rather than deep in a solve:
    ``OCP_TOOLBOX_MAX_MEMORY``, ``OCP_TOOLBOX_MAX_SECONDS``, ``OCP_TOOLBOX_ALLOW_LARGE``
    (:mod:`ocp_toolbox.guards`), ``OCP_TOOLBOX_JIT``, ``OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS`` and
    ``OCP_TOOLBOX_CACHE`` (:mod:`ocp_toolbox.codegen`; a directory that exists or can be
    created, else compiled code would silently never be cached)."""
    limits()
    large_allowed()
    env_flag("OCP_TOOLBOX_JIT", True)
    env_number("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", DEFAULT_MAX_INSTRUCTIONS, int, minimum=0)
    cache = os.environ.get("OCP_TOOLBOX_CACHE", "")
    if cache:
        try:
            check_output_path(cache, directory=True)
        except InputError as exc:
            raise ConfigError(f"{cache}: {exc.detail}", "environment",
                              "OCP_TOOLBOX_CACHE") from None
