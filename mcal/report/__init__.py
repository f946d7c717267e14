"""Reports: HTML with jinja2 (``render_*``), PDF with WeasyPrint (``write_pdf``).

Results never import this package; the report consumes saved results.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import require_extra
from ..io.atomic import atomic_outputs
from ..io.folder import OutputFolder

require_extra("report", "the PDF reports")

from .campaign import CampaignReport, from_folder, render_campaign  # noqa: E402
from .pdf import pdf_bytes, write_pdf  # noqa: E402
from .reproduction import render_reproduction  # noqa: E402

REPORT = "report.pdf"


def campaign_report_writer(result):
    """The report step of a run's atomic write.

    Parameters
    ----------
    result : CampaignResult
        The run (:func:`mcal.run`).

    Returns
    -------
    callable
        ``writer(temp)`` for :func:`mcal.io.results.write_results`: the PDF is rendered here,
        and the writer puts report.pdf into the folder's staging area, so that the report and
        the results land together or not at all.
    """
    rep = CampaignReport(
        summary=result.record,
        preview=result.preview,
        config_yaml=result.campaign.resolved_yaml(),
        config_spec=result.campaign.spec,
    )
    data = pdf_bytes(render_campaign(rep))

    def write(temp):
        temp(REPORT).write_bytes(data)

    return write


def rebuild_campaign_report(folder: OutputFolder | str | Path) -> Path:
    """``mcal report DIR``: rebuild DIR/report.pdf from the saved
    results, added to the run's manifest.

    Parameters
    ----------
    folder : OutputFolder, str or Path
        A ``mcal run`` folder, claimed by :func:`mcal.io.folder.claim` or a path claimed here.

    Returns
    -------
    Path
        The report's path.

    Raises
    ------
    InputError
        The folder holds no saved results of a run (:func:`mcal.io.results.read_results`).
    """
    path = folder.path if isinstance(folder, OutputFolder) else Path(folder)
    data = pdf_bytes(render_campaign(from_folder(path)))
    with atomic_outputs(folder, {"command": "report"}, merge=True) as temp:
        temp(REPORT).write_bytes(data)
    return temp.folder / REPORT


def write_reproduction_report(reproduction, folder: OutputFolder | str | Path) -> Path:
    """Write the seed-paper reproduction report.

    Parameters
    ----------
    reproduction : Reproduction
        ``mcal reproduce xu2019``'s result (:mod:`mcal.paper.reproduce`).
    folder : OutputFolder, str or Path
        ``mcal reproduce``'s folder: claimed, or a path claimed here.

    Returns
    -------
    Path
        ``folder/report.pdf``.
    """
    data = pdf_bytes(render_reproduction(reproduction))
    with atomic_outputs(folder, {"command": "reproduce", "paper": "xu2019"}) as temp:
        temp(REPORT).write_bytes(data)
    return temp.folder / REPORT


__all__ = [
    "CampaignReport",
    "campaign_report_writer",
    "rebuild_campaign_report",
    "render_campaign",
    "write_pdf",
    "write_reproduction_report",
]
