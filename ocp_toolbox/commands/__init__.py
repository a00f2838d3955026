"""Subcommands of the ``ocp-toolbox`` CLI (see :mod:`ocp_toolbox.cli`)."""
