"""``mcal reproduce xu2019``: the seed paper's Table 1 reproduced (and its report)."""

from __future__ import annotations

import contextlib

from ..paper.reproduce import reproduce_table1
from ..paper.xu2019 import format_comparison
from .common import claim


def main(args) -> int:
    """``mcal reproduce`` with the parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (:func:`mcal.cli.build_parser`).

    Returns
    -------
    int
        The exit status, 0; an error is raised as :class:`~mcal.errors.McalError` and reported
        in one line by :func:`mcal.cli.main` (exit status 1).
    """
    with contextlib.ExitStack() as stack:
        folder = stack.enter_context(claim(args.output, "reproduce", args)) if args.output else None
        rep = reproduce_table1()
        print(format_comparison(rep))
        if folder is not None:
            # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
            from ..report import write_reproduction_report

            path = write_reproduction_report(rep, folder)
            print(f"wrote:\n  {path}")
    return 0
