"""Errors the process reports to its user without a traceback."""


class AugvError(Exception):
    """An error with a message fit for an operator; the CLI prints it and exits non-zero."""

    exit_code = 1


class ConfigError(AugvError):
    """A configuration or scenario file is malformed: names key, value and what is allowed."""

    exit_code = 2


class InputError(AugvError):
    """An argument to a core function (cost array, goal, start) is invalid."""

    exit_code = 2
