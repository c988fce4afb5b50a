"""Subcommands of the ``grindforce`` CLI, one module each (see :mod:`grindforce.cli`)."""
