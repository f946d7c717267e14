"""A name → entry mapping that refuses a second entry under a name it holds.

The sources of the measurement (:mod:`.sources`) and the distributions of the sampled inputs
(:mod:`mcal.engine.distributions`) are each one :class:`Registry`: adding one is registering
one entry, and registering a name twice is a :class:`~mcal.errors.RegistryError` naming it.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TypeVar

from ..errors import RegistryError

T = TypeVar("T")


class Registry(dict[str, T]):
    """Entries by name, in registration order; a name can be registered once.

    Parameters
    ----------
    what : str
        What an entry is, for the error message ("source", "distribution").
    entries : iterable of (name, entry)
        The entries registered at construction, in order.
    """

    def __init__(self, what: str, entries: Iterable[tuple[str, T]] = ()):
        super().__init__()
        self.what = what
        for name, entry in entries:
            self.register(name, entry)

    def register(self, name: str, entry: T) -> T:
        """Add ``entry`` under ``name``; a name already held raises :class:`RegistryError`."""
        if name in self:
            raise RegistryError(
                f"{self.what} {name!r} is registered twice: {self[name]!r} holds the name; "
                f"give the new {self.what} another name or unregister the old one first"
            )
        super().__setitem__(name, entry)
        return entry

    def unregister(self, name: str) -> T:
        """Remove and return the entry under ``name`` (a test's or a plug-in's clean-up)."""
        return super().pop(name)

    def __setitem__(self, name: str, entry: T) -> None:
        """``registry[name] = entry`` is :meth:`register`: it never replaces an entry."""
        self.register(name, entry)

    def update(self, *args, **kwargs) -> None:
        """Register each entry (dict.update would replace one silently)."""
        for name, entry in dict(*args, **kwargs).items():
            self.register(name, entry)

    def setdefault(self, name: str, entry: T) -> T:
        """The entry under ``name``, registering ``entry`` there if there is none."""
        return self[name] if name in self else self.register(name, entry)


__all__ = ["Registry"]
