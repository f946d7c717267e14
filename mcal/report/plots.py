"""Report figures (matplotlib's object-oriented ``Figure`` API, no pyplot: importing mcal
never changes a notebook's backend) as deterministic SVG strings.

Text is drawn as paths (``svg.fonttype = 'path'``), so the figures need no font at display
time, and the SVG carries no date and a fixed hash salt: the same data gives the same bytes.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Sequence
from typing import Any

import matplotlib
import matplotlib.ticker
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from ..physics.coefficients import COEFFICIENTS, RAD_TO_ARCSEC
from ..physics.rotations import tilt_magnitude


def _subplots(nrows=1, ncols=1, figsize=None, **kw):
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


_STYLE: dict[Any, Any] = {  # matplotlib rcParams
    "svg.fonttype": "path",
    "svg.hashsalt": "mcal",
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.2,
}
LIMIT_COLOUR = "#c0392b"
BAR_COLOUR = "#2e6da4"
AXIS_STYLES = {"x": ("#1f77b4", "o", "-"), "y": ("#2ca02c", "s", "--"), "z": ("#d62728", "^", ":")}


def to_png(fig, dpi: int = 200, tight: bool = True) -> bytes:
    """PNG bytes of a figure (for dense scatter plots), with no time stamp in the
    metadata.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    dpi : int
        Resolution [dots per inch].
    tight : bool
        Crop to the drawn area; False for a figure already laid out (one draw instead of two).

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    if tight:
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None}, bbox_inches="tight")
        return buf.getvalue()
    # Drawn on the figure's own Agg canvas and written as RGB at zlib level 1: WeasyPrint
    # decodes every PNG and writes it again (an RGBA one as two images, colour and alpha), so
    # matplotlib's RGBA at level 6 was encoded three times over for one page
    # (docs/performance.md). The figure is opaque; a transparent one keeps its alpha.
    canvas = FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    canvas.draw()
    rgba = canvas.buffer_rgba()
    image = Image.frombuffer("RGBA", (rgba.shape[1], rgba.shape[0]), rgba, "raw", "RGBA", 0, 1)
    if np.asarray(rgba)[..., 3].min() == 255:
        image = image.convert("RGB")  # in C: a strided numpy view was copied first, ~10 ms
    image.save(buf, format="png", compress_level=1, dpi=(dpi, dpi))
    return buf.getvalue()


def to_svg(fig, raster_dpi: float | None = None) -> str:
    """The figure as inline SVG text.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    raster_dpi : float, optional
        The resolution of its rasterised artists, where it has any [dpi].

    Returns
    -------
    str
        The figure as inline SVG.
    """
    buf = io.StringIO()
    dpi = {} if raster_dpi is None else {"dpi": raster_dpi}  # the rasterised artists' only
    fig.savefig(
        buf, format="svg", metadata={"Date": None, "Creator": "mcal"}, bbox_inches="tight", **dpi
    )
    text = buf.getvalue()
    return text[text.index("<svg") :]


def error_histograms(coefficients: dict, unit_of: dict) -> str:
    """4×3 grid: the error distribution of each coefficient with its
    tolerance limits, drawn on the error axis (limit − nominal, or the limit itself for E).

    Parameters
    ----------
    coefficients : dict of str to CoefficientSummary
        A run's summary per coefficient (histogram, lower, upper, nominal).
    unit_of : dict of str to str
        Each coefficient's unit, for the axes.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, axes = _subplots(4, 3, figsize=(7.0, 7.6))
        for ax, name in zip(axes.ravel(), COEFFICIENTS, strict=True):
            c = coefficients[name]
            h = c.histogram
            counts = np.asarray(h.counts, dtype=float)
            if len(counts) and h.hi > h.lo:
                edges = np.linspace(h.lo, h.hi, len(counts) + 1)
                ax.stairs(counts, edges, fill=True, color=BAR_COLOUR, alpha=0.8)
            else:
                ax.axvline(c.mean_err, color=BAR_COLOUR, lw=2)
            # Limits on the estimate, shown as error = limit − true (nominal here).
            centre = c.nominal
            for limit in (c.lower, c.upper):
                if limit is not None:
                    ax.axvline(limit - centre, color=LIMIT_COLOUR, ls="--", lw=1)
            ax.set_title(f"{name} [{unit_of[name]}]")
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
            ax.set_yticks([])
        fig.supxlabel("error (estimate − true); dashed: tolerance limits")
        fig.tight_layout()
        return to_svg(fig)


def errors_vs_tilt(preview, unit_of: dict) -> bytes:
    """4×3 grid: each coefficient's error against the tilt magnitude
    (preview samples), as a 200 dpi PNG (thousands of points would make a slow vector figure).

    Parameters
    ----------
    preview : pandas.DataFrame
        The run's preview samples (true tilt [arcsec] and each coefficient's error).
    unit_of : dict of str to str
        Each coefficient's unit.

    Returns
    -------
    bytes
        The PNG.
    """
    a = preview["tilt_alpha_arcsec"].to_numpy() / RAD_TO_ARCSEC
    b = preview["tilt_beta_arcsec"].to_numpy() / RAD_TO_ARCSEC
    mag = tilt_magnitude(a, b) * RAD_TO_ARCSEC
    with matplotlib.rc_context(_STYLE):
        fig, axes = _subplots(4, 3, figsize=(7.0, 7.6), sharex=True)
        for ax, name in zip(axes.ravel(), COEFFICIENTS, strict=True):
            ax.plot(
                mag,
                preview[f"err_{name}"].to_numpy(),
                ".",
                ms=1.5,
                alpha=0.4,
                color=BAR_COLOUR,
            )
            ax.set_title(f"{name} [{unit_of[name]}]")
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
        fig.supxlabel("tilt magnitude arccos(cos α cos β) [arcsec]")
        fig.supylabel("error (estimate − true)")
        fig.tight_layout()
        return to_png(fig, tight=False)  # laid out by tight_layout: one draw fewer


def sweep_curves(
    values: Sequence[float],
    series: dict,
    ylabel: str,
    title: str,
    limit: float | None = None,
    xlabel: str = "tilt [arcsec]",
    se: dict | None = None,
) -> str:
    """Curves on log axes against the swept tilt (the paper's Figs. 5-7).

    A value within 2 s.e. of zero is noise, not a result: it is not drawn as a point, and the
    2-s.e. level is drawn as a dotted line (the band below it is noise).

    Parameters
    ----------
    values : sequence of float
        The sweep's values [arcsec].
    series : dict of str to sequence of float
        Label ('x', 'y', 'z' or a name) to values; their absolute values are plotted (zeros
        left out on the log axis).
    ylabel, title : str
        The axis label and title.
    limit : float, optional
        A tolerance drawn as a horizontal line.
    xlabel : str
        The x axis label.
    se : dict, optional
        Monte Carlo standard errors, keyed as ``series``.

    Returns
    -------
    str
        The figure as inline SVG.

    References
    ----------
    Xu et al. 2019, Figs. 5-7.
    """
    x = np.asarray(values, dtype=float)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(6.6, 3.0))
        ax = fig.add_subplot()
        plotted = False
        for k, (label, y) in enumerate(series.items()):
            y = np.abs(np.asarray(y, dtype=float))
            colour, marker, ls = AXIS_STYLES.get(label[-1:], (f"C{k}", "o", "-"))
            keep = (y > 0) & (x > 0)
            if se is not None:
                band = 2 * np.abs(np.asarray(se[label], dtype=float))
                keep &= y > band
                if np.any(band > 0):
                    ax.plot(
                        x,
                        np.where(band > 0, band, np.nan),
                        ls=":",
                        lw=0.8,
                        color=colour,
                        label=f"{label}: 2 s.e.",
                    )
                    plotted = True
            plotted |= bool(keep.any())
            ax.plot(x[keep], y[keep], marker=marker, ms=3, ls=ls, color=colour, label=label)
        if limit is not None:
            ax.axhline(limit, color=LIMIT_COLOUR, ls="--", lw=1, label=f"limit {limit:g}")
        ax.set_xscale("log")
        if plotted or limit is not None:
            ax.set_yscale("log")
        else:
            ax.text(
                0.5,
                0.5,
                "every value is exactly 0",
                transform=ax.transAxes,
                ha="center",
                va="center",
            )
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(ncol=3, loc="best")
        fig.tight_layout()
        return to_svg(fig)


def paper_vs_mcal(
    x, paper: dict, mcal: dict, ylabel: str, title: str, limit: float | None = None
) -> str:
    """Log-log curves: mcal's values as lines, the paper's printed values
    as markers.

    Parameters
    ----------
    x : sequence of float
        The tilt values [arcsec].
    paper, mcal : dict of str to sequence of float
        Label to values, the paper's (Table 1) and mcal's.
    ylabel, title : str
        The axis label and title.
    limit : float, optional
        A tolerance drawn as a horizontal line.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    x = np.asarray(x, dtype=float)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(6.6, 3.1))
        ax = fig.add_subplot()
        for label, y in mcal.items():
            y = np.abs(np.asarray(y, dtype=float))
            colour, marker, ls = AXIS_STYLES[label[-1]]
            keep = y > 0
            ax.plot(x[keep], y[keep], ls=ls, color=colour, label=f"mcal {label}")
        for label, y in paper.items():
            y = np.abs(np.asarray(y, dtype=float))
            colour, marker, ls = AXIS_STYLES[label[-1]]
            keep = y > 0
            ax.plot(
                x[keep],
                y[keep],
                marker=marker,
                ls="none",
                ms=4,
                mfc="none",
                color=colour,
                label=f"paper {label}",
            )
        if limit is not None:
            ax.axhline(limit, color=LIMIT_COLOUR, ls="--", lw=1, label=f"limit {limit:g}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("tilt α = β = γ [arcsec]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(ncol=3, fontsize=6)
        fig.tight_layout()
        return to_svg(fig)


def axis_series(entries: list, key, names: Sequence[str]) -> dict:
    """One series per coefficient name across a sweep's entries.

    Parameters
    ----------
    entries : list
        The sweep's run entries.
    key : callable
        ``key(entry, name)``, the value plotted.
    names : sequence of str
        Coefficient names.

    Returns
    -------
    dict of str to list
        ``{name: [key(entry, name) for each entry]}``.
    """
    return {n: [key(e, n) for e in entries] for n in names}


def corner(
    samples: np.ndarray,
    labels: Sequence[str],
    levels: Sequence[float] = (0.5, 0.9),
    truths: Sequence[float] | None = None,
    spec: float | None = None,
) -> bytes:
    """A corner plot of posterior samples with explicit credible levels, as PNG.

    Drawn by the ``corner`` package on mcal's own figure: the 2-D panels show contours enclosing
    ``levels`` of the posterior mass (from a 40-bin histogram, highest density first, no
    smoothing), the diagonal the marginal histograms; the ±spec lines are drawn where they do
    not squash the data, the axes widened to show them (:func:`_corner_ranges`). Drawn on the
    process's figure of that size when no other thread holds it (:func:`_corner_figure`).

    Parameters
    ----------
    samples : ndarray[n, d]
        Posterior draws (tilt angles [arcsec]).
    labels : sequence of str
        The d axis labels.
    levels : sequence of float
        The credible levels of the contours.
    truths : sequence of float, optional
        True values, marked (validation plots).
    spec : float, optional
        The levelling spec [arcsec].

    Returns
    -------
    bytes
        The PNG.
    """
    import corner as corner_package

    samples = np.asarray(samples, dtype=float)
    d = samples.shape[1]
    ranges, views, shown = _corner_ranges(samples, spec)
    reuse = ranges is not None and _CORNER_LOCK.acquire(blocking=False)
    try:
        with matplotlib.rc_context(_STYLE):
            fig = _corner_figure(d) if reuse else _new_corner_figure(d)
            axes = np.asarray(fig.axes).reshape(d, d)
            corner_package.corner(
                samples,
                bins=40,
                range=ranges,  # the samples' extremes; None (no spread): corner refuses them
                labels=list(labels),
                levels=tuple(levels),
                truths=None if truths is None else list(truths),
                truth_color="k",
                fig=fig,
                color=BAR_COLOUR,
                max_n_ticks=4,
                plot_density=False,
                no_fill_contours=True,
                data_kwargs={"ms": 1, "color": "#999999", "alpha": 0.3},
                hist_kwargs={"histtype": "stepfilled", "alpha": 0.8, "color": BAR_COLOUR},
            )
            for i, (view, lines) in enumerate(zip(views, shown, strict=True)):
                for s in lines:
                    axes[i, i].axvline(s, color=LIMIT_COLOUR, ls="--", lw=1)
                for ax in axes[i:, i]:  # the angle's column, widened to show its spec lines
                    ax.set_xlim(view)
                for ax in axes[i, :i]:  # and its row
                    ax.set_ylim(view)
            # fixed margins instead of tight_layout (a whole extra draw), 150 dpi (990 px for
            # the 6.6″ figure): the corner plot was 1.0 s of each acceptance PDF's 1.9 s
            fig.subplots_adjust(
                left=0.12, bottom=0.12, right=0.98, top=0.98, wspace=0.08, hspace=0.08
            )
            return to_png(fig, dpi=150, tight=False)
    finally:
        if reuse:
            _CORNER_LOCK.release()


def _corner_ranges(samples: np.ndarray, spec: float | None):
    """Each angle's range on the corner plot, its axis limits and the ±spec lines drawn.

    The histograms' bins span the samples' extremes (corner's own default). A spec line is
    drawn where it falls within one span of the samples (where it does not squash them), and
    the axis limits are the extremes widened to show it, 2 % of the width beyond the line,
    the same on every panel of the angle's column and row (left to itself on mcal's figure,
    corner widened each panel's autoscaled limits on its own, and a column did not line up).

    Returns
    -------
    ranges : list of [lo, hi], or None
        The bins' ranges; None where an angle has no spread (corner refuses the samples).
    views : list of [lo, hi]
        The axis limits (empty with no ranges).
    shown : list of tuple of float
        The spec lines per angle (empty with no ranges).
    """
    lo, hi = samples.min(axis=0), samples.max(axis=0)
    if not np.all(lo < hi):
        return None, [], []
    ranges, views, shown = [], [], []
    for a, b in zip(lo.tolist(), hi.tolist(), strict=True):
        span = b - a
        near = () if spec is None else (-spec, spec)
        lines = tuple(s for s in near if a - span <= s <= b + span)
        left, right = min([a, *lines]), max([b, *lines])
        pad = 0.02 * (right - left)
        ranges.append([a, b])
        views.append([left - pad if left < a else a, right + pad if right > b else b])
        shown.append(lines)
    return ranges, views, shown


#: One corner figure per process and size, cleared and drawn again for each acceptance report:
#: making its d² axes and their ticks was more than half of a corner plot's time
#: (docs/performance.md). The lock keeps a second thread to a figure of its own.
_CORNER_FIGURES: dict[int, Figure] = {}
_CORNER_LOCK = threading.Lock()


def _new_corner_figure(d: int) -> Figure:
    """A d × d grid of axes, 2.2″ a panel."""
    return _subplots(d, d, figsize=(2.2 * d, 2.2 * d))[0]


def _corner_figure(d: int) -> Figure:
    """The process's d × d corner figure with every artist of its last plot removed (axes,
    spines and ticks kept); made on first use, under the caller's rcParams.
    """
    fig = _CORNER_FIGURES.get(d)
    if fig is None:
        fig = _CORNER_FIGURES[d] = _new_corner_figure(d)
        return fig
    for ax in fig.axes:
        for artist in [
            *ax.lines,
            *ax.collections,
            *ax.patches,
            *ax.texts,
            *ax.images,
            *ax.tables,
            *ax.artists,
        ]:
            artist.remove()
    return fig


def risk_curves(curves: dict, targets: dict) -> str:
    """The joint producer's and consumer's risks against the levelling spec,
    one line per scheme with its ±2 s.e. band, the targets dashed; log-log (spec 0 left out).

    Parameters
    ----------
    curves : dict of str to list
        Per scheme, its risk rows (``spec_arcsec`` and the risks as Monte Carlo rate records).
    targets : dict
        The joint risk targets: ``producer_risk`` and ``consumer_risk``.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, axes = _subplots(1, 2, figsize=(7.0, 3.0))
        for ax, key, title in (
            (axes[0], "producer_risk", "producer's risk R_P (joint)"),
            (axes[1], "consumer_risk", "consumer's risk R_C (joint)"),
        ):
            drawn = False
            for k, (name, rows) in enumerate(curves.items()):
                x = np.array([r["spec_arcsec"] for r in rows])
                y = np.array([r[key]["rate"] for r in rows])
                se = np.array([r[key]["se"] or 0.0 for r in rows])
                keep = (x > 0) & (y > 0)
                if not keep.any():
                    continue
                drawn = True
                colour = f"C{k}"
                ax.plot(x[keep], y[keep], marker="o", ms=2.5, color=colour, label=name)
                lo = np.maximum(y - 2 * se, 0.5 * y)
                ax.fill_between(
                    x[keep], lo[keep], (y + 2 * se)[keep], color=colour, alpha=0.15, lw=0
                )
            if not drawn:
                ax.text(
                    0.5,
                    0.5,
                    "0 at every spec and scheme",
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                )
            ax.axhline(targets[key], color=LIMIT_COLOUR, ls="--", lw=1, label="target")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("levelling spec ± [arcsec]")
            ax.set_title(title)
        axes[0].legend(loc="best", fontsize=6)
        fig.tight_layout()
        return to_svg(fig)


#: The most units :func:`fleet_strip` draws as vector paths: beyond it the markers and bars are
#: one image at :data:`RASTER_DPI` inside the SVG (matplotlib's mixed-mode rendering; the axes,
#: limits and text stay vector). WeasyPrint draws SVG in Python, a path at a time: 200 units'
#: 7200 paths took 7 s of a 5 s summary's profile, the image a few milliseconds.
FLEET_VECTOR_UNITS = 40
#: The resolution of the rasterised parts of an SVG figure [dpi].
RASTER_DPI = 200


def fleet_strip(units, names: Sequence[str], lower, upper, group: str) -> str:
    """Each coefficient of a group across a fleet, as (value − centre) /
    half-width of its tolerance (±1 = the limits), one column per coefficient; error bars ±U.
    Coefficients without a tolerance are drawn in their own units, centred on the fleet's median.

    Parameters
    ----------
    units : list of UnitCalibration
        The valid units.
    names : sequence of str
        The group's coefficient names.
    lower, upper : ndarray[12]
        The tolerance limits, ±inf where unchecked.
    group : str
        The group's name (k0, k1, E), for the title.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, ax = _subplots(figsize=(6.6, 2.4))
        raster = len(units) > FLEET_VECTOR_UNITS  # one embedded image, not a path per bar
        scaled_any = False
        for k, n in enumerate(names):
            i = COEFFICIENTS.index(n)
            v = np.array([u.coefficients[n].value for u in units])
            U = np.array([u.coefficients[n].U for u in units])
            if np.isfinite(lower[i]) and np.isfinite(upper[i]):
                c, h = 0.5 * (upper[i] + lower[i]), 0.5 * (upper[i] - lower[i])
                scaled_any = True
            else:
                c, h = float(np.median(v)), float(np.max(np.abs(v - np.median(v))) or 1.0)
            x = k + np.linspace(-0.25, 0.25, len(v)) if len(v) > 1 else np.array([k])
            y, dy = (v - c) / h, U / h
            bars = ax.errorbar(x, y, yerr=dy, fmt="o", ms=2.5, lw=0.6, color=BAR_COLOUR)
            for artist in bars.get_children():
                artist.set_rasterized(raster)
        if scaled_any:
            for y in (-1, 1):
                ax.axhline(y, color=LIMIT_COLOUR, ls="--", lw=0.8)
        ax.set_xticks(range(len(names)), list(names))
        ax.set_ylabel("(value − centre) / half-tolerance")
        ax.set_title(f"{group} across the fleet (bars ±U; dashed: tolerance limits)")
        return to_svg(fig, RASTER_DPI if raster else None)


def allan_deviation(curves: Sequence[tuple[str, dict]], unit: str) -> str:
    """The Allan deviation per accelerometer, log-log, with the
    white-noise line N/√τ and the minimum (the recommended dwell) of the first curve marked. One
    unit's certificate draws one curve per axis; the fleet summary every unit's.

    Parameters
    ----------
    curves : sequence of (str, dict)
        ``(label, noise)``; ``noise`` maps x, y, z to an
        :class:`~mcal.analysis.calibration.results.AllanNoise`.
    unit : str
        The output's unit.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, axes = _subplots(1, 3, figsize=(6.6, 2.3), sharey=True)
        for ax, axis in zip(axes, "xyz", strict=True):
            colour = AXIS_STYLES[axis][0]
            for k, (_, noise) in enumerate(curves):
                a = noise.get(axis)
                if a is None:
                    continue
                tau, adev = np.asarray(a.taus_s), np.asarray(a.adev)
                ax.loglog(tau, adev, color=colour, lw=1.2 if k == 0 else 0.5,
                          alpha=1.0 if len(curves) == 1 else 0.5)  # fmt: skip
                if k == 0 and len(curves) == 1:
                    ax.loglog(tau, a.white / np.sqrt(tau), color="0.4", ls="--", lw=0.8)
                    ax.plot([a.tau_min_s], [a.adev_min], "o", color=LIMIT_COLOUR, ms=3.5)
            ax.set_title(f"accelerometer {axis}")
            ax.set_xlabel("τ [s]")
        axes[0].set_ylabel(f"Allan deviation [{unit}]")
        return to_svg(fig)


def temperature_fit(model, points: dict) -> str:
    """A unit's bias and scale factor against temperature: each run's
    value ±U and the fitted model, its reference temperature marked.

    Parameters
    ----------
    model : TemperatureModel
        :class:`~mcal.analysis.calibration.results.TemperatureModel`.
    points : dict
        Coefficient name to (T [°C], values, U) arrays.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, axes = _subplots(2, 3, figsize=(6.6, 3.6))
        for ax, (name, c) in zip(axes.ravel(), model.coefficients.items(), strict=True):
            T, v, U = points[name]
            ax.errorbar(T, v, yerr=U, fmt="o", ms=3, lw=0.8, color=BAR_COLOUR)
            grid = np.linspace(min(T.min(), model.reference_c), max(T.max(), model.reference_c))
            x = grid - model.reference_c
            fit = c.at_reference + c.slope * x + (c.quadratic or 0.0) * x**2
            ax.plot(grid, fit, color="0.3", lw=0.9)
            ax.axvline(model.reference_c, color=LIMIT_COLOUR, ls=":", lw=0.8)
            ax.set_title(f"{name} [{c.unit}], {'quadratic' if c.order == 2 else 'linear'}", pad=9)
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
        for ax in axes[1]:
            ax.set_xlabel("temperature [°C]")
        fig.tight_layout()
        return to_svg(fig)


def control_chart(
    chart, sessions: Sequence[str], angle: str, spec: float | None, ylabel: str | None = None
) -> str:
    """One angle's individuals and EWMA charts over a table's sessions,
    with half the levelling spec where given.

    Parameters
    ----------
    chart : Chart
        :class:`~mcal.analysis.control.Chart`.
    sessions : sequence of str
        The sessions' labels, in time order.
    angle : str
        The angle charted (α, β), or the quantity's name.
    spec : float, optional
        The levelling spec [arcsec].
    ylabel : str, optional
        The axis label for another quantity (a reference unit's coefficient).

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, ax = _subplots(figsize=(6.6, 2.4))
        x = np.arange(len(sessions))
        point = "session" if ylabel is None else "calibration"
        ax.plot(x, chart.values, "o", ms=3, color=BAR_COLOUR, label=point)
        for y in (chart.ucl, chart.lcl):
            ax.axhline(y, color=LIMIT_COLOUR, ls="--", lw=0.8)
        ax.axhline(chart.centre, color="0.5", lw=0.6)
        ax.plot(x, chart.ewma, color="0.2", lw=1.0, label="EWMA")
        ax.plot(x, chart.ewma_ucl, color="0.2", ls=":", lw=0.7)
        ax.plot(x, chart.ewma_lcl, color="0.2", ls=":", lw=0.7)
        if spec:
            for y in (spec / 2, -spec / 2):
                ax.axhline(y, color=LIMIT_COLOUR, ls=":", lw=0.9)
        bad = chart.shewhart_alarm | chart.ewma_alarm | chart.spec_alarm
        ax.plot(x[bad], chart.values[bad], "o", ms=4.5, mfc="none", color=LIMIT_COLOUR)
        step = max(1, len(sessions) // 10)
        ax.set_xticks(x[::step], [s[:10] for s in sessions][::step], rotation=30, ha="right")
        ax.set_ylabel(f"{angle} [″]" if ylabel is None else ylabel)
        ax.legend(loc="upper left")
        fig.tight_layout()
        return to_svg(fig)


def budget_pareto(shares: dict, labels: Sequence[str]) -> str:
    """Pareto-style chart: per group, each source's share of the error
    variance (bars, largest first) and the cumulative share (line).

    Parameters
    ----------
    shares : dict of str to sequence of float
        Per group, each source's share (fractions summing to about 1).
    labels : sequence of str
        The sources' labels.

    Returns
    -------
    str
        The figure as inline SVG.
    """
    with matplotlib.rc_context(_STYLE):
        fig, axes = _subplots(1, len(shares), figsize=(7.0, 2.6))
        axes = np.atleast_1d(axes)
        for ax, (group, share) in zip(axes, shares.items(), strict=True):
            order = np.argsort(share)[::-1]
            x = np.arange(len(order))
            ax.bar(x, np.asarray(share)[order], color=BAR_COLOUR)
            ax.plot(x, np.cumsum(np.asarray(share)[order]), color=LIMIT_COLOUR, marker="o", ms=2)
            ax.set_xticks(x, [labels[i] for i in order], rotation=60, ha="right")
            ax.set_ylim(0, 1.05)
            ax.set_title(group)
        axes[0].set_ylabel("share of the variance")
        fig.tight_layout()
        return to_svg(fig)
