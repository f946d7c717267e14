"""mcal's version, from the installed distribution's metadata (one place: pyproject.toml).

A module of its own, importing nothing of mcal, so that every layer (the manifest writer, the
reports, the command line's ``--version``) can read it without loading the package root.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mcal")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
