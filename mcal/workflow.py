"""The workflow on top: a campaign in, its runs and summary out.

``run(campaign)`` performs one engine run per sweep value (each with its own random stream)
and assembles the :class:`CampaignResult`. Nothing here writes files; see :mod:`mcal.io`.
"""

from __future__ import annotations

import datetime as _dt
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ._repr import compact
from ._version import __version__
from .analysis.summary import summarise_run
from .config.campaign import Campaign
from .engine.kernel import resolve as resolve_kernel
from .engine.simulate import BLOCK, SimulationResult, simulate

if TYPE_CHECKING:
    from .analysis.calibration_results import CalibrationFile
    from .analysis.campaign_results import CampaignSummary
    from .analysis.problem import InferenceProblem
    from .analysis.results import VerdictFile
    from .io.samples import SampleStore


@dataclass(frozen=True)
class CampaignResult:
    """The result of :func:`run` (frozen).

    Attributes
    ----------
    campaign : Campaign
    runs : list[SimulationResult]
        One per sweep value (one without a sweep).
    store : SampleStore or None
        The per-sample table, streamed to a parquet file as the run went (None if
        ``output.samples`` is false); :attr:`samples` reads it.
    preview : pandas.DataFrame
        The first samples of each run (always kept, for plots).
    record : CampaignSummary
        The typed summary; summary.json is its serialisation.
    """

    campaign: Campaign
    runs: list[SimulationResult] = field(repr=False)
    store: SampleStore | None = field(repr=False)
    preview: pd.DataFrame = field(repr=False)
    record: CampaignSummary = field(repr=False)

    def __repr__(self) -> str:
        """One line: the campaign, its calibrations and the pass rate of each run."""
        rates = [f"{r.pass_all.rate:.4f}" for r in self.record.results]
        return compact(
            "CampaignResult",
            self.campaign.name,
            samples=self.record.samples,
            runs=len(self.runs),
            pass_rate=", ".join(rates[:4]) + (" …" if len(rates) > 4 else ""),
        )

    def _repr_html_(self) -> str:
        """In a notebook: the tidy coefficient table."""
        return self.coefficients.to_html(index=False, float_format=lambda x: f"{x:.4g}")

    @property
    def samples(self) -> pd.DataFrame | None:
        """The per-sample table (DESIGN §3 columns, plus ``sweep_value`` for a sweep), read
        from its parquet file — the whole table in memory; None if ``output.samples`` is
        false.
        """
        return None if self.store is None else self.store.read()

    @property
    def summary(self) -> dict:
        """The content of summary.json as a dict (DESIGN §3)."""
        return self.record.as_dict()

    @property
    def coefficients(self) -> pd.DataFrame:
        """A tidy table of the summary: one row per sweep value × coefficient."""
        rows = []
        for run in self.record.results:
            for name, c in run.coefficients.items():
                d, cf = c.decision, c.conformity
                rows.append(
                    {
                        "sweep_value": run.sweep_value,
                        "coefficient": name,
                        "unit": c.unit,
                        "nominal": c.nominal,
                        "mean_err": c.mean_err,
                        "mean_err_se": c.mean_err_se,
                        "std_err": c.std_err,
                        "ci95_lo": c.ci95[0],
                        "ci95_hi": c.ci95[1],
                        "max_abs_err": c.max_abs_err,
                        "tolerance": c.tolerance,
                        "lower": c.lower,
                        "upper": c.upper,
                        "u": d.u if d else None,
                        "U": d.U if d else None,
                        "w": d.w if d else None,
                        "pass_rate": c.pass_.rate if c.checked else None,
                        "pass_rate_se": c.pass_.se if c.checked else None,
                        "consumer_risk": cf.consumer_risk.rate if c.checked else None,
                        "producer_risk": cf.producer_risk.rate if c.checked else None,
                    }
                )
        return pd.DataFrame(rows)

    def save(self, folder=None, report: bool = True, replace: bool = False):
        """Write exactly what ``mcal run`` writes (summary.json, config.yaml, preview.parquet,
        samples.parquet, report.pdf, manifest.json) into ``folder`` (default the campaign's
        output folder); returns the :class:`~mcal.io.atomic.Outputs` (written, removed and
        foreign files). A folder holding another command's results is refused unless
        ``replace`` (:mod:`mcal.io.folder`).
        """
        from .io.folder import claim
        from .io.results import write_results

        out = Path(folder) if folder is not None else self.campaign.output_dir
        with claim(out, "run", replace=replace) as claimed:
            extra = None
            if report:
                from .report import campaign_report_writer

                extra = campaign_report_writer(self)
            return write_results(self, claimed, extra=extra)


def _sink(store, value):
    """Write each chunk's samples (with the sweep value) to the store as it is made."""

    def write(frame: pd.DataFrame) -> None:
        out = _with_sweep(frame, value)
        assert out is not None
        store.write(out)

    return write


def _with_sweep(frame: pd.DataFrame | None, value) -> pd.DataFrame | None:
    if frame is None or value is None:
        return frame
    frame = frame.copy()
    frame.insert(0, "sweep_value", value)
    return frame


def _add_budget(
    entry: dict,
    model,
    res,
    n: int,
    seed: int,
    index: int,
    n_dig: int,
    ex=None,
    kernel=None,
    chunk: int = 16384,
) -> None:
    """The budget and the GUM validation of one run, into its summary entry."""
    from .analysis.budget import budget, gum_validation

    b = budget(model, n, seed, index, executor=ex, kernel=kernel, chunk=chunk)
    g = gum_validation(b["_gum"], res.errors, n_dig, res.n)
    entry["budget_sources"] = b["sources"]
    entry["budget_samples"] = b["samples"]
    for name, c in entry["coefficients"].items():
        c["budget"] = b["coefficients"][name]["budget"]
        c["u_combined"] = b["coefficients"][name]["u_combined"]
        c["gum"] = g[name]


def _adaptive_record(a, n_dig: int) -> dict:
    from .physics.coefficients import COEFFICIENTS

    crit = {}
    for i, name in enumerate(COEFFICIENTS):
        if a.criteria:
            crit[name] = {
                "y": float(a.criteria["s_y"][i]),
                "u": float(a.criteria["s_u"][i]),
                "low": float(a.criteria["s_low"][i]),
                "high": float(a.criteria["s_high"][i]),
                "delta": float(a.criteria["delta"][i]),
            }
    return {
        "batches": a.batches,
        "batch_size": a.batch_size,
        "samples": a.samples,
        "decided_by": a.decided_by,
        "n_dig": n_dig,
        "criteria": crit,
    }


def run(
    campaign,
    progress: Callable[[int, int], None] | None = None,
    scheduler: str | None = None,
    staging: str | Path | None = None,
) -> CampaignResult:
    """Run every calibration of a campaign.

    Parameters
    ----------
    campaign : Campaign, dict or path
        From :func:`mcal.load_config`, or what it takes (a mapping or a YAML file).
    progress : callable(done, total), optional
        Called after each chunk with the calibrations done so far, over all sweep values.
    scheduler : str, optional
        A Dask scheduler's address (implies ``compute.backend: dask``).
    staging : str or Path, optional
        Where the per-sample table is streamed while the run goes (``mcal run``: its claimed
        output folder's staging area, :mod:`mcal.io.folder`); the system's temporary folder
        if None.

    Returns
    -------
    CampaignResult
    """
    from .compute import from_spec

    if not isinstance(campaign, Campaign):
        from .config import load_config

        campaign = load_config(campaign)
    _honoured("run", campaign)
    if campaign.spec.monte_carlo.budget:
        _honoured("budget", campaign)
    _check_disk(campaign, staging)
    with from_spec(campaign.spec.compute, scheduler, staging) as ex:
        return _run(campaign, progress, ex, staging)


def _check_disk(campaign: Campaign, staging) -> None:
    """Refuse a run whose per-sample table would not fit where it is staged (at most 90 %
    of the free space): one line naming monte_carlo.samples.
    """
    import shutil
    import tempfile

    from .errors import ConfigError

    need = campaign.sample_table_bytes
    if not need:
        return
    where = Path(staging) if staging is not None else Path(tempfile.gettempdir())
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        return
    if need > 0.9 * free:
        shown = where.parents[1] if staging is not None else where  # DIR of DIR/.mcal/staging-*
        mc = campaign.spec.monte_carlo
        n = mc.max_samples if mc.samples == "auto" else int(mc.samples)
        runs = len(campaign.sweep_values)
        most = int(0.9 * free / (need / n))
        raise ConfigError(
            f"monte_carlo.samples = {n}"
            + (f" × {runs} sweep values" if runs > 1 else "")
            + f": keeping the per-sample table needs about {need / 1e9:.1f} GB of disk but "
            f"{free / 1e9:.1f} GB is free in {shown}; "
            f"set output.samples: false (--no-samples) or use at most {most} samples"
        )


def _honoured(command: str, campaign: Campaign) -> None:
    """A one-line error before any work when the config holds a source ``command`` cannot
    honour (:func:`mcal.model.sources.require_honoured`).
    """
    from .model.sources import require_honoured

    require_honoured(command, campaign.simulation_model())


def _run(campaign: Campaign, progress, ex, staging=None) -> CampaignResult:
    spec = campaign.spec
    mc = spec.monte_carlo
    values = campaign.sweep_values
    auto = mc.samples == "auto"
    n = mc.max_samples if auto else int(mc.samples)
    total = n * len(values)
    # the kernel for the whole campaign: 'auto' weighs loading numba against all its runs'
    # blocks (none when the per-sample table is kept: those runs are numpy's)
    blocks = 0 if spec.output.samples else -(-total // BLOCK)
    kernel = resolve_kernel(spec.compute.kernel, blocks, ex.workers)
    t0 = time.perf_counter()
    runs, previews, entries = [], [], []
    store = None
    if spec.output.samples:
        from .io.samples import SampleStore

        store = SampleStore(Path(staging) if staging is not None else None)
    lower, upper = campaign.limits
    rule = campaign.decision_rule
    done_before = 0
    workers = ex.workers
    for k, value in enumerate(values):
        acceptance = campaign.acceptance(value, k)
        model = campaign.simulation_model(value, acceptance)
        adaptive = None
        n_run = n
        if auto:
            from .analysis.adaptive import campaign_samples

            adaptive = campaign_samples(model, spec.seed, k, 0.95, mc.n_dig, mc.max_samples)
            n_run = adaptive.samples
            if adaptive.decided_by == "max_samples":
                warnings.warn(
                    f"monte_carlo.samples = auto reached max_samples = {mc.max_samples} before "
                    f"every coefficient was stable to {mc.n_dig} significant digits; the "
                    "summary says which criteria were not met",
                    stacklevel=2,
                )
        offset = done_before

        def report(done, _n, offset=offset, n_run=n_run):
            if progress is not None:
                progress(offset + done, offset + n_run if auto else total)

        res = simulate(
            model,
            n_run,
            seed=spec.seed,
            stream=k,
            chunk=mc.chunk,
            keep_samples=spec.output.samples,
            progress=report,
            workers=workers,
            sink=None if store is None else _sink(store, value),
            executor=ex,
            kernel=kernel,
        )
        done_before += n_run
        runs.append(res)
        previews.append(_with_sweep(res.preview, value))
        entry = summarise_run(
            res, campaign.nominal, lower, upper, campaign.tolerances, campaign.form, acceptance
        )
        if mc.budget:
            _add_budget(
                entry,
                model,
                res,
                min(mc.budget_samples, n_run),
                spec.seed,
                k,
                mc.n_dig,
                ex,
                kernel,
                mc.chunk,
            )
        if adaptive is not None:
            entry["adaptive"] = _adaptive_record(adaptive, mc.n_dig)
        entries.append({"sweep_value": value, **entry})
    n = sum(r.n for r in runs) // len(runs) if auto else n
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
        "decision_rule": {
            "rule": rule.rule,
            "coverage_factor": rule.k,
            "guard": {
                "r": rule.r,
                "consumer_risk": rule.consumer_risk,
                "w_given": rule.w is not None,
            },
            "uncertainty": "the standard deviation of each coefficient's estimation error in "
            f"{campaign.spec.decision.uncertainty_samples} pilot calibrations of this campaign "
            "(noise, tilt, scheme)",
            "description": rule.describe(),
        },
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
    from .analysis.campaign_results import CampaignSummary

    return CampaignResult(
        campaign=campaign,
        runs=runs,
        store=store,
        preview=pd.concat(previews, ignore_index=True),
        record=CampaignSummary.model_validate(summary),
    )


@dataclass(frozen=True)
class InferenceResult:
    """The result of :func:`infer` (frozen).

    Attributes
    ----------
    problem : InferenceProblem
    units : list[UnitAttribution]
        One per unit, in the input's order: the typed verdict and its posterior samples.
    file : VerdictFile
        The content of verdict.json (typed).
    """

    problem: InferenceProblem
    units: list = field(repr=False)
    file: VerdictFile = field(repr=False)

    def __repr__(self) -> str:
        """One line: the problem and the units' verdicts."""
        counts: dict[str, int] = {}
        for v in self.verdicts:
            counts[v.verdict] = counts.get(v.verdict, 0) + 1
        return compact(
            "InferenceResult",
            self.problem.name,
            units=len(self.units),
            verdicts=", ".join(f"{k} {n}" for k, n in counts.items()),
        )

    @property
    def verdicts(self) -> list:
        """The units' :class:`~mcal.analysis.results.UnitVerdict`, in order."""
        return [u.verdict for u in self.units]

    @property
    def summary(self) -> dict:
        """verdict.json as a dict."""
        return self.file.model_dump(mode="json")


#: A measured coefficient may differ from the least-squares fit of the raw outputs by this
#: many standard deviations of the noise model before the two files are declared inconsistent.
RAW_AGREEMENT_SIGMAS = 5.0


def _raw_agreement(problem, serial, measured, raw, names) -> None:
    """The measured coefficients must be the least-squares fit of the raw outputs, within the
    noise model (a mixed-up file or unit would differ by far more).
    """
    from .analysis.attribution import coefficients_from_raw
    from .analysis.priors import from_blocks
    from .errors import InputError
    from .physics.coefficients import COEFFICIENTS

    fitted = coefficients_from_raw(problem, raw)
    white = np.hypot(problem.noise.white, problem.noise.quantization / np.sqrt(12.0))
    cov = problem.scheme.estimate_covariance(white, problem.noise.bias_drift)
    sd_out = from_blocks(np.tile(np.sqrt(np.diag(cov)), (3, 1)))  # output form
    k1 = np.abs(fitted[3:6])
    per_acc = np.r_[k1, np.ones(3), k1[[0, 0, 1, 1, 2, 2]]]
    sd = sd_out / per_acc if problem.form == "normalised" else sd_out
    tol = RAW_AGREEMENT_SIGMAS * sd + 1e-9 * np.abs(fitted)
    bad = np.abs(measured - fitted) > tol
    if bad.any():
        j = int(np.argmax(np.abs(measured - fitted) / tol))
        raise InputError(
            f"unit {serial!r}: {COEFFICIENTS[j]} = {measured[j]:.9g} in {names[0]} but the "
            f"least-squares fit of its outputs in {names[1]} gives {fitted[j]:.9g} "
            f"({abs(measured[j] - fitted[j]) / sd[j]:.0f} noise standard deviations apart, "
            f"more than {RAW_AGREEMENT_SIGMAS:g}); the two files do not describe the same "
            "calibration"
        )


def _as_frame(measured):
    """Arrays for the Python API: ndarray[12] or [n, 12] (serials unit-1 …), or a mapping
    {serial: ndarray[12]}, as the measured table (coefficients in the config's form).
    """
    from .physics.coefficients import COEFFICIENTS

    if isinstance(measured, dict):
        rows = {str(k): np.asarray(v, dtype=float) for k, v in measured.items()}
    elif isinstance(measured, np.ndarray | list | tuple):
        arr = np.atleast_2d(np.asarray(measured, dtype=float))
        rows = {f"unit-{k + 1}": a for k, a in enumerate(arr)}
    else:
        return measured
    bad = [k for k, v in rows.items() if v.shape != (12,)]
    if bad:
        from .errors import InputError

        raise InputError(
            f"measured coefficients of {bad[0]!r}: {rows[bad[0]].shape} values, expected 12 "
            "(k0_x ... E_zy in the config's unit.form)"
        )
    frame = pd.DataFrame([v for v in rows.values()], columns=list(COEFFICIENTS))
    frame.insert(0, "unit", list(rows))
    return frame


def read_units(problem, measured=None, raw=None, reference=None, scale=None) -> list:
    """The units to attribute from a measured-coefficients table and/or raw outputs (paths or
    DataFrames). With raw outputs alone the coefficients are fitted (eq. 9); with both, the
    fit must agree with the measured coefficients.
    """
    from .analysis.attribution import UnitData, coefficients_from_raw
    from .errors import InputError
    from .io.measured import as_source, read_measured
    from .io.station import output_limit, raw_outputs
    from .physics.coefficients import convert

    if measured is None and raw is None:
        raise InputError("give the measured coefficients (--measured) or the raw outputs (--raw)")
    measured = _as_frame(measured)
    m_src = as_source(measured, "<measured DataFrame>") if measured is not None else None
    r_src = as_source(raw, "<raw DataFrame>") if raw is not None else None
    codes = problem.scheme.codes
    limit = output_limit(convert(problem.unit.reference, problem.form, "output"))
    units = []
    if m_src is not None:
        rows = read_measured(m_src, problem.form, reference, scale)
        serials = [r[0] for r in rows]
        raws = raw_outputs(r_src, codes, serials, str(m_src), limit) if r_src else {}
        for serial, values, _ in rows:
            if serial in raws:
                _raw_agreement(problem, serial, values, raws[serial], (m_src, r_src))
            units.append(UnitData(serial, values, raws.get(serial)))
        return units
    for serial, outputs in raw_outputs(r_src, codes, limit=limit).items():
        units.append(UnitData(serial, coefficients_from_raw(problem, outputs), outputs))
    return units


def _attribute_on(problem, units, progress, config, scheduler, staging=None):
    """Attribute units on the config's executor (a Dask cluster when asked for; its scratch
    folders in ``staging``).
    """
    from .analysis.attribution import attribute as attribute_units

    compute = config.spec.compute if isinstance(config, Campaign) else None
    if scheduler is None and (compute is None or compute.backend == "local"):
        return attribute_units(problem, units, progress)
    from .compute import from_spec
    from .config.schema import ComputeSpec

    with from_spec(compute or ComputeSpec(), scheduler, staging) as ex:
        return attribute_units(problem, units, progress, ex)


def attribute(config, measured=None, raw=None, progress=None) -> list:
    """Attribute every unit of a measured table (and/or raw outputs) without writing files.

    Parameters
    ----------
    config : Campaign, InferenceProblem, dict or path
        The campaign (its ``inference`` section and noise model) or its resolved problem.
    measured : pandas.DataFrame, path, ndarray[12] / [n, 12] or {serial: ndarray[12]}, optional
        ``unit`` and k0_x … E_zy in the config's ``unit.form``.
    raw : pandas.DataFrame or path, optional
        ``unit, position, out_x, out_y, out_z``.

    Returns
    -------
    list[UnitVerdict]
        With their recommendation and warnings.
    """
    return infer(config, measured, raw, progress).verdicts


def infer(
    config, measured=None, raw=None, progress=None, scheduler=None, staging=None
) -> InferenceResult:
    """Bayesian attribution for every unit of a measured file and/or raw outputs.

    Parameters
    ----------
    config : Campaign, InferenceProblem, dict or path
    measured, raw : path or pandas.DataFrame, optional
        At least one; see :func:`read_units`.
    progress : callable(done, total), optional
        Called as the units' fits finish.
    scheduler : str, optional
        A Dask scheduler's address.
    staging : str or Path, optional
        Where a Dask LocalCluster keeps its scratch folders (``mcal infer``: its output
        folder's staging area).
    """
    from .analysis.problem import InferenceProblem
    from .config import load_config
    from .report.wording import with_words

    if isinstance(config, InferenceProblem):
        problem = config
    else:
        campaign = config if isinstance(config, Campaign) else load_config(config)
        _honoured("infer", campaign)
        problem = campaign.inference_problem()
    units = read_units(problem, measured, raw, problem.unit.reference, problem.unit.changed_sigma)
    t0 = time.perf_counter()
    results = _attribute_on(problem, units, progress, config, scheduler, staging)
    results = [replace(r, verdict=with_words(r.verdict)) for r in results]
    file = verdict_file(problem, results, measured, raw, time.perf_counter() - t0)
    return InferenceResult(problem=problem, units=results, file=file)


def verdict_file(problem, results, measured=None, raw=None, elapsed_s: float = 0.0):
    """verdict.json's content (a :class:`~.analysis.results.VerdictFile`) for ``results``
    (their verdicts worded) of ``problem``.
    """
    from .analysis.results import DecisionRecord, InferenceSettingsRecord, VerdictFile
    from .report.wording import decision_rule

    tilt = problem.tilt
    return VerdictFile(
        mcal_version=__version__,
        name=problem.name,
        description=problem.description,
        config_sha256=problem.config_sha256,
        measured=str(measured) if isinstance(measured, str | Path) else None,
        raw=str(raw) if isinstance(raw, str | Path) else None,
        form=problem.form,
        scheme=problem.scheme.name,
        convention=problem.convention,
        settings=InferenceSettingsRecord(
            turntable_spec_arcsec=problem.spec_arcsec,
            prior_beyond_spec=tilt.prior_beyond_spec,
            beyond_spec_prior=tilt.shape,
            p_change=float(np.mean(problem.unit.p_change)),
            threshold=problem.threshold,
            credible=problem.credible,
            method=problem.method,
            shared_tilt=problem.shared_tilt,
            tilt_bounds_arcsec={
                a: [tilt.angles[k].low, tilt.angles[k].high]
                for k, a in enumerate(("alpha", "beta", "gamma"))
                if tilt.angles[k] is not None
            },
        ),
        decision=None
        if problem.acceptance is None
        else DecisionRecord(
            rule=problem.acceptance.rule.rule,
            coverage_factor=problem.acceptance.rule.k,
            description=problem.acceptance.rule.describe(),
            uncertainty="the standard deviation of each coefficient's estimation error in "
            f"{problem.acceptance.n_u} simulated calibrations of this configuration (noise, "
            "tilt, scheme)",
        ),
        decision_rule=decision_rule(problem.threshold, problem.spec_arcsec),
        units={r.verdict.serial: r.verdict for r in results},
        run_info={
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "elapsed_s": round(elapsed_s, 3),
        },
    )


# --- calibration from the station's outputs ------------------------------------------------------

#: The certificate items of ISO/IEC 17025:2017 §7.8.2.1 taken from the lab section, in the
#: order printed; each missing one is printed as "not stated".
LAB_ITEMS = (
    ("name", "Laboratory"),
    ("address", "Address"),
    ("location", "Location of the calibration"),
    ("customer", "Customer"),
    ("item", "Item calibrated"),
    ("condition", "Condition on receipt"),
    ("received", "Date of receipt"),
    ("measured", "Date(s) of calibration"),
    ("method", "Method"),
    ("deviations", "Deviations from the method"),
    ("environment", "Environmental conditions"),
    ("turntable", "Turntable"),
    ("station", "Test station"),
    ("traceability", "Metrological traceability"),
    ("authorised_by", "Authorised by"),
)
NOT_STATED = "not stated"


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
        ok = sum(u.decision.conforms for u in self.units)
        return compact("CalibrationResult", self.campaign.name, units=len(self.units), conform=ok)

    @property
    def units(self) -> list:
        """The units' :class:`~mcal.analysis.calibration_results.UnitCalibration`, in order."""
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
        from .physics.coefficients import COEFFICIENTS

        rows = [
            {"unit": u.serial, **{n: u.coefficients[n].least_squares for n in COEFFICIENTS}}
            for u in self.units
        ]
        return pd.DataFrame(rows, columns=["unit", *COEFFICIENTS])

    def summary_frame(self) -> pd.DataFrame:
        """summary.csv: one row per unit — decision, verdict, tilt, checks, and each
        coefficient with its expanded uncertainty.
        """
        from .physics.coefficients import COEFFICIENTS

        rows = []
        for u in self.units:
            row = {
                "unit": u.serial,
                "certificate": u.certificate_id,
                "conforms": u.decision.conforms,
                "statement": u.decision.statement,
                "failed": " ".join(u.decision.failed),
                "verdict": u.verdict.verdict if u.verdict else "",
                "tilt_alpha_arcsec": u.tilt.alpha,
                "tilt_beta_arcsec": u.tilt.beta,
                "warnings": sum(c.severity == "warning" for c in u.checks),
            }
            for n in COEFFICIENTS:
                row[n] = u.coefficients[n].value
                row[f"U_{n}"] = u.coefficients[n].U
            rows.append(row)
        return pd.DataFrame(rows)


def lab_details(campaign: Campaign, overrides: dict | None = None) -> dict:
    """The lab section with ``--lab key=value`` overrides, each checked as the config's own
    value would be (one line naming ``--lab key``: unknown items, a levelling spec that is
    not a positive number, control characters or newlines in a text).
    """
    from pydantic import ValidationError

    from .config.loading import describe_error
    from .config.schema import LabSpec
    from .errors import InputError

    data = campaign.spec.lab.model_dump()
    for key, value in (overrides or {}).items():
        if key not in LabSpec.model_fields:
            raise InputError(
                f"--lab {key}={value}: unknown item {key!r}; allowed "
                + ", ".join(LabSpec.model_fields)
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
        data["levelling_spec"] = float(
            campaign.inference_problem(with_acceptance=False).spec_arcsec
        )
    return data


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
    """
    import hashlib

    from .analysis.calibration import calibrate_batch
    from .analysis.calibration_results import CalibrationFile
    from .analysis.certify import unit_records
    from .io.measured import as_source
    from .io.station import output_limit, read_station

    campaign = config if isinstance(config, Campaign) else _load(config)
    _honoured("calibrate", campaign)
    t0 = time.perf_counter()
    details = lab_details(campaign, lab)
    src = as_source(raw, "<raw DataFrame>")
    setup = campaign.calibration_setup()
    stations = read_station(src, campaign.scheme.codes, limit=output_limit(setup.nominal_out))
    raw_bytes = Path(raw).read_bytes() if isinstance(raw, str | Path) else src.text.encode("utf-8")
    serials = list(stations)
    fit = calibrate_batch(setup, serials, [stations[s] for s in serials], fit_progress)
    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d")
    records = unit_records(
        fit,
        [stations[s] for s in serials],
        campaign,
        date,
        campaign.spec.lab.certificate_prefix,
        float(details["levelling_spec"]),
    )
    attributions: dict = {}
    do_attr = campaign.spec.calibration.attribution if attribution is None else attribution
    from .analysis.calibration_results import CheckResult

    # Units whose checks found a data problem (outlier, mis-set position, a tilt at the fit's
    # bound) are not attributed: no explanation of a unit or a table fits wrong data.
    data_problem = {"outlier", "orientation", "tilt-bound"}
    failing = [
        r
        for r in records
        if r.decision.failed and not any(c.kind in data_problem for c in r.checks)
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
            if r.decision.failed and any(c.kind in data_problem for c in r.checks)
            else r
            for r in records
        ]
    if do_attr and failing:
        from .analysis.attribution import UnitData
        from .report.wording import with_words

        problem = campaign.inference_problem()
        index = {s: k for k, s in enumerate(serials)}
        units = [
            UnitData(r.serial, fit.eq9[index[r.serial]], stations[r.serial].outputs)
            for r in failing
        ]
        for res in _attribute_on(problem, units, progress, campaign, scheduler, staging):
            res = replace(res, verdict=with_words(res.verdict))
            attributions[res.verdict.serial] = res
        records = [
            r.model_copy(update={"verdict": attributions[r.serial].verdict})
            if r.serial in attributions
            else r
            for r in records
        ]
    source_name = str(raw) if isinstance(raw, str | Path) else "<raw DataFrame>"
    file = CalibrationFile(
        mcal_version=__version__,
        name=campaign.name,
        description=campaign.spec.description,
        config_sha256=campaign.sha256,
        raw=source_name,
        raw_sha256=hashlib.sha256(raw_bytes).hexdigest(),
        form=campaign.form,
        scheme={"name": campaign.scheme.name, "codes": list(campaign.scheme.codes)},
        convention=campaign.spec.tilt.convention,
        noise=campaign.spec.calibration.noise,
        coverage_probability=setup.coverage,
        coverage_factor_configured=float(campaign.spec.decision.coverage_factor),
        decision_rule=campaign.decision_rule.describe(),
        lab=details,
        units={r.serial: r for r in records},
        run_info={
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "date": date,
            "elapsed_s": round(time.perf_counter() - t0, 3),
        },
    )
    return CalibrationResult(campaign, file, stations, attributions, raw_bytes)


def _load(config) -> Campaign:
    from .config import load_config

    return load_config(config)
