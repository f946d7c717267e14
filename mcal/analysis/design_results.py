"""Typed results of a design study (``mcal design``): what design.json holds, as frozen
pydantic models. ``DesignFile`` is the whole file (JSON Schema shipped as
``mcal/schemas/design.schema.json``); ``SchemeDesign`` one scheme's risk curve and its
largest levelling spec; ``RiskRow`` one levelling spec of it. The risks are joint
probabilities of the unit (all coefficients), JCGM 106 §9.5, each a Monte Carlo
:class:`~.campaign_results.Rate` with its binomial standard error.
"""

from __future__ import annotations

from pydantic import Field

from .campaign_results import Rate, _Frozen

SCHEMA_VERSION = 1


class RiskRow(_Frozen):
    """The risks at one levelling spec (α, β — and γ in the body convention — uniform on
    ±spec_arcsec).

    Attributes
    ----------
    spec_arcsec : float
        The levelling spec [arcsec].
    consumer_risk : Rate
        P(the unit is non-conforming and accepted), joint.
    producer_risk : Rate
        P(the unit is conforming and rejected), joint.
    pass_ : Rate
        P(the unit is accepted) (``pass`` in the file).
    p_conforming : Rate
        P(the unit is conforming).
    tur_min : float or None
        The smallest test uncertainty ratio (tolerance half-width / k·u) of the checked
        coefficients at this spec.
    tur_min_coefficient : str or None
        Its coefficient.
    """

    spec_arcsec: float
    consumer_risk: Rate
    producer_risk: Rate
    pass_: Rate = Field(alias="pass")
    p_conforming: Rate
    tur_min: float | None = None
    tur_min_coefficient: str | None = None


class TermBias(_Frozen):
    """The bias a left-out IEEE 1293 term leaves in one coefficient (config form).

    Attributes
    ----------
    term : str
        The IEEE 1293 term.
    coefficient : str
        The coefficient it biases.
    bias : float
        The bias, in the coefficient's unit (config form).
    share : float or None
        |bias| over the tolerance half-width (None: not checked).
    """

    term: str
    coefficient: str
    bias: float
    share: float | None


class TermEffects(_Frozen):
    """The configured IEEE 1293 terms on one scheme (exact, from its design matrix).

    Attributes
    ----------
    identified : list of str
        The term coefficients the scheme identifies when fitted together.
    unidentified : dict of str to str
        The others, each with what it equals at every position.
    biases : list of TermBias
        Left out of the linear fit: the bias of each nonzero term per coefficient.
    """

    identified: list[str]
    unidentified: dict[str, str]
    biases: list[TermBias]


class SchemeDesign(_Frozen):
    """One scheme of the study.

    Attributes
    ----------
    codes : list of str
        Its position codes.
    sensitivity : dict of str to dict of str to float
        d(estimated coefficient)/d(angle) at zero tilt [the coefficient's unit per arcsec],
        coefficient to {alpha, beta, gamma}.
    first_order_free : list of str
        The coefficients no angle moves to first order.
    max_spec_arcsec : float or None
        The largest levelling spec at and below which both risks meet their targets (refined
        by bisection) [arcsec]; None when even a level table does not.
    max_spec_grid_arcsec : float or None
        The same on the grid alone.
    risks : list of RiskRow
        The risk curve.
    terms : TermEffects or None
        What the configured IEEE 1293 terms do on this scheme.
    """

    codes: list[str]
    sensitivity: dict[str, dict[str, float]]
    first_order_free: list[str]
    max_spec_arcsec: float | None
    max_spec_grid_arcsec: float | None
    risks: list[RiskRow]
    terms: TermEffects | None = None


class RankEntry(_Frozen):
    """One scheme's place in the ranking: its risks at the table's levelling spec.

    Attributes
    ----------
    scheme : str
        The scheme.
    spec_arcsec : float
        The spec it is ranked at [arcsec].
    consumer_risk : float
        Its joint R_C there.
    producer_risk : float
        Its joint R_P there.
    worst_over_target : float
        max(R_C / its target, R_P / its target): below 1 both targets are met.
    tur_min : float or None
        The smallest TUR there.
    """

    scheme: str
    spec_arcsec: float
    consumer_risk: float
    producer_risk: float
    worst_over_target: float
    tur_min: float | None = None


class GuardLever(_Frozen):
    """The guard band that meets the consumer's-risk target, and what it costs.

    Attributes
    ----------
    scheme : str
        The best scheme.
    spec_arcsec : float
        The reference spec [arcsec].
    r : float
        w = r·U of a guarded binary rule (ILAC-G8 §4.2.2): the smallest r whose joint R_C is
        within its target on the design's calibrations.
    feasible : bool
        False when that band would be as wide as a tolerance.
    consumer_risk : Rate
        P(non-conforming and accepted), joint, under that band.
    producer_risk : Rate
        P(conforming and rejected), joint, under that band: its cost.
    producer_risk_simple : Rate
        The same under simple acceptance (w = 0).
    """

    scheme: str
    spec_arcsec: float
    r: float
    feasible: bool
    consumer_risk: Rate
    producer_risk: Rate
    producer_risk_simple: Rate


class Targets(_Frozen):
    """The risk targets a spec must meet.

    Attributes
    ----------
    producer_risk : float
        The joint R_P target.
    consumer_risk : float
        The joint R_C target.
    """

    producer_risk: float
    consumer_risk: float


class RiskDefinitions(_Frozen):
    """Each risk's definition in words.

    Attributes
    ----------
    consumer_risk : str
        R_C's definition in words.
    producer_risk : str
        R_P's.
    """

    consumer_risk: str
    producer_risk: str


class DesignFile(_Frozen):
    """design.json: the design study of one campaign.

    Attributes
    ----------
    schema_version : int
        The file's schema version.
    mcal_version : str
        The mcal that wrote it.
    name : str
        The campaign's name.
    config_sha256 : str
        The config's SHA-256.
    elapsed_s : float or None
        The study's time [s].
    convention : str
        The tilt convention.
    form : str
        The coefficients' form.
    samples : int
        Calibrations per scheme and spec.
    targets : Targets
        The risk targets.
    specs_arcsec : list of float
        The levelling specs of the grid [arcsec].
    decision_rule : str
        The decision rule in words.
    tilt_model : str
        How the tilt is drawn at each spec, in words.
    risk_definitions : RiskDefinitions
        The risks' definitions.
    schemes : dict of str to SchemeDesign
        Per scheme.
    recommended : str or None
        The scheme with the loosest levelling spec meeting both targets; None when none
        does.
    reference_spec_arcsec : float
        The spec the ranking is at: the lab's levelling spec, or the grid's smallest
        [arcsec].
    ranking : list of RankEntry
        The schemes at the reference spec, best first.
    binding : str
        What limits the best scheme (the unit or the tilt), with its numbers.
    levers : list of str
        What would move it.
    guard_band : GuardLever or None
        The guard band of the best scheme that meets the R_C target, with the R_P it costs.
    """

    schema_version: int = SCHEMA_VERSION
    mcal_version: str = ""
    name: str = ""
    config_sha256: str = ""
    elapsed_s: float | None = None
    convention: str
    form: str
    samples: int
    targets: Targets
    specs_arcsec: list[float]
    decision_rule: str
    tilt_model: str
    risk_definitions: RiskDefinitions
    schemes: dict[str, SchemeDesign]
    recommended: str | None
    reference_spec_arcsec: float = 0.0
    ranking: list[RankEntry] = []
    binding: str = ""
    levers: list[str] = []
    guard_band: GuardLever | None = None


__all__ = [
    "SCHEMA_VERSION",
    "DesignFile",
    "GuardLever",
    "RankEntry",
    "RiskDefinitions",
    "RiskRow",
    "SchemeDesign",
    "Targets",
    "TermBias",
    "TermEffects",
]
