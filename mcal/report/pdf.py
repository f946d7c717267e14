"""HTML -> PDF with WeasyPrint, offline, written atomically.

Only ``data:`` URLs are fetched (the figures are embedded as data URLs). Every other URL —
``file:``, ``http:``, ``https:`` … — is refused without being opened, and the report renders
without that resource: a report never reads a local file or reaches the network, whatever text
a user put into it (user text reaches the templates only as autoescaped element content).

Fonts come from the system through fontconfig: DejaVu Sans for Latin and Greek text,
WenQuanYi Micro Hei for Chinese (both installed by ``make fonts`` where missing). WenQuanYi is
chosen over Noto Sans CJK because WeasyPrint subsets it in under a second where Noto's 16 MB
CFF font takes 3-5 s per face.

The user-agent style sheet is WeasyPrint's own HTML5 sheet with its universal pseudo-element
rules narrowed (:func:`ua_stylesheet`): ``::marker`` to ``li::marker`` and the footnote and
note rules left out. A selector with no element name is matched against every element, and
those five rules cost WeasyPrint's cascade a tenth of a certificate's time; mcal's reports
have no footnotes or notes and no list item but ``li``, and the pages they make are the same
box for box (tests/test_report.py).
"""

from __future__ import annotations

import functools
import io
import re
import shutil
import subprocess
import warnings
from pathlib import Path

from ..io.atomic import atomic_outputs

_CJK = re.compile("[\u3400-\u9fff\uf900-\ufaff]")


def _has_cjk(text: str) -> bool:
    return _CJK.search(text) is not None


@functools.cache
def cjk_font_available() -> bool:
    """True if fontconfig knows a font covering Chinese."""
    if shutil.which("fc-list") is None:
        return False
    out = subprocess.run(["fc-list", ":lang=zh", "family"], capture_output=True, text=True)
    return bool(out.stdout.strip())


#: The UA sheet's rules that :func:`ua_stylesheet` narrows: each is matched on every element
#: (no element name in its selector) and none makes a box in mcal's reports.
_NARROWED = {"::marker": "li::marker"}
_LEFT_OUT = (
    "::footnote-call",
    "::footnote-marker",
    "::note-call",
    "::note-marker",
    "::note-callback",
)


@functools.cache
def ua_stylesheet():
    """WeasyPrint's HTML5 user-agent style sheet with its universal pseudo-element rules
    narrowed to what mcal's reports can hold: ``::marker`` scoped to ``li`` (the only list
    items), the footnote and note rules left out (no report floats a footnote or makes a note).

    Returns
    -------
    weasyprint.CSS or None
        The narrowed sheet, once per process; None where the installed WeasyPrint's sheet
        does not have these rules exactly once each (another version): then its own sheet is
        used unchanged.
    """
    from weasyprint import CSS
    from weasyprint.css.counters import CounterStyle
    from weasyprint.html import UA

    kept, found = [], {key: 0 for key in (*_NARROWED, *_LEFT_OUT)}
    for line in UA.split("\n"):
        selector, brace, rest = line.partition(" {")
        if brace and selector in found:
            found[selector] += 1
            if selector in _LEFT_OUT:
                continue
            line = _NARROWED[selector] + brace + rest
        kept.append(line)
    if any(n != 1 for n in found.values()):
        return None
    return CSS(string="\n".join(kept), counter_style=CounterStyle())


@functools.cache
def _report_html():
    """WeasyPrint's ``HTML`` class, with :func:`ua_stylesheet` where it applies."""
    from weasyprint import HTML

    sheet = ua_stylesheet()
    if sheet is None:
        return HTML

    class ReportHTML(HTML):
        def _ua_stylesheets(self, forms=False):
            return [sheet, *super()._ua_stylesheets(forms)[1:]]

    return ReportHTML


def html_document(html: str, url_fetcher=None):
    """WeasyPrint's ``HTML`` of a report, with :func:`ua_stylesheet`.

    Parameters
    ----------
    html : str
        From :mod:`.render`.
    url_fetcher : optional
        WeasyPrint's URL fetcher (default :func:`data_only_fetcher`).

    Returns
    -------
    weasyprint.HTML
    """
    return _report_html()(string=html, url_fetcher=url_fetcher or data_only_fetcher())


def data_only_fetcher():
    """WeasyPrint's URL fetcher, for ``data:`` URLs only (the figures); any other URL raises
    ``ValueError`` before anything is opened, and WeasyPrint renders without the resource.
    """
    from weasyprint.urls import URLFetcher

    class DataOnlyFetcher(URLFetcher):
        def fetch(self, url, headers=None):
            if not url[:5].lower() == "data:":
                raise ValueError(
                    f"mcal's reports open no URL ({url[:60]!r}); figures are embedded as data:"
                )
            return super().fetch(url, headers)

    return DataOnlyFetcher(allowed_protocols={"data"}, fail_on_errors=False)


def pdf_bytes(html: str, variant: str | None = None, attachments=None) -> bytes:
    """Render an HTML string (from :mod:`.render`) to PDF bytes.

    Parameters
    ----------
    variant : str, optional
        WeasyPrint's ``pdf_variant`` (``'pdf/a-3b'`` for the archival certificates).
    attachments : list of (name, bytes, description, relationship), optional
        Embedded files; in PDF/A-3 they are associated files with that AFRelationship
        (``Source``, ``Data``, ``Supplement``…).
    """
    if _has_cjk(html) and not cjk_font_available():
        warnings.warn(
            "no font with Chinese glyphs is installed; Chinese text in the report will show as "
            "boxes (install fonts-wqy-microhei, or run 'make fonts')",
            stacklevel=2,
        )
    fetcher = data_only_fetcher()
    options: dict = {}
    if variant is not None:
        options["pdf_variant"] = variant
    if attachments:
        from weasyprint import Attachment

        options["attachments"] = [
            Attachment(
                file_obj=io.BytesIO(data),
                name=name,
                description=description,
                relationship=relationship,
                url_fetcher=fetcher,
            )
            for name, data, description, relationship in attachments
        ]
        options["finisher"] = _unique_associated_files
    return html_document(html, fetcher).write_pdf(**options)


def _unique_associated_files(document, pdf) -> None:
    """WeasyPrint 70 lists each associated file twice in the catalog's /AF (once from the
    embedded-files name tree, once from the file specifications); keep one of each.
    """
    af = pdf.catalog.get("AF")
    if af:
        unique = list(dict.fromkeys(af))
        del af[:]
        af.extend(unique)


def write_pdf(html: str, path: str | Path, identity: dict | None = None) -> Path:
    """Write HTML as a PDF, replacing any old file atomically, added to the
    folder's manifest (the folder's other files are kept).

    Parameters
    ----------
    html : str
        From :mod:`.render`.
    path : str or Path
        The PDF's path.
    identity : dict, optional
        The writing command for the manifest (default ``{'command': 'report'}``, which may add a
        report to a ``mcal run`` folder).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    data = pdf_bytes(html)
    with atomic_outputs(path.parent, identity or {"command": "report"}, merge=True) as temp:
        temp(path.name).write_bytes(data)
    return path
