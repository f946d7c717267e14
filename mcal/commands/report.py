"""``mcal report DIR``: a campaign's report.pdf rebuilt from its saved results."""

from __future__ import annotations

from ..io.results import read_results
from ..report import rebuild_campaign_report
from .common import claim


def main(args) -> int:
    """``mcal report`` with the parsed arguments.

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
    read_results(args.dir)  # a folder without saved results: one line before the claim
    with claim(args.dir, "report", args) as folder:
        path = rebuild_campaign_report(folder)
    print(f"wrote:\n  {path}")
    return 0
