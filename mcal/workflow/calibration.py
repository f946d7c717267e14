"""``mcal calibrate``: every unit of a station's raw-outputs file fitted, budgeted, decided
and (where it fails) attributed — the records of the certificates (calibration.json).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from pydantic import ValidationError

from .._repr import compact
from .._version import __version__, code_sha256
from ..analysis.attribution.attribute import UnitData
from ..analysis.attribution.wording import with_words
from ..analysis.calibration import calibrate_batch
from ..analysis.calibration.certify import budget_references, traceability_words, unit_records
from ..analysis.calibration.results import CalibrationFile, CheckResult, unit_outcome
from ..analysis.calibration.temperature import temperature_models
from ..config import resolve
from ..config.calibration import calibration_setup
from ..config.campaign import Campaign
from ..config.inference import inference_problem as resolve_inference
from ..config.loading import describe_error
from ..config.schema import LabSpec
from ..conformity import t_coverage_words
from ..errors import InputError
from ..io.measured import as_source, pool_columns, pool_labels
from ..io.station import output_limit, read_station
from ..model.sources import References
from ..physics.coefficients import COEFFICIENTS, STANDARD_GRAVITY
from .attribution import attribute_on
from .common import as_campaign, honoured
from .pilot import inference_problem


@dataclass(frozen=True)
class CalibrationResult:
    """The result of :func:`calibrate` (frozen).

    Attributes
    ----------
    campaign : Campaign
    file : CalibrationFile
        The content of calibration.json (typed).
    stations : dict[str, StationData]
        The station outputs as read, per unit.
    attributions : dict[str, UnitAttribution]
        The attribution of each unit that failed its tolerances (when enabled).
    raw_bytes : bytes
        The raw input file, for the certificates' attachments.
    """

    campaign: Campaign
    file: CalibrationFile = field(repr=False)
    stations: dict = field(repr=False)
    attributions: dict = field(repr=False)
    raw_bytes: bytes = field(repr=False, default=b"")

    def __repr__(self) -> str:
        """One line: the campaign, the units and how many meet the specification."""
        ok = sum(u.decision is not None and u.decision.conforms for u in self.units)
        invalid = sum(not u.valid for u in self.units)
        return compact(
            "CalibrationResult",
            self.campaign.name,
            units=len(self.units),
            conform=ok,
            invalid=invalid,
        )

    @property
    def units(self) -> list:
        """The units' :class:`~mcal.analysis.calibration.results.UnitCalibration`, in order."""
        return list(self.file.units.values())

    @property
    def summary(self) -> dict:
        """calibration.json as a dict."""
        return self.file.model_dump(mode="json")

    def coefficients_frame(self) -> pd.DataFrame:
        """coefficients.csv: one row per unit, ``unit`` and k0_x … E_zy in the config's form —
        the plain least-squares (eq. 9) estimates, which is what ``mcal infer --measured``
        models (the tilted table's coefficients), so the two commands chain.
        """
        rows = [
            {"unit": u.serial, **{n: u.coefficients[n].least_squares for n in COEFFICIENTS}}
            for u in self.units
        ]
        return pd.DataFrame(rows, columns=["unit", *COEFFICIENTS])

    def summary_frame(self) -> pd.DataFrame:
        """summary.csv: one row per unit — decision, verdict, tilt, checks, and each
        coefficient with its expanded uncertainty.
        """
        rows = []
        for u in self.units:
            d = u.decision
            row = {
                "unit": u.serial,
                "status": u.status,
                "certificate": u.certificate_id or "",
                "conforms": "" if d is None else d.conforms,
                "statement": "measurement not valid" if d is None else d.statement,
                "failed": "" if d is None else " ".join(d.failed),
                "verdict": u.verdict.verdict if u.verdict else "",
                "tilt_alpha_arcsec": u.tilt.alpha if u.valid else None,
                "tilt_beta_arcsec": u.tilt.beta if u.valid else None,
                "warnings": sum(c.severity == "warning" for c in u.checks),
            }
            for n in COEFFICIENTS:  # a fit the checks rejected has no results
                row[n] = u.coefficients[n].value if u.valid else None
                row[f"U_{n}"] = u.coefficients[n].U if u.valid else None
            rows.append(row)
        return pd.DataFrame(rows)


def _coverage_words(records, coverage: float) -> str:
    """How the certificates' U is formed (k = t_ν(p) per coefficient), for the rule's words."""
    valid = [r for r in records if r.valid] or records
    ks = [c.k for r in valid for c in r.coefficients.values()]
    nus = [
        np.inf if c.dof_eff is None else c.dof_eff for r in valid for c in r.coefficients.values()
    ]
    return t_coverage_words(ks, nus, coverage)


def _gravity(campaign: Campaign) -> dict:
    """The g the coefficients are per (the certificate defines it)."""
    g = campaign.spec.gravity
    return {"value": g.value, "u": g.u, "source": g.source, "standard": g.value == STANDARD_GRAVITY}


def _references(campaign: Campaign, details: dict) -> References:
    """The lab's identification of the standards the budget's force sources rest on."""
    g = campaign.spec.gravity
    return References(
        turntable=details.get("turntable"),
        certificate=campaign.spec.turntable.certificate,
        errors=resolve.table_errors(campaign),
        gravity=g.value,
        gravity_u=g.u,
        gravity_source=g.source,
    )


def _gravity_reference(campaign: Campaign) -> str:
    """The traceability statement's g: the standard value, or the local one with its source."""
    g = campaign.spec.gravity
    if g.value == STANDARD_GRAVITY:
        return f"g = the standard acceleration of gravity, {STANDARD_GRAVITY:g} m/s² (defined)"
    source = g.source or "source not stated (gravity.source)"
    return f"g = the local acceleration of gravity, {g.value:.6g} m/s², from {source}"


def _counts(records) -> dict[str, int]:
    """Units by outcome, the invalid apart (calibration.json ``counts``)."""
    out = {"conforms": 0, "does not conform": 0, "conditional": 0, "invalid": 0}
    for r in records:
        out[unit_outcome(r)] += 1
    return out


def lab_details(campaign: Campaign, overrides: dict | None = None) -> dict:
    """The lab section with ``--lab key=value``
    overrides, each checked as the config's own value would be.

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    overrides : dict, optional
        ``--lab`` items.

    Returns
    -------
    dict
        The lab's items.

    Raises
    ------
    InputError
        One line naming ``--lab key``: an unknown item, a levelling spec that is not a positive
        number, control characters or newlines in a text.
    """
    data = campaign.spec.lab.model_dump()
    for key, value in (overrides or {}).items():
        if key not in LabSpec.model_fields:
            raise InputError(
                f"--lab {key}={value}: unknown item {key!r}; allowed "
                + ", ".join(LabSpec.model_fields)
            )
        if key == "cmc":
            raise InputError(
                f"--lab cmc={value}: the CMC is per coefficient group; set lab.cmc in the config"
            )
        if key == "levelling_spec":
            try:
                value = float(value)
            except ValueError:
                raise InputError(f"--lab levelling_spec={value}: not a number (arcsec)") from None
        try:
            LabSpec.model_validate({key: value})
        except ValidationError as e:
            raise InputError(f"--lab {describe_error(e.errors()[0])}") from None
        data[key] = value
    if data.get("levelling_spec") is None:
        data["levelling_spec"] = float(resolve_inference(campaign, table=()).spec_arcsec)
    return data


def _table_and_session(src, stations: dict, turntable: str | None) -> dict[str, dict]:
    """{serial: {table, session}} from the raw file's optional ``table`` and ``session``
    columns (the same columns ``mcal infer`` pools by): each unit's certificate and history
    record name them. A unit's table other than ``lab.turntable`` is one line: the budget's
    turntable errors and their certificate are that table's.
    """
    columns = tuple(pool_columns(src))
    if not columns:
        return {}
    labels = pool_labels(src, columns, "raw outputs")
    out = {}
    for serial, d in stations.items():
        values = dict(zip(columns, labels[d.item or serial], strict=True))
        table = values.get("table")
        if table is not None and turntable and table != turntable:
            raise InputError(
                f"{src}: unit {d.item or serial!r} was measured on table {table!r} but "
                f"lab.turntable is {turntable!r}, whose errors and certificate the budget "
                "uses; calibrate each table's units with its own lab section"
            )
        out[serial] = values
    return out


def _attribute_failing(
    campaign: Campaign,
    records: list,
    fit: Any,
    stations: dict,
    do_attr: bool,
    progress: Callable[[int, int], None] | None,
    scheduler: str | None,
    staging: str | Path | None,
    table: tuple,
) -> tuple[list, dict]:
    """The failing units attributed (``do_attr``), each record with its verdict or the reason
    it was not attributed (a data problem; terms or drift attribution's model lacks):
    (records, attributions by serial). ``table``: the set-up's table-source moments, which
    the attribution's likelihood marginalises (not drawn again).
    """
    attributions: dict = {}

    # Units whose checks found a data problem (outlier, mis-set position, a tilt at the fit's
    # bound) are not attributed: no explanation of a unit or a table fits wrong data.
    data_problem = {"outlier", "orientation", "tilt-bound"}
    failing = [
        r
        for r in records
        if r.decision is not None
        and r.decision.failed
        and not any(c.kind in data_problem for c in r.checks)
    ]
    if do_attr:
        skipped = CheckResult(
            kind="info",
            severity="info",
            message="not attributed: the residual checks found a data problem, and neither a "
            "tilted table nor a changed unit explains wrong data; resolve it and calibrate again",
        )
        records = [
            r.model_copy(update={"checks": [*r.checks, skipped]})
            if r.decision is not None
            and r.decision.failed
            and any(c.kind in data_problem for c in r.checks)
            else r
            for r in records
        ]
    extended = [f"the IEEE 1293 terms {', '.join(campaign.spec.model.terms)} (model.terms)"]
    extended = extended if campaign.spec.model.terms else []
    if campaign.spec.calibration.drift == "correct":
        extended.append("the drift (calibration.drift: correct)")
    if do_attr and failing and extended:
        # attribution's model (mcal infer) has the twelve coefficients only: it would ignore
        # the fitted terms silently, so it is not run, and each failing unit says why
        untried = CheckResult(
            kind="info",
            severity="info",
            message="not attributed: attribution's model has the linear coefficients only, not "
            f"{' and '.join(extended)} this calibration fits",
        )
        names = {r.serial for r in failing}
        records = [
            r.model_copy(update={"checks": [*r.checks, untried]}) if r.serial in names else r
            for r in records
        ]
        failing = []
    if do_attr and failing:
        problem = inference_problem(campaign, table)
        index = {s: k for k, s in enumerate(stations)}
        units = [
            UnitData(r.serial, fit.eq9[index[r.serial], :12], stations[r.serial].outputs)
            for r in failing
        ]
        for res in attribute_on(problem, units, progress, campaign, scheduler, staging):
            res = replace(res, verdict=with_words(res.verdict))
            attributions[res.verdict.serial] = res
        records = [
            r.model_copy(update={"verdict": attributions[r.serial].verdict})
            if r.serial in attributions
            else r
            for r in records
        ]
    return records, attributions


def _calibration_file(
    campaign: Campaign,
    raw: Any,
    raw_bytes: bytes,
    setup: Any,
    details: dict,
    records: list,
    terms: Any,
    references: Any,
    date: str,
    t0: float,
) -> CalibrationFile:
    """calibration.json's content (typed) from the units' records: the temperature models,
    the counts, the decision rule, the lab, traceability and software records; ``t0`` the
    command's start (:func:`time.perf_counter`).
    """
    temperature = temperature_models(
        records, setup.coverage, campaign.spec.calibration.reference_temperature
    )
    source_name = str(raw) if isinstance(raw, str | Path) else "<raw DataFrame>"
    file = CalibrationFile(
        mcal_version=__version__,
        name=campaign.name,
        description=campaign.spec.description,
        config_sha256=campaign.sha256,
        raw=source_name,
        raw_sha256=hashlib.sha256(raw_bytes).hexdigest(),
        form=campaign.spec.unit.form,
        scheme={"name": setup.scheme.name, "codes": list(setup.scheme.codes)},
        convention=campaign.spec.tilt.convention,
        noise=campaign.spec.calibration.noise,
        coverage_probability=setup.coverage,
        coverage_factor_configured=float(campaign.spec.decision.coverage_factor),
        decision_rule=resolve.decision_rule(campaign).describe(
            _coverage_words(records, setup.coverage)
        ),
        lab={k: v for k, v in details.items() if k != "cmc"},
        cmc=dict(campaign.spec.lab.cmc),
        units={r.serial: r for r in records},
        temperature=temperature,
        counts=_counts(records),
        gravity=_gravity(campaign),
        specification=resolve.tolerance_source(campaign),
        traceability=traceability_words(
            details.get("traceability"), terms, references, _gravity_reference(campaign)
        ),
        software={"mcal": __version__, "sha256": code_sha256()},
        run_info={
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "date": date,
            "elapsed_s": round(time.perf_counter() - t0, 3),
        },
    )
    return file


def calibrate(
    config,
    raw,
    lab: dict | None = None,
    attribution: bool | None = None,
    progress: Callable[[int, int], None] | None = None,
    scheduler: str | None = None,
    fit_progress: Callable[[int, int], None] | None = None,
    staging: str | Path | None = None,
) -> CalibrationResult:
    """Calibrate every unit of a raw-outputs file (``mcal calibrate`` without the files).

    Parameters
    ----------
    config : Campaign, dict or path
    raw : path or pandas.DataFrame
        The station's outputs (:mod:`mcal.io.station` layouts).
    lab : dict, optional
        Overrides of the config's lab section (``--lab key=value``).
    attribution : bool, optional
        Attribute the failing units (default ``calibration.attribution``).
    progress : callable(done, total), optional
        Called as the failing units' attributions finish.
    scheduler : str, optional
        A Dask scheduler's address for the attributions.
    fit_progress : callable(done, total), optional
        Called as the units' fits finish.
    staging : str or Path, optional
        Where a Dask LocalCluster keeps its scratch folders.

    Returns
    -------
    CalibrationResult
        calibration.json's content (typed), the station data read and the attributions.

    References
    ----------
    .. [1] Xu Q., Liu J., Wang P., Yu P. (2019), J. Nanjing Univ. Aeronaut. Astronaut.
       51(S):63-67, eq. 9: the coefficients by least squares from the positions' outputs.
    .. [2] JCGM 100:2008 (GUM), §4-5 and G.4: Type A and B evaluation, the law of
       propagation, Welch-Satterthwaite; EA-4/02 §5 for the coverage factor.
    .. [3] ILAC-P14:09/2020 §5 (the expanded uncertainty's rounding, the CMC floor) and
       ILAC-G8:09/2019 §4 (decision rules); ISO/IEC 17025:2017 §7.8 (the certificate).
    """
    campaign = config if isinstance(config, Campaign) else as_campaign(config)
    honoured("calibrate", campaign)
    t0 = time.perf_counter()
    details = lab_details(campaign, lab)
    src = as_source(raw, "<raw DataFrame>")
    setup = calibration_setup(campaign)
    stations = read_station(src, setup.scheme.codes, limit=output_limit(setup.nominal_out))
    where = _table_and_session(src, stations, details.get("turntable"))
    raw_bytes = Path(raw).read_bytes() if isinstance(raw, str | Path) else src.text.encode("utf-8")
    serials = list(stations)
    fit = calibrate_batch(setup, serials, [stations[s] for s in serials], fit_progress)
    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d")
    references = budget_references(
        _references(campaign, details), details.get("station"), float(details["levelling_spec"])
    )
    records = unit_records(
        fit,
        [stations[s] for s in serials],
        resolve.campaign_setup(campaign),
        date,
        campaign.spec.lab.certificate_prefix,
        float(details["levelling_spec"]),
        float(campaign.spec.checks.p_invalid),
        references,
    )
    records = [r.model_copy(update=where[r.serial]) if r.serial in where else r for r in records]
    do_attr = campaign.spec.calibration.attribution if attribution is None else attribution
    records, attributions = _attribute_failing(
        campaign, records, fit, stations, do_attr, progress, scheduler, staging, setup.table
    )
    file = _calibration_file(
        campaign, raw, raw_bytes, setup, details, records, fit.terms, references, date, t0
    )
    return CalibrationResult(campaign, file, stations, attributions, raw_bytes)
