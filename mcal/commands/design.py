"""``mcal design CONFIG``: the levelling spec and scheme against target risks."""

from __future__ import annotations

import time

from ..analysis.design import DEFAULT_SPECS, design
from ..compute import from_spec
from ..config import load_config, resolve
from ..errors import McalError
from ..io.atomic import atomic_outputs
from ..parallel import resolve_workers
from ..physics.schemes import SCHEMES
from .common import Progress, claim, print_outputs


def _schemes_and_specs(args, campaign) -> tuple[list[str], tuple]:
    """The schemes and levelling specs [arcsec] of the command line, checked (one line naming
    the option), and the risk targets checked.
    """
    names = [s.strip() for s in args.schemes.split(",")] if args.schemes else list(SCHEMES)
    if not args.schemes and not isinstance(campaign.spec.scheme, str):
        names.append("config")
    unknown = [n for n in names if n not in SCHEMES and n != "config"]
    if unknown:
        raise McalError(
            f"--schemes: unknown scheme {unknown[0]!r}; named schemes are {', '.join(SCHEMES)}"
            " (or 'config' for the config's own list of positions)"
        )
    for flag, v in (
        ("--producer-risk", args.producer_risk),
        ("--consumer-risk", args.consumer_risk),
    ):
        if not 0.0 < v < 1.0:
            raise McalError(f"{flag} = {v:g}: a risk target must be in (0, 1)")
    specs = DEFAULT_SPECS
    if args.specs:
        try:
            specs = tuple(float(x) for x in args.specs.split(","))
        except ValueError:
            raise McalError(
                f"--specs = {args.specs!r}: expected numbers in arcsec, comma separated"
            ) from None
        if any(x < 0 or x != x for x in specs):
            raise McalError(f"--specs = {args.specs!r}: a levelling spec must be >= 0 arcsec")
    return names, specs


def _print_result(result, name: str, n_schemes: int, n_specs: int, samples: int) -> None:
    """The design's summary on stdout: each scheme's largest spec, the recommendation, the
    ranking, the binding constraint and the levers.
    """
    print(
        f"{name}: design over {n_schemes} scheme(s) × {n_specs} levelling specs × "
        f"{samples:,} calibrations, {result.elapsed_s:.1f} s"
    )
    for n, v in result.schemes.items():
        m = v.max_spec_arcsec
        print(
            f"  {n}: "
            + (
                "no spec is level enough (even a level table exceeds a target: noise and "
                "unit spread)"
                if m is None
                else f"levelling spec up to ±{m:g}″"
            )
        )
    print(f"  recommended: {result.recommended or 'none'}")
    print(
        f"  ranking at ±{result.reference_spec_arcsec:g}″ (by the worse risk over its target, "
        "then R_C, then R_P):"
    )
    for k, r in enumerate(result.ranking, 1):
        tur = f", smallest TUR {r.tur_min:.2g}" if r.tur_min is not None else ""
        print(
            f"    {k}. {r.scheme}: R_C {r.consumer_risk:.3g}, R_P {r.producer_risk:.3g} "
            f"({r.worst_over_target:.3g}× its target){tur}"
        )
    print(f"  binding: {result.binding}")
    for lever in result.levers:
        print(f"  lever: {lever}")


def main(args) -> int:
    """``mcal design`` with the parsed arguments.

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
    names, specs = _schemes_and_specs(args, campaign)
    with claim(args.output or campaign.folder("design"), "design", args) as folder:
        t0 = time.perf_counter()

        with from_spec(campaign.spec.compute, args.scheduler, folder.staging) as ex:
            result = design(
                resolve.campaign_setup(campaign),
                names,
                specs,
                args.samples,
                args.producer_risk,
                args.consumer_risk,
                resolve_workers(campaign.spec.inference.workers),
                executor=ex if ex.backend == "dask" else None,
                progress=Progress(f"mcal design {campaign.name}", unit="schemes"),
            )
        result = result.model_copy(update={"elapsed_s": round(time.perf_counter() - t0, 3)})
        pdf = None
        if not args.no_report:
            # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
            from ..report.design import render_design
            from ..report.pdf import pdf_bytes  # WeasyPrint (the report extra)

            pdf = pdf_bytes(render_design(result, campaign.name, campaign.sha256))
        run_id = {"command": "design", "name": campaign.name, "config_sha256": campaign.sha256}
        with atomic_outputs(folder, run_id) as temp:
            temp("design.json").write_text(result.to_json())
            if pdf is not None:
                temp("design.pdf").write_bytes(pdf)
    _print_result(result, campaign.name, len(names), len(specs), args.samples)
    print_outputs(temp)
    return 0
