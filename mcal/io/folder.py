"""Output folders owned by one command: a lock, a staging area inside the folder, and the
check that a folder holding another command's results is never overwritten by mistake.

The layout of an output folder ``DIR``::

    DIR/manifest.json     what the last run wrote (each file's SHA-256 and size) and which
                          command wrote it (``run.command``)
    DIR/<results>         the files named in the manifest
    DIR/.mcal/lock        held (``flock``) by the run writing into DIR, removed after it
    DIR/.mcal/staging-<command>-<pid>-<token>/
                          the run's files while they are made (the per-sample table too)

A command claims its folder before any computation (:func:`claim`):

1. DIR can be created and written: a probe is written in DIR/.mcal. Otherwise one line with
   the option (``-o``), the path and the system's reason (read-only file system, permission
   denied, no space left on device).
2. The lock is taken. While another process holds it the claim is one line naming that
   process (pid, command, start time). A lock whose holder is gone (killed) is free again —
   ``flock`` locks die with their process — and is taken over.
3. Whatever an interrupted or killed run left in DIR/.mcal is removed and said in one line.
4. The folder's manifest names the command that wrote it: the results of another command
   are refused (one line naming it, ``-o`` elsewhere or ``--replace``); ``mcal report`` may
   rebuild the report of a ``mcal run`` folder.

The files are then made in the staging area and renamed into DIR together at the end
(:func:`mcal.io.atomic.atomic_outputs`, with SIGINT and SIGTERM held back for the few
renames). On every exit — success, error, Ctrl-C, SIGTERM — the staging area and the lock are
removed, and folders the claim created are removed again when nothing was written into them.
After a SIGKILL nothing can run; the next claim of DIR cleans up (step 3).

Locks use ``fcntl.flock``: on a system without it (Windows) two runs into one folder are not
detected.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import json
import os
import re
import secrets
import shutil
import socket
from collections.abc import Callable, Iterator
from pathlib import Path

from .. import interrupts
from ..errors import InputError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

HIDDEN = ".mcal"
LOCK = "lock"
MANIFEST = "manifest.json"
#: Bytes written by the probe (a full file system refuses them; an empty file it may not).
PROBE_BYTES = 65536
#: Commands that may write into a folder another command wrote, and which: ``mcal report``
#: rebuilds report.pdf in a ``mcal run`` folder (its files are added to that run's manifest).
COMPATIBLE = {"report": ("run",)}
#: What an earlier mcal left in the folder itself: ``.<name>.<random>.tmp`` temporaries.
_LEGACY_TEMP = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")


def read_manifest(folder: str | Path) -> dict | None:
    """A folder's manifest.

    Parameters
    ----------
    folder : str or Path
        The folder.

    Returns
    -------
    dict or None
        The manifest; None where absent or not one of mcal's.
    """
    p = Path(folder) / MANIFEST
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("files"), dict) else None


def _size(path: Path) -> int:
    """Bytes under ``path`` (a file or a folder), 0 where nothing can be read."""
    try:
        if path.is_file() or path.is_symlink():
            return path.lstat().st_size
        return sum(p.lstat().st_size for p in path.rglob("*") if p.is_file())
    except OSError:
        return 0


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.0f} kB"


def _reason(e: OSError) -> str:
    return e.strerror or errno.errorcode.get(e.errno or 0, "") or str(e)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


class OutputFolder:
    """One command's claim on its output folder (module docstring); use :func:`claim`.

    Attributes
    ----------
    path : Path
        The folder.
    command : str
        The command writing it (``run``, ``calibrate``, ``infer``, ``design``, ``reproduce``,
        ``report``).
    staging : Path
        Where this run's files are made until they are renamed into the folder.
    committed : bool
        True once the files are in place.
    """

    def __init__(
        self,
        path: str | Path,
        command: str,
        replace: bool = False,
        option: str = "-o",
        say: Callable[[str], None] | None = None,
    ):
        self.path = Path(path)
        self.command = command
        self.replace = replace
        self.option = option
        self.say = say
        self.staging = self.path / HIDDEN / "staging"  # set by open()
        self.committed = False
        self._created: list[Path] = []
        self._lock_fd: int | None = None

    def __repr__(self) -> str:
        """``OutputFolder('reports/demo', command='run')``."""
        return f"OutputFolder({str(self.path)!r}, command={self.command!r})"

    # --- claiming --------------------------------------------------------------------------

    def open(self) -> OutputFolder:
        """Claim the folder (module docstring, steps 1-4); on any error nothing is left."""
        try:
            self._make()
            self._lock()
            self._clean()
            self._check_owner()
            token = f"{self.command}-{os.getpid()}-{secrets.token_hex(4)}"
            self.staging = self.path / HIDDEN / f"staging-{token}"
            self.staging.mkdir()
        except BaseException:
            self.close()
            raise
        return self

    def _fail(self, what: str, e: OSError) -> InputError:
        return InputError(f"{self.option} {self.path}: {what} ({_reason(e)})")

    def _make(self) -> None:
        existing = self.path
        while not existing.exists() and existing.parent != existing:
            existing = existing.parent
        if existing.exists() and not existing.is_dir():
            raise InputError(
                f"{self.option} {self.path}: {existing} is a file, not a folder; give a folder "
                "to write to"
            )
        for p in reversed([self.path, *self.path.parents]):
            if not p.exists():
                try:
                    p.mkdir()
                except OSError as e:
                    raise self._fail(f"cannot create the folder {p}", e) from None
                self._created.append(p)
        hidden = self.path / HIDDEN
        try:
            if not hidden.exists():
                hidden.mkdir()
                self._created.append(hidden)
            probe = hidden / f"probe-{os.getpid()}-{secrets.token_hex(4)}"
            try:
                with open(probe, "wb") as fh:
                    fh.write(b"\0" * PROBE_BYTES)
                    fh.flush()
                    os.fsync(fh.fileno())
            finally:
                with contextlib.suppress(OSError):
                    probe.unlink()
        except OSError as e:
            raise self._fail("cannot write there", e) from None

    def _lock(self) -> None:
        if fcntl is None:  # pragma: no cover - not POSIX
            return
        path = self.path / HIDDEN / LOCK
        for _ in range(10):  # a lock file removed between open and flock: try again
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise self._fail("cannot write there", e) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(fd)
                os.close(fd)
                raise InputError(
                    f"{self.option} {self.path}: another mcal is writing into this folder "
                    f"({holder}); wait for it to finish, or write elsewhere with -o"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            previous = self._holder(fd, raw=True)
            if previous:
                self._note(f"took over the lock of a run that did not end ({previous})")
            info = {
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "command": self.command,
                "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            }
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
            self._lock_fd = fd
            return
        raise InputError(f"{self.option} {self.path}: could not take the folder's lock")

    @staticmethod
    def _holder(fd: int, raw: bool = False) -> str:
        """Who holds (or held) the lock, from the lock file's text."""
        try:
            info = json.loads(os.pread(fd, 4096, 0).decode() or "null")
        except (OSError, ValueError):
            info = None
        if not isinstance(info, dict):
            return "" if raw else "a process that did not say which"
        return (
            f"pid {info.get('pid')} on {info.get('host')}, mcal {info.get('command')}, since "
            f"{info.get('started_utc')}"
        )

    def _note(self, text: str) -> None:
        if self.say is not None:
            self.say(f"{self.path}: {text}")

    def _clean(self) -> None:
        """Remove what interrupted or killed runs left (the lock is ours, so none is live)."""
        hidden = self.path / HIDDEN
        left = [p for p in hidden.iterdir() if p.name != LOCK]
        left += [p for p in self.path.iterdir() if _LEGACY_TEMP.match(p.name)]
        if not left:
            return
        size = sum(_size(p) for p in left)
        runs = sorted(
            "{1}, pid {2}".format(*p.name.split("-", 3))
            for p in left
            if p.name.startswith("staging-") and p.name.count("-") >= 3
        )
        for p in left:
            _remove(p)
        who = f" (mcal {'; mcal '.join(runs)})" if runs else ""
        self._note(f"removed {_mb(size)} left by an interrupted run{who}")

    def _check_owner(self) -> None:
        manifest = read_manifest(self.path)
        if manifest is None or self.replace:
            return
        run = manifest.get("run")
        owner = run.get("command") if isinstance(run, dict) else None
        if owner == self.command or owner in COMPATIBLE.get(self.command, ()):
            return
        what = f"'mcal {owner}'" if owner else "an mcal command that manifest.json does not name"
        raise InputError(
            f"{self.option} {self.path}: the folder holds the results of {what}; write "
            f"elsewhere with -o DIR, or replace them with --replace"
        )

    # --- release ----------------------------------------------------------------------

    def close(self) -> None:
        """Remove the staging area and the lock, and the folders the claim created if they
        are empty (nothing was written).
        """
        hidden = self.path / HIDDEN
        if self.staging.name.startswith("staging-"):
            shutil.rmtree(self.staging, ignore_errors=True)
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(hidden / LOCK)
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None
        with contextlib.suppress(OSError):
            hidden.rmdir()  # only when empty (another run may be waiting on nothing here)
        for p in reversed(self._created):
            with contextlib.suppress(OSError):
                p.rmdir()


@contextlib.contextmanager
def claim(
    path: str | Path,
    command: str,
    replace: bool = False,
    option: str = "-o",
    say: Callable[[str], None] | None = None,
) -> Iterator[OutputFolder]:
    """Claim ``path`` for ``command`` for the block (module docstring).

    Parameters
    ----------
    path : str or Path
        The output folder.
    command : str
        The command writing it.
    replace : bool
        Write into a folder that holds another command's results (they are removed when this
        run's files are in place).
    option : str
        How the user named the folder, for the messages (``-o``).
    say : callable(str), optional
        Where the one-line notes go (leftovers removed, a lock taken over).

    Raises
    ------
    InputError
        One line: the folder cannot be written, another run holds it, or it holds another
        command's results.
    """
    folder = OutputFolder(path, command, replace, option, say).open()
    try:
        yield folder
    except BaseException as e:
        if not isinstance(e, Exception) or interrupts.pending() is not None:
            # Ctrl-C, SIGTERM (or what a library made of one): say what became of the folder
            e.add_note(
                f"the results are complete in {folder.path}"
                if folder.committed
                else f"nothing was written ({folder.path} is as it was)"
            )
        raise
    finally:
        folder.close()


__all__ = ["HIDDEN", "MANIFEST", "OutputFolder", "claim", "read_manifest"]
