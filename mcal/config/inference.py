"""The inference problem of a campaign (``mcal infer``'s resolver): the ``inference`` section
resolved to the priors, the sampler settings and the tolerances the attribution needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..analysis.attribution.priors import AngleDensity, TiltPrior, UnitPrior
from ..analysis.attribution.problem import InferenceProblem, SamplerSettings
from ..errors import ConfigError
from ..parallel import resolve_workers
from ..physics.coefficients import COEFFICIENTS, UNITS, group_of
from ..physics.model import CONVENTIONS
from . import resolve
from .calibration import force_sources
from .resolve import ANGLE_UNITS, per_coefficient
from .schema import DEFAULT_TILT_PRIOR_ARCSEC, DEFAULT_TURNTABLE_SPEC_ARCSEC

if TYPE_CHECKING:
    from .campaign import Campaign

#: Default inference.reference_sigma: this fraction of full scale (1 g), in config units.
REFERENCE_SIGMA = 1.0e-5


def _reference_sigma_default(form: str, ref: np.ndarray) -> np.ndarray:
    """1e-5 of full scale (1 g) per coefficient, in the config's units: relative to |k1|
    for every output-form coefficient (k0 in output units, k1 and E in output/g) and for
    k1 in the normalised form; 1e-5 g and 1e-5 rad for K0 and e.
    """
    k1 = np.abs(ref[3:6])
    per_acc = np.r_[k1, k1, k1[[0, 0, 1, 1, 2, 2]]]  # accelerometer of each coefficient
    if form == "output":
        return REFERENCE_SIGMA * per_acc
    out = np.full(12, REFERENCE_SIGMA)
    out[3:6] = REFERENCE_SIGMA * k1
    return out


def _change_scales(form: str, inf, ref, half, ref_sigma, where: str):
    """(change_low, change_range) [12] of the log-uniform change prior (config form):
    defaults a tenth of the tolerance half-width and the whole 1 g response.
    """
    k1 = np.abs(ref[3:6])
    per_acc = np.r_[k1, k1, k1[[0, 0, 1, 1, 2, 2]]]  # |k1| of each coefficient's accelerometer
    if form == "output":
        range_default = per_acc
    else:
        range_default = np.ones(12)
        range_default[3:6] = k1
    low = per_coefficient(
        inf.change_low or {}, np.where(np.isfinite(half), half / 10, 10 * ref_sigma)
    )
    high = per_coefficient(inf.change_range or {}, range_default)
    bad = [n for n, a, b in zip(COEFFICIENTS, low, high, strict=True) if not a < b]
    if bad:
        j = COEFFICIENTS.index(bad[0])
        raise ConfigError(
            f"{where}.change_low: {bad[0]} = {low[j]:g} is not below its change_range "
            f"{high[j]:g}; the log-uniform change prior runs from change_low up to "
            "change_range (defaults: a tenth of the tolerance half-width, the whole 1 g "
            "response)"
        )
    return low, high


def _tilt_angles(inf, tilt_unit: str, where: str) -> list[AngleDensity]:
    """Each angle's mixture prior (within / beyond the levelling spec) [arcsec]. A value the
    config gives is in tilt.unit; the defaults are angles, not numbers: ±7200″ (2°) and 10″
    whatever tilt.unit is (DEFAULT_TILT_PRIOR_ARCSEC).
    """
    to_arcsec = ANGLE_UNITS[tilt_unit] / ANGLE_UNITS["arcsec"]
    given = inf.model_fields_set
    spec = (
        float(inf.turntable_spec * to_arcsec)
        if "turntable_spec" in given
        else DEFAULT_TURNTABLE_SPEC_ARCSEC
    )
    tp = inf.tilt_prior
    if "tilt_prior" not in given:
        specs: list = [None, None, None]
    elif hasattr(tp, "alpha"):
        specs = [getattr(tp, a) for a in ("alpha", "beta", "gamma")]
    else:
        specs = [tp, tp, tp]
    angles = []
    for a, d in zip(("alpha", "beta", "gamma"), specs, strict=True):
        low, high = (
            (-DEFAULT_TILT_PRIOR_ARCSEC, DEFAULT_TILT_PRIOR_ARCSEC)
            if d is None
            else (d.low * to_arcsec, d.high * to_arcsec)
        )
        if not low < -spec < spec < high:
            key = "tilt_prior" + (f".{a}" if hasattr(tp, "alpha") else "")
            raise ConfigError(
                f"{where}.{key}: [{low:g}, {high:g}] arcsec is not wider than the levelling "
                f"spec ±{spec:g} arcsec (turntable_spec); the tilt prior must reach beyond "
                "the spec on both sides"
            )
        angles.append(AngleDensity(spec, low, high, inf.beyond_spec_prior))
    return angles


def _method(inf, where: str) -> str:
    """The posterior's method (closed-form or full) for the spread shape, refusing a method
    the shape, the pooling or a shared tilt does not allow.
    """
    method = inf.method
    if method == "auto":
        method = "full" if inf.spread_shape == "uniform" else "closed-form"
    if inf.spread_shape == "uniform" and method == "closed-form":
        raise ConfigError(
            f"{where}.method = closed-form needs Gaussian coefficient priors; "
            "spread_shape: uniform needs method full (or auto)"
        )
    if isinstance(inf.pool_by, list) and method == "full":
        raise ConfigError(
            f"{where}.pool_by: pooling units needs method closed-form (Gaussian coefficient "
            "priors); the full-dimensional path fits one unit at a time"
        )
    if inf.shared_tilt and method == "full":
        raise ConfigError(
            f"{where}.shared_tilt: a shared tilt needs method closed-form (Gaussian "
            "coefficient priors); the full-dimensional path fits one unit at a time"
        )
    return method


def _unit_prior(model, inf, where: str) -> UnitPrior:
    """The unit's spike-and-slab prior of the ``inference`` section (``model``: the campaign's
    engine model, for its nominal, form and limits): the reference and its sigma, the changed
    sigma (default the tolerance half-width), the change scales.
    """
    ref = model.nominal.copy()
    r = inf.reference
    if r.k0 is not None:
        ref[0:3] = r.k0
    if r.k1 is not None:
        ref[3:6] = r.k1
    if r.E is not None:
        ref[6:12] = r.E.values()
    ref_sigma = per_coefficient(
        inf.reference_sigma or {}, _reference_sigma_default(model.form, ref)
    )
    lower, upper = model.lower, model.upper
    half = np.where(np.isfinite(upper - lower), (upper - lower) / 2, np.nan)
    default_changed = np.where(np.isfinite(half), half, 100.0 * ref_sigma)
    changed = per_coefficient(inf.changed_sigma or {}, default_changed)
    bad = [n for n, a, b in zip(COEFFICIENTS, changed, ref_sigma, strict=True) if a <= b]
    if bad:
        j = COEFFICIENTS.index(bad[0])
        raise ConfigError(
            f"{where}.changed_sigma: {bad[0]} = {changed[j]:g} is not above its "
            f"reference_sigma {ref_sigma[j]:g}; a changed coefficient must be allowed to "
            "move further than an unchanged one (the default is the tolerance half-width)"
        )
    form = model.form
    change_low, change_high = _change_scales(form, inf, ref, half, ref_sigma, where)
    return UnitPrior(
        form,
        ref,
        ref_sigma,
        changed,
        np.full(12, inf.p_change),
        slab=inf.change_prior,
        change_low=change_low,
        change_range=change_high,
    )


def _sampler(campaign: Campaign) -> SamplerSettings:
    """The sampler's settings of the ``inference`` section (its workers resolved)."""
    inf = campaign.spec.inference
    return SamplerSettings(
        walkers=int(inf.walkers),
        steps=int(inf.steps),
        max_steps=int(inf.max_steps),
        importance_samples=int(inf.importance_samples),
        workers=resolve_workers(inf.workers),
        kernel=campaign.spec.compute.kernel,
        sampler=inf.sampler,
    )


def inference_problem(campaign: Campaign, table: tuple | None = None) -> InferenceProblem:
    """The ``inference`` section of a campaign
    resolved to a frozen problem (config form; angles in arcsec), without the decision rule's
    acceptance (it needs a pilot simulation: :func:`mcal.workflow.pilot.inference_problem` adds
    it). Deterministic: no pilot runs; the configured turntable and gravity sources' moments
    (:func:`.calibration.force_sources`) come from their own seeded streams.

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    table : tuple of ForceSource, optional
        The configured turntable and gravity sources' moments, where the caller has them
        (:func:`.calibration.force_sources`, or the calibration set-up's ``table``): each is
        a Monte Carlo of ``calibration.levelling_samples`` draws, not to be drawn again.
        ``()`` for a resolution that needs no moments (the config's meaning checks, the
        levelling spec).

    Returns
    -------
    InferenceProblem
        :class:`~mcal.analysis.attribution.problem.InferenceProblem`.

    Raises
    ------
    ConfigError
        A prior the section cannot give (a changed sigma not above the reference sigma, a
        change range below its lower scale, a tilt prior not wider than the levelling spec, a
        method the spread shape or the pooling does not allow), in one line naming the key.
    """
    inf = campaign.spec.inference
    where = f"config error in {campaign.source}: inference"
    model = resolve.engine_model(campaign)
    form, tolerances = model.form, resolve.tolerances(campaign)
    unit_prior = _unit_prior(model, inf, where)
    angles = _tilt_angles(inf, campaign.spec.tilt.unit, where)
    free = CONVENTIONS[campaign.spec.tilt.convention].free_angles
    tilt_angles = [a if k in free else None for k, a in enumerate(angles)]  # fixed at 0
    method = _method(inf, where)
    descriptions = tuple(
        tolerances[n].describe(UNITS[form][group_of(n)], group_of(n)) if n in tolerances else None
        for n in COEFFICIENTS
    )
    return InferenceProblem(
        scheme=model.scheme,
        convention=campaign.spec.tilt.convention,
        noise=model.noise,
        form=form,
        lower=model.lower,
        upper=model.upper,
        tolerances=descriptions,
        unit=unit_prior,
        tilt=TiltPrior(tuple(tilt_angles), float(inf.prior_beyond_spec)),
        threshold=float(inf.threshold),
        credible=float(inf.credible),
        method=method,
        shape=inf.spread_shape,
        shared_tilt=bool(inf.shared_tilt),
        pool_by=(
            tuple(inf.pool_by)
            if isinstance(inf.pool_by, list)
            else ("auto" if inf.pool_by == "auto" and not inf.shared_tilt else ())
        ),
        seed=int(campaign.spec.seed),
        sampler=_sampler(campaign),
        name=campaign.name,
        description=campaign.spec.description,
        config_sha256=campaign.sha256,
        acceptance=None,
        table=force_sources(campaign) if table is None else tuple(table),
    )


__all__ = ["REFERENCE_SIGMA", "inference_problem"]
