"""jinja2 rendering of the reports to HTML strings (no PDF engine needed).

Templates ship as package data (``mcal/report/templates``) and are rendered with
``autoescape=True``: a serial or a description holding markup comes out as text.
"""

from __future__ import annotations

import base64
import datetime as _dt
import functools

import jinja2

from .._version import __version__
from . import format as fmt


@functools.cache
def environment() -> jinja2.Environment:
    """The jinja2 environment of the shipped templates (autoescaped)."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("mcal.report", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters.update(mc=fmt.mc, sig=fmt.sig, pct=fmt.percent)
    env.globals.update(version=__version__)
    return env


def svg_data_url(svg: str) -> str:
    """An SVG string as a data URL for ``<img src>`` (offline, no file).

    Parameters
    ----------
    svg : str
        The SVG document.

    Returns
    -------
    str
        ``data:image/svg+xml;base64,…``.
    """
    return "data:image/svg+xml;base64," + base64.b64encode(svg.encode("utf-8")).decode("ascii")


def png_data_url(png: bytes) -> str:
    """PNG bytes as a data URL for ``<img src>``.

    Parameters
    ----------
    png : bytes
        The PNG image.

    Returns
    -------
    str
        ``data:image/png;base64,…``.
    """
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def issued_now() -> str:
    """The issue time stamp printed on reports (UTC, to the minute)."""
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")


def render(template: str, **context) -> str:
    """Render a report template (autoescaped: user text reaches the HTML only as
    escaped element content).

    Parameters
    ----------
    template : str
        A file of the templates folder (``'certificate.html'``, …).
    **context
        The template's variables.

    Returns
    -------
    str
        The HTML.
    """
    return environment().get_template(template).render(**context)
