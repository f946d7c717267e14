"""``python -m mcal``: the command line."""

from .cli import entry

entry()
