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


class MissingExtra(McalError):
    """An optional part of mcal whose packages are not installed."""


#: The optional extras and the packages each needs (pyproject.toml's optional-dependencies).
EXTRAS = {
    "report": ("matplotlib", "jinja2", "weasyprint", "corner"),
    "dask": ("dask", "distributed"),
    "fast": ("numba",),
}


def require_extra(extra: str, purpose: str) -> None:
    """Check that an extra's packages can be imported (without
    importing them).

    Parameters
    ----------
    extra : str
        The extra (``'report'``, ``'fast'``, ``'dask'``, …).
    purpose : str
        What needs it, for the message.

    Raises
    ------
    MissingExtra
        One line naming ``pip install 'mcal[extra]'``.
    """
    import importlib.util

    missing = []
    for name in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            missing.append(name)
    if missing:
        raise MissingExtra(
            f"{purpose} needs {', '.join(missing)}, which is not installed: "
            f"pip install 'mcal[{extra}]'"
        )


class RegistryError(McalError):
    """A source, model term or distribution registered twice under one name, or a configured
    source a command cannot honour.
    """
