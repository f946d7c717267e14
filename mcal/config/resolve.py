"""The pure resolvers of a campaign's config: what the engine and the analysis are given.

A :class:`~mcal.config.Campaign` holds the validated spec and its identity, nothing else. These
functions turn it into the objects of the layers below, each a value computed afresh (they
simulate nothing and draw no random numbers):

- :func:`engine_model` — the engine's :class:`~mcal.engine.simulate.SimulationModel` of one
  run (with :func:`tilt`, :func:`table_errors` and :func:`model_terms`, its parts);
- :func:`campaign_setup` — the analysis layer's :class:`~mcal.analysis.setup.CampaignSetup`
  (scheme, nominal, tolerances and limits, the decision rule, the engine model);
- the inference problem and the calibration set-up have their own modules
  (:mod:`.inference`, :mod:`.calibration`), and the pilot simulations that apply the decision
  rule run in the workflow (:mod:`mcal.workflow.pilot`).

Each resolver is called once where a command starts and its result passed down.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..analysis.acceptance import Tolerance, expand
from ..analysis.acceptance import limits as tolerance_limits
from ..analysis.setup import CampaignSetup
from ..conformity import DecisionRule
from ..engine.distributions import DISTRIBUTIONS, Distribution, Fixed
from ..engine.simulate import Noise, SimulationModel, TableErrors, Tilt
from ..physics.coefficients import COEFFICIENTS, GROUPS
from ..physics.ieee1293 import TERMS
from ..physics.schemes import Scheme, build_scheme
from .schema import GuardSpec

if TYPE_CHECKING:
    from .campaign import Campaign

#: Angles per unit of tilt.unit [rad].
ANGLE_UNITS = {"arcsec": np.pi / 648000.0, "deg": np.pi / 180.0, "rad": 1.0}
#: Bytes per sample of the per-sample table (3 + 36 float64 + 13 bool), on disk at most.
SAMPLE_BYTES = (3 + 36) * 8 + 13


def per_coefficient(mapping: dict, default: np.ndarray) -> np.ndarray:
    """A per-coefficient array from a config
    mapping of groups (k0, k1, E) and coefficient names (a name overrides its group).

    Parameters
    ----------
    mapping : dict
        Group or coefficient name to value.
    default : ndarray[12]
        Where neither is given.

    Returns
    -------
    ndarray[12]
    """
    out = np.array(default, dtype=float)
    for group, names in GROUPS.items():
        if group in mapping:
            for n in names:
                out[COEFFICIENTS.index(n)] = mapping[group]
    for n, v in mapping.items():
        if n in COEFFICIENTS:
            out[COEFFICIENTS.index(n)] = v
    return out


def to_distribution(spec, scale: float = 1.0) -> Distribution:
    """The engine distribution of a config value.

    Parameters
    ----------
    spec : float or distribution spec
        A number (fixed) or a ``{dist: ...}`` spec.
    scale : float
        Multiplies it (a unit conversion: arcsec to rad).

    Returns
    -------
    Distribution
    """
    if spec is None:
        return Fixed(0.0)
    if isinstance(spec, int | float):
        return Fixed(float(spec) * scale)
    params = spec.model_dump(exclude={"dist"})
    return DISTRIBUTIONS[spec.dist](**params).scaled(scale)


# --- the unit and its specification ----------------------------------------------------------


def scheme(campaign: Campaign) -> Scheme:
    """The position scheme (config ``scheme``).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    Scheme

    Raises
    ------
    SchemeError
        Codes, handedness or rank the scheme cannot have.
    """
    return build_scheme(campaign.spec.scheme)


def nominal(campaign: Campaign) -> np.ndarray:
    """The unit's nominal coefficients [12] in the config's form (``unit.k0``, ``k1``, ``E``).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    ndarray[12]
    """
    u = campaign.spec.unit
    return np.array([*u.k0, *u.k1, *u.E.values()], dtype=float)


def tolerances(campaign: Campaign) -> dict[str, Tolerance]:
    """The tolerance of each coefficient, groups expanded (config ``tolerances``).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    dict of str to Tolerance
    """
    raw = {
        k: _tolerance(v)
        for k, v in campaign.spec.tolerances.items()
        if not isinstance(v, str)  # tolerances.source is the specification's name
    }
    return expand(raw)


def _tolerance(v) -> Tolerance:
    """One ``tolerances`` entry (the schema guarantees exactly one of abs and rel)."""
    if v.abs is not None:
        return Tolerance("abs", v.abs)
    assert v.rel is not None
    return Tolerance("rel", v.rel)


def tolerance_source(campaign: Campaign) -> str | None:
    """The specification the tolerances come from (``tolerances.source``), if stated.

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    str or None
    """
    source = campaign.spec.tolerances.get("source")
    return source if isinstance(source, str) else None


def limits(campaign: Campaign) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper tolerance limits [12] in the config's form (±inf where unchecked).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    tuple of ndarray[12]

    Raises
    ------
    ConfigError
        A relative tolerance of a coefficient whose nominal is zero.
    """
    return tolerance_limits(nominal(campaign), tolerances(campaign))


def spread(campaign: Campaign) -> tuple:
    """The lot's spread distribution of each coefficient (config ``unit.spread``; a name
    overrides its group), None where it is fixed.

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    tuple of Distribution or None
        [12].
    """
    given = campaign.spec.unit.spread
    out: list[Distribution | None] = [None] * 12
    for group, names in GROUPS.items():
        if group in given:
            for n in names:
                out[COEFFICIENTS.index(n)] = to_distribution(given[group])
    for n, d in given.items():
        if n in COEFFICIENTS:
            out[COEFFICIENTS.index(n)] = to_distribution(d)
    return tuple(out)


def decision_rule(campaign: Campaign) -> DecisionRule:
    """The config's ILAC-G8 decision rule (config ``decision``; a guarded rule without a
    ``guard`` gets the default w = 1·U).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    DecisionRule
        :class:`mcal.conformity.DecisionRule`.
    """
    d = campaign.spec.decision
    g = d.guard
    if d.rule != "simple" and g is None:
        g = GuardSpec(r=1.0)  # the default guard band: w = 1·U
    w = None
    if g is not None and g.w is not None:
        w = tuple(per_coefficient(g.w, np.full(12, np.nan)))
        w = tuple(None if np.isnan(x) else float(x) for x in w)
    return DecisionRule(
        rule=d.rule,
        k=float(d.coverage_factor),
        r=None if g is None else g.r,
        w=w,
        consumer_risk=None if g is None else g.consumer_risk,
    )


# --- the engine model ------------------------------------------------------------------------


def sweep_values(campaign: Campaign) -> list[float | None]:
    """The sweep's values (config ``sweep``), or ``[None]`` without a sweep.

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    list of float or None
    """
    sweep = campaign.spec.sweep
    return list(sweep.values) if sweep else [None]


def sample_table_bytes(campaign: Campaign) -> int:
    """Disk the per-sample table of ``mcal run`` needs at most (0 when it is not kept):
    samples × sweep values × :data:`SAMPLE_BYTES`.

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    int
        Bytes.
    """
    if not campaign.spec.output.samples:
        return 0
    mc = campaign.spec.monte_carlo
    n = mc.max_samples if mc.samples == "auto" else int(mc.samples)
    return n * len(sweep_values(campaign)) * SAMPLE_BYTES


def tilt(campaign: Campaign, sweep_value: float | None = None) -> Tilt:
    """The engine's tilt [rad] for one sweep value (or the plain config).

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    sweep_value : float, optional
        The swept angle's value, in ``tilt.unit``; None for the config's own tilt.

    Returns
    -------
    Tilt
    """
    t, sweep = campaign.spec.tilt, campaign.spec.sweep
    k = ANGLE_UNITS[t.unit]
    equal, alpha, beta, gamma = t.equal, t.alpha, t.beta, t.gamma
    if sweep_value is not None and sweep is not None:
        if sweep.angle == "equal":
            equal = sweep_value
        else:
            alpha, beta, gamma = (
                sweep_value if a == sweep.angle else v
                for a, v in zip(("alpha", "beta", "gamma"), (alpha, beta, gamma), strict=True)
            )
    if equal is not None:
        d = to_distribution(equal, k)
        return Tilt(t.convention, d, d, d, equal=True)
    return Tilt(
        t.convention, to_distribution(alpha, k), to_distribution(beta, k), to_distribution(gamma, k)
    )


def table_errors(campaign: Campaign) -> TableErrors:
    """The turntable and gravity sections as the engine's :class:`TableErrors` [rad].

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    TableErrors
    """
    t, g = campaign.spec.turntable, campaign.spec.gravity
    k = ANGLE_UNITS["arcsec"]
    return TableErrors(
        setting=to_distribution(t.position_error, k),
        wobble=to_distribution(t.wobble, k),
        inner_middle=to_distribution(t.orthogonality.inner_middle, k),
        middle_outer=to_distribution(t.orthogonality.middle_outer, k),
        gravity_u=float(g.u / g.value),
    )


def model_terms(campaign: Campaign) -> tuple:
    """The config's IEEE 1293 terms for the engine (config ``model``).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    tuple
        ``(term, ((coefficient, value), ...))`` per term of ``model.terms``.
    """
    m = campaign.spec.model
    return tuple(
        (t, tuple((n, float(m.values.get(n, 0.0))) for n in TERMS[t].names())) for t in m.terms
    )


def engine_model(
    campaign: Campaign, sweep_value: float | None = None, acceptance=None
) -> SimulationModel:
    """The engine model of one run of the campaign.

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    sweep_value : float, optional
        The swept angle's value, in ``tilt.unit``; None for the config's own tilt.
    acceptance : Acceptance, optional
        An :class:`~mcal.analysis.acceptance.Acceptance`: the samples are then accepted
        against its rule's acceptance limits (a guarded rule).

    Returns
    -------
    SimulationModel
    """
    lower, upper = limits(campaign)
    n = campaign.spec.noise
    extra = {}
    if acceptance is not None and acceptance.rule.guarded:
        extra = dict(
            accept_lower=acceptance.accept_lower,
            accept_upper=acceptance.accept_upper,
            outer_lower=acceptance.outer_lower,
            outer_upper=acceptance.outer_upper,
        )
    return SimulationModel(
        scheme=scheme(campaign),
        tilt=tilt(campaign, sweep_value),
        form=campaign.spec.unit.form,
        nominal=nominal(campaign),
        spread=spread(campaign),
        noise=Noise(n.white, n.quantization, n.bias_drift),
        lower=lower,
        upper=upper,
        path=campaign.spec.monte_carlo.path,
        table=table_errors(campaign),
        terms=model_terms(campaign),
        **extra,
    )


# --- the analysis layer's record -------------------------------------------------------------


def campaign_setup(campaign: Campaign) -> CampaignSetup:
    """What the analysis of the campaign needs (the design study, the certificates).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    CampaignSetup
        :class:`~mcal.analysis.setup.CampaignSetup`.
    """
    spec = campaign.spec
    model = engine_model(campaign)
    return CampaignSetup(
        name=campaign.name,
        config_sha256=campaign.sha256,
        seed=int(spec.seed),
        scheme=model.scheme,
        form=model.form,
        nominal=model.nominal,
        tolerances=tolerances(campaign),
        tolerance_source=tolerance_source(campaign),
        limits=(model.lower, model.upper),
        spread=model.spread,
        decision_rule=decision_rule(campaign),
        min_tur=float(spec.decision.min_tur),
        model=model,
        levelling_spec=None if spec.lab.levelling_spec is None else float(spec.lab.levelling_spec),
        terms=tuple(spec.model.terms),
        term_values={k: float(v) for k, v in spec.model.values.items()},
        cmc=dict(spec.lab.cmc),
        output_unit=spec.unit.output_unit,
        temperature_span=spec.checks.temperature_span,
    )


__all__ = [
    "ANGLE_UNITS",
    "SAMPLE_BYTES",
    "campaign_setup",
    "decision_rule",
    "engine_model",
    "limits",
    "model_terms",
    "nominal",
    "per_coefficient",
    "sample_table_bytes",
    "scheme",
    "spread",
    "sweep_values",
    "table_errors",
    "tilt",
    "to_distribution",
    "tolerance_source",
    "tolerances",
]
