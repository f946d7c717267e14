"""``mcal bench``: the engine against the naive loop and the random-number bound."""

from __future__ import annotations

import json
from typing import Any

from ..bench import FULL, QUICK, format_bench, run_bench
from ..bench_scale import SCALE_FULL, SCALE_QUICK, bench_scale
from .common import Progress


def main(args) -> int:
    """``mcal bench`` with the parsed arguments.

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
    if args.scale:
        result = bench_scale(**(SCALE_FULL if args.full else SCALE_QUICK))
        print(json.dumps(result, indent=None if args.json else 2))
        return 0
    preset = FULL if args.full else QUICK
    settings: dict[str, Any] = dict(preset)
    if args.samples:
        settings["samples"] = args.samples
    if args.naive_samples:
        settings["naive_samples"] = args.naive_samples
    res = run_bench(
        **settings,
        inference=not args.no_inference,
        progress=Progress("mcal bench", unit="stages"),
    )
    if args.json:
        print(json.dumps(res))
    else:
        print(format_bench(res))
    return 0
