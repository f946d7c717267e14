"""``mcal infer CONFIG --measured/--raw FILE``: attribution, verdict.json and the acceptance
PDFs.
"""

from __future__ import annotations

from ..analysis.attribution.wording import pct
from ..config import load_config
from ..errors import McalError
from ..io.history import open_history
from ..io.verdicts import write_inference
from ..parallel import pmap
from ..workflow import infer
from .common import Progress, claim, print_outputs


def main(args) -> int:
    """``mcal infer`` with the parsed arguments.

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
    if args.pool_by is not None:
        campaign = campaign.with_overrides({"inference.pool_by": args.pool_by})
    if args.measured is None and args.raw is None:
        raise McalError("mcal infer needs --measured FILE, --raw FILE or both")
    history = open_history(campaign.spec.history.url) if campaign.spec.history.url else None
    with claim(args.output or campaign.folder("infer"), "infer", args) as folder:
        result = infer(
            campaign,
            args.measured,
            args.raw,
            progress=Progress(f"mcal infer {campaign.name}", unit="units"),
            scheduler=args.scheduler,
            staging=folder.staging,
        )
        pdfs = None
        if not args.no_report:
            # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
            from ..report.acceptance import acceptance_pdf_task

            source = ", ".join(str(x) for x in (args.measured, args.raw) if x)
            head = result.file.model_copy(update={"units": {}})  # a report needs only its unit
            tasks = [(u, head, source) for u in result.units]
            data = pmap(
                acceptance_pdf_task,
                tasks,
                result.problem.sampler.workers,
                Progress("acceptance reports", unit="PDFs"),
            )
            pdfs = {u.verdict.serial: d for u, d in zip(result.units, data, strict=True)}
        outputs = write_inference(result, folder, pdfs)
    source = args.measured or args.raw
    print(
        f"{campaign.name}: {len(result.units)} unit(s) from {source}, "
        f"{result.file.run_info['elapsed_s']:.1f} s"
    )

    for v in result.verdicts:
        changed = f"; changed: {', '.join(v.changed)}" if v.changed else ""
        failed = f"; failed: {', '.join(v.failed)}" if v.failed else ""
        if v.withheld:
            numbers = f"probabilities withheld: {v.withheld}"
        else:
            numbers = (
                f"P(table beyond spec) = {pct(v.p_tilt_beyond_spec)}, "
                f"P(out of tolerance) = {pct((v.p_out_of_tolerance or {}).get('any'))}"
            )
        print(f"  {v.serial}: {v.verdict}  ({numbers}{changed}{failed})")
    for p in result.file.pools:
        if len(p.units) > 1:
            left = f"; left out (fit check): {', '.join(p.excluded)}" if p.excluded else ""
            robust = "" if p.table_state_robust is not False else "; depends on the priors"
            print(
                f"  pool {p.label}: {len(p.units)} units, table {p.table_state} "
                f"(P(beyond spec | all {len(p.units)} units) = {pct(p.p_tilt_beyond_spec)}"
                f"{robust}){left}"
            )
    print_outputs(outputs)
    if history is not None:  # the committed folder, whole, in one transaction
        n = history.append_folder(folder.path)
        print(f"history {history.url}: {n} record(s) appended" + ("" if n else " (already stored)"))
    return 0
