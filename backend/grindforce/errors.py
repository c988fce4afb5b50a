"""Errors shared across layers."""


class CliError(Exception):
    """A user error on the command line: printed as one line on stderr, exit code 2."""
