"""Write a run's files so that none is ever left half-written, and let a run own its folder.

Each file is made in the claimed folder's staging area (:mod:`mcal.io.folder`, inside the
folder, so saving is a rename on one file system); only when all of them are complete are they
renamed into place (``os.replace`` is atomic for each file), with SIGINT and SIGTERM held back
for those renames. On any error or interrupt the staging area is removed and the folder is as
it was.

Every run also writes ``manifest.json``: each file it wrote with its SHA-256 and size, and the
run's identity (command, campaign, config SHA-256, mcal version, time). Before the files are
renamed into place, the files of an earlier mcal run that this run does not write again are
removed — only files named in the earlier manifest; anything else in the folder is left alone
and reported (:attr:`Outputs.foreign`). A reviewer can never find a stale report beside a new
summary.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from .. import interrupts
from .._version import __version__
from .folder import MANIFEST, OutputFolder, claim, read_manifest


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Outputs:
    """What :func:`atomic_outputs` yields: call it with a file
    name to get the path in the staging area to write; after the block, ``written``,
    ``removed`` and ``foreign`` say what happened.

    Parameters
    ----------
    folder : OutputFolder
        The claimed folder.
    """

    def __init__(self, folder: OutputFolder):
        self.claim = folder
        self.folder = folder.path
        self.pending: dict[str, Path] = {}
        self.written: list[Path] = []
        self.removed: list[Path] = []
        self.foreign: list[Path] = []

    def __repr__(self) -> str:
        """One line: the folder and how many files were written, removed, left alone."""
        return (
            f"Outputs({str(self.folder)!r}: {len(self.written)} written, "
            f"{len(self.removed)} removed, {len(self.foreign)} left alone)"
        )

    def __call__(self, name: str) -> Path:
        """The staging path where output file ``name`` is written."""
        path = self.claim.staging / name
        self.pending[name] = path
        return path


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back (delivered after the block) in the main thread."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(
        signal, "pthread_sigmask"
    ):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _commit(out: Outputs, identity: dict | None, merge: bool) -> None:
    interrupts.check()  # a Ctrl-C that Python swallowed still writes nothing
    folder = out.folder
    previous = read_manifest(folder)
    files = {}
    run = identity or {}
    if previous is not None and merge:
        files = {k: v for k, v in previous["files"].items() if (folder / k).exists()}
        run = previous.get("run") or run  # a rebuilt report stays the run's
    for name, p in out.pending.items():
        files[name] = {"sha256": _sha256(p), "bytes": p.stat().st_size}
    manifest = {
        "mcal_version": __version__,
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "run": run,
        "files": dict(sorted(files.items())),
    }
    if merge and identity:
        manifest["rebuilt"] = identity
    out(MANIFEST).write_text(
        json.dumps(manifest, indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    with _signals_held():
        for name, p in out.pending.items():  # the manifest last
            os.chmod(p, 0o644)
            os.replace(p, folder / name)
            out.written.append(folder / name)
        out.claim.committed = True
        if previous is not None and not merge:
            for name in previous["files"]:
                target = folder / name
                if name not in files and name != MANIFEST and target.is_file():
                    target.unlink()
                    out.removed.append(target)
    known = set(files) | {MANIFEST}
    out.foreign = sorted(
        p for p in folder.iterdir() if p.name not in known and not p.name.startswith(".")
    )


@contextlib.contextmanager
def atomic_outputs(
    folder: OutputFolder | str | Path,
    identity: dict | None = None,
    merge: bool = False,
    replace: bool = False,
) -> Iterator[Outputs]:
    """Context manager yielding ``temp(name) -> Path`` to write ``folder/name`` atomically.

    Parameters
    ----------
    folder : OutputFolder, str or Path
        A folder claimed by :func:`mcal.io.folder.claim`, or a path, claimed here for the
        block for ``identity['command']``.
    identity : dict, optional
        The run's identity for the manifest (command, name, config SHA-256, …).
    merge : bool
        False: this run owns the folder — files of the earlier run's manifest that it does
        not write again are removed. True: the files are added to (or updated in) the
        manifest, the others kept (rebuilding one report).
    replace : bool
        With a path: write into a folder holding another command's results.

    Example
    -------
    >>> with atomic_outputs("reports/demo", {"command": "run"}) as temp:  # doctest: +SKIP
    ...     temp("summary.json").write_text("{}")
    """
    if not isinstance(folder, OutputFolder):
        command = (identity or {}).get("command", "save")
        with claim(folder, command, replace=replace) as claimed:
            with atomic_outputs(claimed, identity, merge) as out:
                yield out
        return
    out = Outputs(folder)
    yield out
    _commit(out, identity, merge)


__all__ = ["MANIFEST", "Outputs", "atomic_outputs", "claim", "read_manifest"]
