"""What every command's module shares: the progress bar, the one-line notes, the claim of an
output folder and the list of what a command wrote.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
from typing import Any

from .. import interrupts
from ..io.folder import claim as claim_folder

#: ``--quiet``: no progress bars (set once per invocation by :func:`mcal.cli.main`).
QUIET = False
#: Seconds before a bar shows (a command that ends sooner draws none) [s].
DELAY = 1.0


class Progress:
    """A progress bar (tqdm) on stderr, shown only on a
    terminal, only after ``delay`` seconds and never with ``--quiet``; called as
    ``progress(done, total)`` by the engine, the calibration, the attribution, the design study
    and the report builders.

    Parameters
    ----------
    label : str
        The bar's label.
    delay : float, optional
        Seconds before it shows [s] (default :data:`DELAY`).
    stream : file, optional
        Where it is drawn (default stderr).
    unit : str
        What it counts.
    """

    def __init__(self, label: str, delay: float | None = None, stream=None, unit: str = "it"):
        self.label = label
        self.delay = DELAY if delay is None else delay
        self.started = time.monotonic()  # the delay counts from here, not from a first report
        self.stream = stream or sys.stderr
        self.unit = unit
        self.bar: Any = None  # a tqdm bar once the total is known

    def __call__(self, done: int, total: int) -> None:
        """Report that ``done`` of ``total`` items are finished (and stop here if an
        interrupt was swallowed somewhere: :mod:`mcal.interrupts`).
        """
        interrupts.check()
        if QUIET:
            return
        from tqdm import tqdm  # only once a bar is drawn: `mcal --help` does not load it

        if self.bar is None:
            # The first report may come late (two workers finishing together): the bar shows
            # once ``delay`` seconds have passed since the command began, not since then.
            waited = time.monotonic() - self.started
            # disable=None: off when the stream is not a terminal (logs, pipes, CI).
            self.bar = tqdm(
                total=total,
                desc=self.label,
                delay=max(0.0, self.delay - waited),
                file=self.stream,
                disable=None,
                unit=self.unit,
                unit_scale=self.unit == "calibrations",
            )
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.bar.close()


def say(text: str) -> None:
    """A one-line note on stderr (leftovers of an interrupted
    run removed, …).

    Parameters
    ----------
    text : str
        The note.
    """
    print(f"mcal: {text}", file=sys.stderr)


@contextlib.contextmanager
def claim(path, command: str, args):
    """Claim an output folder for a command
    (:mod:`mcal.io.folder`) before any work, with the process's temporary files (``TMPDIR``,
    inherited by its workers) in the folder's staging area for the block: what a library leaves
    there when a signal stops it mid-file goes with the staging.

    Parameters
    ----------
    path : str or Path
        The output folder.
    command : str
        The command's name, for the folder's owner check.
    args : argparse.Namespace
        The parsed command line (its ``--replace``).

    Returns
    -------
    context manager
        Yields the claimed :class:`~mcal.io.folder.OutputFolder`.

    Raises
    ------
    InputError
        The folder cannot be created or written, holds another command's results and
        ``--replace`` was not given, or another process holds its lock.
    """
    with claim_folder(path, command, replace=getattr(args, "replace", False), say=say) as f:
        where = f.staging / "tmp"
        where.mkdir()
        before = os.environ.get("TMPDIR"), tempfile.tempdir
        os.environ["TMPDIR"] = tempfile.tempdir = str(where)
        try:
            yield f
        finally:
            if before[0] is None:
                os.environ.pop("TMPDIR", None)
            else:
                os.environ["TMPDIR"] = before[0]
            tempfile.tempdir = before[1]


def print_outputs(outputs) -> None:
    """Print what a run wrote, removed (its
    previous run's files) and left alone (not mcal's).

    Parameters
    ----------
    outputs : Outputs
        :class:`~mcal.io.atomic.Outputs` of the atomic write.
    """
    print("wrote:")
    for p in outputs.written:
        print(f"  {p}")
    if outputs.removed:
        print("removed (files of the folder's previous run that this run does not write):")
        for p in outputs.removed:
            print(f"  {p}")
    if outputs.foreign:
        print("left alone (in the folder but not written by mcal):")
        for p in outputs.foreign:
            print(f"  {p}")


__all__ = ["QUIET", "Progress", "claim", "print_outputs", "say"]
