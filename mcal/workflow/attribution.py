"""``mcal infer``: the units of a measured file and/or raw outputs attributed, and the file
of their verdicts (verdict.json).
"""

from __future__ import annotations

import datetime as _dt
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .._repr import compact
from .._version import __version__
from ..analysis.attribution.attribute import UnitData, coefficients_from_raw
from ..analysis.attribution.attribute import attribute as attribute_units
from ..analysis.attribution.pooling import attribute_pooled, pool_records
from ..analysis.attribution.priors import from_blocks
from ..analysis.attribution.problem import InferenceProblem
from ..analysis.attribution.results import DecisionRecord, InferenceSettingsRecord, VerdictFile
from ..analysis.attribution.wording import decision_rule, with_words
from ..compute import from_spec
from ..config import load_config
from ..config.campaign import Campaign
from ..config.schema import ComputeSpec
from ..errors import InputError
from ..io.measured import POOL_COLUMNS, as_source, pool_columns, pool_labels, read_measured
from ..io.station import output_limit, raw_outputs
from ..physics.coefficients import COEFFICIENTS, convert
from .common import honoured
from .pilot import inference_problem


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
        """The units' :class:`~mcal.analysis.attribution.results.UnitVerdict`, in order."""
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
    if isinstance(measured, dict):
        rows = {str(k): np.asarray(v, dtype=float) for k, v in measured.items()}
    elif isinstance(measured, np.ndarray | list | tuple):
        arr = np.atleast_2d(np.asarray(measured, dtype=float))
        rows = {f"unit-{k + 1}": a for k, a in enumerate(arr)}
    else:
        return measured
    bad = [k for k, v in rows.items() if v.shape != (12,)]
    if bad:
        raise InputError(
            f"measured coefficients of {bad[0]!r}: {rows[bad[0]].shape} values, expected 12 "
            "(k0_x ... E_zy in the config's unit.form)"
        )
    frame = pd.DataFrame([v for v in rows.values()], columns=list(COEFFICIENTS))
    frame.insert(0, "unit", list(rows))
    return frame


def pooling_columns(problem, present: dict) -> tuple[str, ...]:
    """The columns that pool the units (:mod:`mcal.analysis.attribution.pooling`).

    Parameters
    ----------
    problem : InferenceProblem
        Its ``pool_by``.
    present : dict
        Each input file's pooling columns.

    Returns
    -------
    tuple of str
        ``problem.pool_by``, or with 'auto' those of table and session the input files have;
        () for none.
    """
    if problem.pool_by != "auto":
        return tuple(problem.pool_by)
    found = {c for cols in present.values() for c in cols}
    return tuple(c for c in POOL_COLUMNS if c in found)


def _pools(columns, present: dict) -> dict[str, dict[str, str]] | None:
    """{serial: {column: value}} of the pooling ``columns``, from the measured file and/or
    the raw outputs (``present``: each source's pooling columns; every file that has them,
    and where both do they must agree).
    """
    if not columns:
        return None
    have = [src for src, cols in present.items() if set(columns) <= set(cols)]
    if not have:  # neither file has them: the error names the first file
        pool_labels(next(iter(present)), columns, "input")
    labels = [pool_labels(s, columns, "input") for s in have]
    if len(labels) == 2:
        for serial, values in labels[0].items():
            other = labels[1].get(serial)
            if other is not None and other != values:
                raise InputError(
                    f"unit {serial!r}: {', '.join(columns)} = {', '.join(values)} in {have[0]} "
                    f"but {', '.join(other)} in {have[1]}; the two files must agree"
                )
    merged: dict[str, tuple[str, ...]] = {}
    for lab in reversed(labels):
        merged.update(lab)
    return {s: dict(zip(columns, v, strict=True)) for s, v in merged.items()}


def read_units(problem, measured=None, raw=None, reference=None, scale=None) -> list:
    """The units to attribute, from a measured-coefficients table and/or raw
    outputs. With raw outputs alone the coefficients are fitted (eq. 9); with both, the fit must
    agree with the measured coefficients. With pooling each unit carries its pool.

    Parameters
    ----------
    problem : InferenceProblem
        The problem (scheme, form, pooling).
    measured : str, Path or pandas.DataFrame, optional
        Measured coefficients (config form).
    raw : str, Path or pandas.DataFrame, optional
        Per-position raw outputs.
    reference, scale : ndarray[12], optional
        For the check that the measured file is in the config's form.

    Returns
    -------
    list of UnitData

    Raises
    ------
    InputError
        One line naming the file, line and column of a bad row, or a unit whose fitted and
        measured coefficients disagree.
    """
    if measured is None and raw is None:
        raise InputError("give the measured coefficients (--measured) or the raw outputs (--raw)")
    measured = _as_frame(measured)
    m_src = as_source(measured, "<measured DataFrame>") if measured is not None else None
    r_src = as_source(raw, "<raw DataFrame>") if raw is not None else None
    # each file's header read once: (measured first) source -> its pooling columns
    present = {src: pool_columns(src) for src in (m_src, r_src) if src is not None}
    columns = pooling_columns(problem, present)
    if columns and problem.method == "full":
        raise InputError(
            f"pooling the units by {', '.join(columns)} needs inference.method closed-form; "
            "the full-dimensional path fits one unit at a time (set inference.pool_by: none "
            "to fit each unit alone)"
        )
    pools = _pools(columns, present)
    units = _read_units(problem, m_src, r_src, reference, scale)
    if pools is None:
        return units
    lacking = [u.serial for u in units if u.serial not in pools]
    if lacking:
        raise InputError(
            f"unit {lacking[0]!r} has no {', '.join(columns)}: it is not in the file that "
            "carries the pooling columns; give them for every unit, or --pool-by none"
        )
    return [replace(u, pool=pools[u.serial]) for u in units]


def _read_units(problem, m_src, r_src, reference, scale) -> list:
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


def attribute_on(problem, units, progress, config, scheduler, staging=None):
    """Attribute units on the config's executor (a Dask cluster when asked
    for).

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    units : list of UnitData
        The units.
    progress : callable or None
        ``progress(done, total)``.
    config : Campaign
        The config (its ``compute`` section).
    scheduler : str or None
        A Dask scheduler's address.
    staging : str or Path, optional
        Where a Dask LocalCluster keeps its scratch folders.

    Returns
    -------
    list of UnitAttribution
        In the units' order.
    """
    compute = config.spec.compute if isinstance(config, Campaign) else None
    run = attribute_pooled if any(u.pool is not None for u in units) else attribute_units
    if scheduler is None and (compute is None or compute.backend == "local"):
        return run(problem, units, progress)

    with from_spec(compute or ComputeSpec(), scheduler, staging) as ex:
        return run(problem, units, progress, ex)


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

    References
    ----------
    .. [1] DESIGN §2.8: the model and the verdict rules (as :func:`infer`).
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

    Returns
    -------
    InferenceResult
        The units' verdicts (verdict.json's content), their posterior samples and the
        pools.

    References
    ----------
    .. [1] DESIGN §2.8: the model (the tilt's mixture prior, the spike-and-slab prior of the
       unit's changes) and the verdict rules.
    .. [2] Foreman-Mackey et al. (2013), emcee: the MCMC hammer, PASP 125, 306.
    """
    if isinstance(config, InferenceProblem):
        problem = config
    else:
        campaign = config if isinstance(config, Campaign) else load_config(config)
        honoured("infer", campaign)
        problem = inference_problem(campaign)
    units = read_units(problem, measured, raw, problem.unit.reference, problem.unit.changed_sigma)
    problem = replace(problem, pool_by=tuple(units[0].pool) if units[0].pool else ())
    t0 = time.perf_counter()
    results = attribute_on(problem, units, progress, config, scheduler, staging)
    results = [replace(r, verdict=with_words(r.verdict)) for r in results]
    file = verdict_file(problem, results, measured, raw, time.perf_counter() - t0)
    return InferenceResult(problem=problem, units=results, file=file)


def verdict_file(problem, results, measured=None, raw=None, elapsed_s: float = 0.0):
    """verdict.json's content for attributed units.

    Parameters
    ----------
    problem : InferenceProblem
        The problem.
    results : list of UnitAttribution
        Their verdicts worded (:func:`~mcal.analysis.attribution.wording.with_words`).
    measured, raw : str, optional
        The input files' names.
    elapsed_s : float
        The attribution's time [s].

    Returns
    -------
    VerdictFile
        :class:`~mcal.analysis.attribution.results.VerdictFile`.
    """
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
            pool_by=[] if problem.pool_by == "auto" else list(problem.pool_by),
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
        pools=pool_records(results, problem.threshold),
        run_info={
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "elapsed_s": round(elapsed_s, 3),
        },
    )


# --- calibration from the station's outputs ------------------------------------------------------
