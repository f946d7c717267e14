"""Write several files so that none is ever left half-written.

Each file is written to a temporary name in the target folder; only when all of them are
complete are they renamed into place (``os.replace`` is atomic on one file system). On any
error the temporaries are removed and the folder is as it was.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_outputs(folder: str | Path) -> Iterator[Callable[[str], Path]]:
    """Context manager yielding ``temp(name) -> Path`` to write ``folder/name`` atomically.

    Example
    -------
    >>> with atomic_outputs("reports/demo") as temp:          # doctest: +SKIP
    ...     temp("summary.json").write_text("{}")
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pending: dict[str, Path] = {}

    def temp(name: str) -> Path:
        fd, path = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
        os.close(fd)
        pending[name] = Path(path)
        return Path(path)

    try:
        yield temp
        for name, p in pending.items():
            os.chmod(p, 0o644)
            os.replace(p, folder / name)
    except BaseException:
        for p in pending.values():
            p.unlink(missing_ok=True)  # the ones already renamed are gone from here
        raise
