"""The exceptions mcal raises for problems a user can fix.

The command line catches :class:`McalError`, prints its one-line message and exits with
status 1; the traceback is shown only with ``--debug``.
"""

from __future__ import annotations


class McalError(Exception):
    """Base class: a problem with the user's input, stated in one line."""


class ConfigError(McalError):
    """A campaign configuration that is not valid (schema or meaning)."""


class SchemeError(ConfigError):
    """A position scheme that is malformed, left-handed or rank deficient."""


class InputError(McalError):
    """A data file (measured coefficients, saved results) that cannot be used."""
