"""``mcal run``: a campaign in, its runs and summary out.

``run(campaign)`` performs one engine run per sweep value (each with its own random stream)
and assembles the :class:`CampaignResult`. Nothing here writes files but
:meth:`CampaignResult.save`; see :mod:`mcal.io`.
"""

from __future__ import annotations

import datetime as _dt
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .._repr import compact
from .._version import __version__
from ..analysis.adaptive import campaign_samples
from ..analysis.budget import budget, gum_validation
from ..analysis.campaign_results import (
    AdaptiveCriterion,
    AdaptiveRecord,
    CampaignSummary,
    RunSummary,
)
from ..analysis.summary import summarise_run
from ..compute import from_spec
from ..config import load_config, resolve
from ..config.campaign import Campaign
from ..engine.kernel import resolve as resolve_kernel
from ..engine.simulate import BLOCK, SimulationResult, simulate
from ..errors import ConfigError
from ..io.folder import claim
from ..io.results import write_results
from ..io.samples import SampleStore
from ..physics.coefficients import COEFFICIENTS
from . import pilot
from .common import honoured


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
        out = Path(folder) if folder is not None else self.campaign.output_dir
        with claim(out, "run", replace=replace) as claimed:
            extra = None
            if report:
                # optional heavy dependency: the report extra (matplotlib, WeasyPrint)
                from ..report import campaign_report_writer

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
    entry: RunSummary,
    model,
    res,
    n: int,
    seed: int,
    index: int,
    n_dig: int,
    ex=None,
    kernel=None,
    chunk: int = 16384,
    adaptive: bool = False,
) -> RunSummary:
    """The run's summary with its budget and its GUM validation (``adaptive``: the run's
    samples came from JCGM 101 §7.9's adaptive procedure).
    """
    b = budget(model, n, seed, index, executor=ex, kernel=kernel, chunk=chunk)
    g = gum_validation(b.gum, res.errors, n_dig, res.n, adaptive=adaptive)
    coefficients = {
        name: c.model_copy(
            update={
                "budget": b.coefficients[name].budget,
                "u_combined": b.coefficients[name].u_combined,
                "gum": g[name],
            }
        )
        for name, c in entry.coefficients.items()
    }
    return entry.model_copy(
        update={
            "budget_sources": b.sources,
            "budget_samples": b.samples,
            "coefficients": coefficients,
        }
    )


def _adaptive_record(a, n_dig: int) -> AdaptiveRecord:
    """The record of JCGM 101 §7.9's adaptive procedure (its batches and each criterion)."""
    crit = {}
    for i, name in enumerate(COEFFICIENTS):
        if a.criteria:
            crit[name] = AdaptiveCriterion(
                y=float(a.criteria["s_y"][i]),
                u=float(a.criteria["s_u"][i]),
                low=float(a.criteria["s_low"][i]),
                high=float(a.criteria["s_high"][i]),
                delta=float(a.criteria["delta"][i]),
            )
    return AdaptiveRecord(
        batches=a.batches,
        batch_size=a.batch_size,
        samples=a.samples,
        decided_by=a.decided_by,
        n_dig=n_dig,
        criteria=crit,
    )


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

    References
    ----------
    .. [1] Xu Q., Liu J., Wang P., Yu P. (2019), "Effect of Turntable's Unbalanced Error on
       Accelerometer Calibration Accuracy", J. Nanjing Univ. Aeronaut. Astronaut. 51(S):63-67:
       the 12-position scheme and its least-squares estimator (eq. 8-9), DESIGN §2.1.
    .. [2] JCGM 101:2008, Evaluation of measurement data — Supplement 1 to the GUM:
       propagation of distributions using a Monte Carlo method (§7.9 adaptive procedure, §8
       validation of the GUM uncertainty framework).
    .. [3] JCGM 106:2012, The role of measurement uncertainty in conformity assessment
       (global consumer's and producer's risks, §9).
    """
    if not isinstance(campaign, Campaign):
        campaign = load_config(campaign)
    honoured("run", campaign)
    if campaign.spec.monte_carlo.budget:
        honoured("budget", campaign)
    _check_disk(campaign, staging)
    with from_spec(campaign.spec.compute, scheduler, staging) as ex:
        return _run(campaign, progress, ex, staging)


def _check_disk(campaign: Campaign, staging) -> None:
    """Refuse a run whose per-sample table would not fit where it is staged (at most 90 %
    of the free space): one line naming monte_carlo.samples.
    """
    need = resolve.sample_table_bytes(campaign)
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
        runs = len(resolve.sweep_values(campaign))
        most = int(0.9 * free / (need / n))
        raise ConfigError(
            f"monte_carlo.samples = {n}"
            + (f" × {runs} sweep values" if runs > 1 else "")
            + f": keeping the per-sample table needs about {need / 1e9:.1f} GB of disk but "
            f"{free / 1e9:.1f} GB is free in {shown}; "
            f"set output.samples: false (--no-samples) or use at most {most} samples"
        )


def _sweep_run(campaign: Campaign, k: int, value, done: int, progress, ex, kernel, store):
    """The engine run of sweep value ``value`` (index ``k``), adaptive where
    ``monte_carlo.samples = auto``, and its summary entry: (run, entry). ``done``: the
    samples of the runs before it, for the progress over the whole campaign.
    """
    spec = campaign.spec
    mc = spec.monte_carlo
    acceptance = pilot.acceptance(campaign, value, k)
    model = resolve.engine_model(campaign, value, acceptance)
    lower, upper = model.lower, model.upper
    auto = mc.samples == "auto"
    adaptive = None
    n_run = mc.max_samples if auto else int(mc.samples)
    # the total the progress runs to: known only run by run when the samples are adaptive
    total = n_run * len(resolve.sweep_values(campaign))
    if auto:
        adaptive = campaign_samples(model, spec.seed, k, 0.95, mc.n_dig, mc.max_samples)
        n_run = adaptive.samples
        if adaptive.decided_by == "max_samples":
            warnings.warn(
                f"monte_carlo.samples = auto reached max_samples = {mc.max_samples} before "
                f"every coefficient was stable to {mc.n_dig} significant digits; the "
                "summary says which criteria were not met",
                stacklevel=3,
            )

    def report(n_done, _n):
        if progress is not None:
            progress(done + n_done, done + n_run if auto else total)

    res = simulate(
        model,
        n_run,
        seed=spec.seed,
        stream=k,
        chunk=mc.chunk,
        keep_samples=spec.output.samples,
        progress=report,
        workers=ex.workers,
        sink=None if store is None else _sink(store, value),
        executor=ex,
        kernel=kernel,
    )
    entry = summarise_run(
        res,
        model.nominal,
        lower,
        upper,
        resolve.tolerances(campaign),
        model.form,
        acceptance,
        value,
    )
    if mc.budget:
        entry = _add_budget(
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
            adaptive is not None,
        )
    if adaptive is not None:
        entry = entry.model_copy(update={"adaptive": _adaptive_record(adaptive, mc.n_dig)})
    return res, entry


def _summary(campaign: Campaign, n: int, entries: list, elapsed_s: float) -> dict:
    """summary.json's content: the campaign's identity, its decision rule and the entries."""
    spec = campaign.spec
    rule, scheme = resolve.decision_rule(campaign), resolve.scheme(campaign)
    return {
        "mcal_version": __version__,
        "name": spec.name,
        "description": spec.description,
        "serial": spec.unit.serial,
        "seed": spec.seed,
        "samples": n,
        "form": campaign.spec.unit.form,
        "scheme": {"name": scheme.name, "codes": list(scheme.codes)},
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
            "elapsed_s": round(elapsed_s, 3),
        },
    }


def _run(campaign: Campaign, progress, ex, staging=None) -> CampaignResult:
    spec = campaign.spec
    mc = spec.monte_carlo
    values = resolve.sweep_values(campaign)
    auto = mc.samples == "auto"
    n = mc.max_samples if auto else int(mc.samples)
    # run_info.elapsed_s counts from here: the kernel's load is part of what the run costs
    t0 = time.perf_counter()
    # the kernel for the whole campaign: 'auto' weighs loading numba against all its runs'
    # blocks (none when the per-sample table is kept: those runs are numpy's). Its load is
    # left to the engine, which overlaps it with a first worker's blocks (kernel.PENDING).
    blocks = 0 if spec.output.samples else -(-n * len(values) // BLOCK)
    kernel = resolve_kernel(spec.compute.kernel, blocks, ex.workers, defer=True)
    store = None
    if spec.output.samples:
        store = SampleStore(Path(staging) if staging is not None else None)
    runs: list[SimulationResult] = []
    entries: list[RunSummary] = []
    for k, value in enumerate(values):
        done = sum(r.n for r in runs)
        res, entry = _sweep_run(campaign, k, value, done, progress, ex, kernel, store)
        runs.append(res)
        entries.append(entry)
    n = sum(r.n for r in runs) // len(runs) if auto else n
    summary = _summary(campaign, n, entries, time.perf_counter() - t0)
    return CampaignResult(
        campaign=campaign,
        runs=runs,
        store=store,
        preview=pd.concat(
            [_with_sweep(r.preview, v) for r, v in zip(runs, values, strict=True)],
            ignore_index=True,
        ),
        record=CampaignSummary.model_validate(summary),
    )
