"""``mcal validate CONFIG``: the resolved config, or one line naming what is wrong."""

from __future__ import annotations

import sys

from ..config import load_config, resolve


def main(args) -> int:
    """``mcal validate`` with the parsed arguments.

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
    campaign = load_config(args.config)
    scheme = resolve.scheme(campaign)
    sys.stdout.write(campaign.resolved_yaml())
    print(
        f"# {args.config}: valid; scheme {scheme.name} with "
        f"{scheme.n_positions} positions; config SHA-256 {campaign.sha256}"
    )
    return 0
