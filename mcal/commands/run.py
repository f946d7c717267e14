"""``mcal run CONFIG``: the campaign's Monte Carlo, summary.json and report.pdf."""

from __future__ import annotations

from ..config import load_config
from ..io.results import write_results
from ..workflow import run
from .common import Progress, claim, print_outputs


def main(args) -> int:
    """``mcal run`` with the parsed arguments.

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
    campaign = load_config(args.config).with_overrides(
        samples=args.samples,
        seed=args.seed,
        output_dir=args.output,
        keep_samples=False if args.no_samples else None,
    )
    with claim(campaign.folder("run"), "run", args) as folder:
        progress = Progress(f"mcal run {campaign.name}", unit="calibrations")
        result = run(campaign, progress=progress, scheduler=args.scheduler, staging=folder.staging)
        extra = None
        if not args.no_report:
            # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
            from ..report import campaign_report_writer

            extra = campaign_report_writer(result)
        outputs = write_results(result, folder, extra=extra)
    _print_run(result, outputs)
    return 0


def _print_run(result, paths) -> None:
    s = result.record  # the typed summary
    print(
        f"{s.name}: {s.samples:,} calibrations"
        + (f" × {len(s.results)} sweep values" if s.sweep else "")
        + f", seed {s.seed}, {float(s.run_info['elapsed_s']):.2f} s"
    )
    for entry in s.results:
        pa = entry.pass_all
        head = f"  tilt {entry.sweep_value:g}: " if entry.sweep_value is not None else "  "
        if not any(c.checked for c in entry.coefficients.values()):
            lim = " (no tolerances set)"
        else:
            lim = f" (limited by {pa.limiting})" if pa.limiting else ""
        print(f"{head}pass rate {pa.rate:.4f} ± {pa.se:.4f}{lim}")
    print_outputs(paths)
