"""The workflow on top: a campaign in, its runs and summary out.

``run(campaign)`` performs one engine run per sweep value (each with its own random stream)
and assembles the :class:`CampaignResult`. Nothing here writes files; see :mod:`mcal.io`.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import pandas as pd

from . import __version__
from .analysis.summary import summarise_run
from .config.campaign import Campaign
from .engine.simulate import SimulationResult, simulate


@dataclass(frozen=True)
class CampaignResult:
    """The result of :func:`run` (frozen).

    Attributes
    ----------
    campaign : Campaign
    runs : list[SimulationResult]
        One per sweep value (one without a sweep).
    samples : pandas.DataFrame or None
        DESIGN §3 columns (plus ``sweep_value`` for a sweep); None if ``output.samples`` is
        false.
    preview : pandas.DataFrame
        The first samples of each run (always kept, for plots).
    summary : dict
        The content of summary.json.
    """

    campaign: Campaign
    runs: list[SimulationResult] = field(repr=False)
    samples: pd.DataFrame | None = field(repr=False)
    preview: pd.DataFrame = field(repr=False)
    summary: dict = field(repr=False)


def _with_sweep(frame: pd.DataFrame | None, value) -> pd.DataFrame | None:
    if frame is None or value is None:
        return frame
    frame = frame.copy()
    frame.insert(0, "sweep_value", value)
    return frame


def run(campaign: Campaign, progress: Callable[[int, int], None] | None = None) -> CampaignResult:
    """Run every calibration of a campaign.

    Parameters
    ----------
    campaign : Campaign
        From :func:`mcal.load_config`.
    progress : callable(done, total), optional
        Called after each chunk with the calibrations done so far, over all sweep values.

    Returns
    -------
    CampaignResult
    """
    spec = campaign.spec
    n = spec.monte_carlo.samples
    values = campaign.sweep_values
    total = n * len(values)
    t0 = time.perf_counter()
    runs, samples, previews, entries = [], [], [], []
    lower, upper = campaign.limits
    for k, value in enumerate(values):
        model = campaign.simulation_model(value)
        offset = k * n

        def report(done, _n, offset=offset):
            if progress is not None:
                progress(offset + done, total)

        res = simulate(
            model,
            n,
            seed=spec.seed,
            stream=k,
            chunk=spec.monte_carlo.chunk,
            keep_samples=spec.output.samples,
            progress=report,
        )
        runs.append(res)
        samples.append(_with_sweep(res.samples, value))
        previews.append(_with_sweep(res.preview, value))
        entry = summarise_run(
            res, campaign.nominal, lower, upper, campaign.tolerances, campaign.form
        )
        entries.append({"sweep_value": value, **entry})
    summary = {
        "mcal_version": __version__,
        "name": spec.name,
        "description": spec.description,
        "serial": spec.unit.serial,
        "seed": spec.seed,
        "samples": n,
        "form": campaign.form,
        "scheme": {"name": campaign.scheme.name, "codes": list(campaign.scheme.codes)},
        "convention": spec.tilt.convention,
        "config_sha256": campaign.sha256,
        "source": campaign.source,
        "source_sha256": campaign.source_sha256,
        "overrides": campaign.overrides,
        "sweep": (
            {"angle": spec.sweep.angle, "values": spec.sweep.values, "unit": spec.tilt.unit}
            if spec.sweep
            else None
        ),
        "results": entries,
        "run_info": {
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "elapsed_s": round(time.perf_counter() - t0, 3),
        },
    }
    return CampaignResult(
        campaign=campaign,
        runs=runs,
        samples=pd.concat(samples, ignore_index=True) if spec.output.samples else None,
        preview=pd.concat(previews, ignore_index=True),
        summary=summary,
    )


@dataclass(frozen=True)
class InferenceResult:
    """The result of :func:`infer` (frozen).

    Attributes
    ----------
    campaign : Campaign
    verdicts : list[UnitVerdict]
        One per measured unit, in the file's order.
    summary : dict
        The content of verdict.json.
    """

    campaign: Campaign
    verdicts: list = field(repr=False)
    summary: dict = field(repr=False)


def infer(
    campaign: Campaign, measured: str, raw: str | None = None, progress=None
) -> InferenceResult:
    """Bayesian attribution for every unit of a measured-coefficients file.

    Parameters
    ----------
    campaign : Campaign
        From :func:`mcal.load_config`; its ``inference`` section and noise model are used.
    measured : str
        CSV with ``unit`` and k0_x … E_zy in the config's ``unit.form``.
    raw : str, optional
        CSV of per-position outputs (``unit, position, out_x, out_y, out_z``).
    progress : callable(done, total), optional
        Called as the posterior fits finish (two per unit).
    """
    from .analysis.attribution import UnitData, attribute
    from .io.measured import read_measured, read_raw

    settings = campaign.inference_settings()
    rows = read_measured(measured, campaign.form, settings.reference, settings.changed_sigma)
    raws = read_raw(raw, [r[0] for r in rows], campaign.scheme.n_positions) if raw else {}
    units = [UnitData(serial, values, raws.get(serial)) for serial, values, _ in rows]
    t0 = time.perf_counter()
    verdicts = attribute(units, campaign, settings, progress)
    spec = campaign.spec
    summary = {
        "mcal_version": __version__,
        "name": spec.name,
        "config_sha256": campaign.sha256,
        "measured": str(measured),
        "raw": str(raw) if raw else None,
        "form": campaign.form,
        "scheme": campaign.scheme.name,
        "convention": spec.tilt.convention,
        "settings": {
            "turntable_spec_arcsec": settings.spec_arcsec,
            "prior_odds_turntable": settings.prior_odds,
            "threshold": settings.threshold,
            "credible": settings.credible,
            "method": settings.method,
            "shared_tilt": settings.shared_tilt,
        },
        "units": {v.serial: v.record for v in verdicts},
        "run_info": {
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "elapsed_s": round(time.perf_counter() - t0, 3),
        },
    }
    return InferenceResult(campaign=campaign, verdicts=verdicts, summary=summary)
