"""``mcal calibrate CONFIG --raw FILE``: the station's units calibrated, calibration.json and
the certificates.
"""

from __future__ import annotations

from ..config import load_config
from ..errors import McalError
from ..io.calibration import write_calibration
from ..io.history import open_history
from ..parallel import pmap, resolve_workers
from ..workflow import calibrate
from .common import Progress, claim, print_outputs


def _lab_options(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise McalError(f"--lab {item!r}: expected key=value (e.g. --lab customer='ACME')")
        out[key.strip()] = value.strip()
    return out


def main(args) -> int:
    """``mcal calibrate`` with the parsed arguments.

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
    lab = _lab_options(args.lab)
    history = open_history(campaign.spec.history.url) if campaign.spec.history.url else None
    with claim(args.output or campaign.folder("calibrate"), "calibrate", args) as folder:
        result = calibrate(
            campaign,
            args.raw,
            lab=lab,
            attribution=False if args.no_attribution else None,
            progress=Progress(f"mcal calibrate {campaign.name} (attribution)", unit="units"),
            scheduler=args.scheduler,
            fit_progress=Progress(f"mcal calibrate {campaign.name} (fit)", unit="units"),
            staging=folder.staging,
        )
        certificates = summary = invalid = dccs = None
        if not args.no_report:
            # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
            from ..report.certificate import report_task, report_tasks
            from ..report.dcc import dcc_xml  # the report package loads WeasyPrint

            dccs = {u.serial: dcc_xml(u, result.file) for u in result.units if u.valid}
            p_invalid = float(campaign.spec.checks.p_invalid)
            jobs = report_tasks(result, campaign.resolved_yaml(), p_invalid, dccs)
            data = pmap(
                report_task,
                jobs,
                resolve_workers(campaign.spec.compute.workers),
                Progress("certificates and reports", unit="PDFs"),
            )
            made: dict[str, dict[str, bytes]] = {"certificate": {}, "invalid": {}}
            for (kind, serial, _), pdf in zip(jobs, data, strict=True):
                if kind == "summary":
                    summary = pdf
                else:
                    made[kind][serial] = pdf
            certificates, invalid = made["certificate"], made["invalid"]
        outputs = write_calibration(result, folder, certificates, summary, invalid, dccs)
    units = result.units
    counts = result.file.counts
    ok, bad = counts.get("conforms", 0), counts.get("invalid", 0)
    print(
        f"{campaign.name}: {len(units)} unit(s) from {args.raw}: {ok} meet the specification, "
        f"{len(units) - ok - bad} do not or are conditional"
        + (f", {bad} measurement(s) not valid (no certificate)" if bad else "")
        + f"; {result.file.run_info['elapsed_s']:.1f} s"
    )
    for u in units:
        if not u.valid:  # no results of a fit the checks rejected, no statement
            kinds = ", ".join(sorted({c.kind for c in u.invalid_checks}))
            print(f"  {u.serial}: measurement not valid ({kinds}): no certificate")
            for c in u.invalid_checks:
                print(f"    failed: {c.message}")
            continue
        d = u.decision
        assert d is not None  # a valid unit has its decision
        if d.conforms and not any(c.severity == "warning" for c in u.checks):
            continue
        verdict = f"; attribution: {u.verdict.verdict}" if u.verdict else ""
        failed = f" ({', '.join(d.failed)})" if d.failed else ""
        print(f"  {u.serial}: {d.statement}{failed}{verdict}")
        for c in u.checks:
            if c.severity == "warning":
                print(f"    warning: {c.message}")
    print_outputs(outputs)
    if history is not None:  # the committed folder, whole, in one transaction
        n = history.append_folder(folder.path)
        print(f"history {history.url}: {n} record(s) appended" + ("" if n else " (already stored)"))
    return 0
