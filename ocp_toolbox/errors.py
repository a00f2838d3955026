"""Exceptions raised on bad input.

Every error the user can cause is an :class:`InputError` (or a subclass). Its message names the
source (a file or ``<python>``), the key and what was expected, so that the CLI can print it on a
single line and exit with status 2. Non-convergence is *not* an error: backends report it in the
returned :class:`~ocp_toolbox.solution.Solution`.
"""
from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a missing file or key, a wrong type, size or value.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    source : str, optional
        The file the value came from (``"<python>"`` for values passed in code).
    key : str, optional
        The dotted key, e.g. ``"boundary.qT"``.
    """

    def __init__(self, message: str, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        self.detail = message
        parts = []
        if source:
            parts.append(str(source))
        if key:
            parts.append(f"[{key}]")
        prefix = ": ".join([" ".join(parts)]) if parts else ""
        super().__init__(f"{prefix}: {message}" if prefix else message)


class ConfigError(InputError):
    """A problem or study file that cannot be used as written."""


class ModelError(InputError):
    """Robot-model parameters that do not define a valid mechanical system."""
