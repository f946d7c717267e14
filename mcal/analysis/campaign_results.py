"""Typed results of a campaign: what summary.json holds, as frozen pydantic models.

``CampaignSummary`` is the whole file (``schema_version``, ``to_json``/``from_json``, JSON
Schema from ``CampaignSummary.model_json_schema()``, shipped as
``mcal/schemas/summary.schema.json``); ``RunSummary`` one entry of ``results`` (one sweep
value); ``CoefficientSummary`` one coefficient of a run. Rates carry their binomial Monte
Carlo standard error; risks are named by definition (JCGM 106 §9.5): ``consumer_risk`` and
``producer_risk`` are joint probabilities, the conditional rates have their own names.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from .._repr import compact, scalar_fields

SCHEMA_VERSION = 3  # 3: the GUM framework's estimate and first-order interval, higher order apart


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    def to_json(self) -> str:
        return self.model_dump_json(indent=2, by_alias=True) + "\n"

    def as_dict(self) -> dict:
        """The JSON-ready dict, keys as in the file."""
        return self.model_dump(mode="json", by_alias=True)

    @classmethod
    def from_json(cls, text: str):
        return cls.model_validate_json(text)

    def __repr__(self) -> str:
        """One line: the type and its first scalar fields (:mod:`mcal._repr`)."""
        return compact(type(self).__name__, **scalar_fields(self))


class Rate(_Frozen):
    """A Monte Carlo rate: count / n with its binomial standard error √(p(1 − p)/n); at a
    count of 0 or n the rule-of-three 95 % bound 3/n.

    Attributes
    ----------
    rate : float
        count / n.
    se : float or None
        Its binomial standard error √(p(1 − p)/n) (None for n = 0).
    count : int
        The events.
    n : int
        The calibrations.
    rule_of_three_95 : float or None
        At a count of 0 or n, the 95 % bound 3/n that a zero standard error does not give.
    """

    rate: float
    se: float | None
    count: int
    n: int
    rule_of_three_95: float | None = None


class PassAll(Rate):
    """The joint acceptance rate: every checked coefficient accepted.

    Attributes
    ----------
    limiting : str or None
        The coefficient rejected most often (None when none is).
    """

    limiting: str | None  # the coefficient rejected most often (None when none is)


class Histogram(_Frozen):
    """A coarse histogram of one coefficient's estimation error, for plots.

    Attributes
    ----------
    lo : float
        The bins' lower edge, in the coefficient's unit (the config's form).
    hi : float
        Their upper edge.
    counts : list of int
        Samples per bin.
    underflow : int
        Samples below ``lo``.
    overflow : int
        Samples above ``hi``.
    """

    lo: float
    hi: float
    counts: list[int]
    underflow: int
    overflow: int


class Decision(_Frozen):
    """The decision rule applied to one coefficient (u from the campaign's simulation).

    Attributes
    ----------
    u : float
        The measurement uncertainty: the estimation error's standard deviation in the
        campaign's pilot simulation, in the coefficient's unit (the config's form).
    u_se : float
        Its Monte Carlo standard error.
    U : float
        The expanded uncertainty k·u.
    k : float
        The coverage factor.
    w : float
        The guard band.
    accept_lower : float or None
        The lower acceptance limit (None: none).
    accept_upper : float or None
        The upper acceptance limit.
    """

    u: float
    u_se: float
    U: float
    k: float
    w: float
    accept_lower: float | None
    accept_upper: float | None


class Conformity(_Frozen):
    """JCGM 106 §9.5 rates of one coefficient or of the unit.

    Attributes
    ----------
    p_conforming : Rate
        P(the true value within its tolerance): the lot's.
    p_accept : Rate
        P(accepted under the rule).
    consumer_risk : Rate
        P(non-conforming and accepted): a joint probability (JCGM 106 §9.5.2).
    producer_risk : Rate
        P(conforming and rejected): joint.
    p_nonconforming_given_accepted : Rate or None
        P(non-conforming | accepted): conditional (None with no accepted unit).
    p_rejected_given_conforming : Rate or None
        P(rejected | conforming): conditional.
    counts : dict of str to int
        The four cells' counts.
    statements : dict of str to Rate or None
        A non-binary rule's statements' rates.
    """

    p_conforming: Rate
    p_accept: Rate
    consumer_risk: Rate  # P(non-conforming and accepted), joint
    producer_risk: Rate  # P(conforming and rejected), joint
    p_nonconforming_given_accepted: Rate | None
    p_rejected_given_conforming: Rate | None
    counts: dict[str, int]
    statements: dict[str, Rate] | None = None  # non-binary rule


class BudgetTerm(_Frozen):
    """One source's contribution to one coefficient (mcal.analysis.budget).

    Attributes
    ----------
    u_mc : float
        The error's standard deviation with only this source acting (common random numbers),
        in the coefficient's unit (the config's form).
    mean_mc : float
        That error's mean: a systematic effect.
    sensitivity : float
        The first-order derivative (RSS over the source's inputs), per the input's unit.
    u_first : float
        The first-order GUM contribution.
    u_second : float
        The second-order GUM term (normal inputs).
    """

    u_mc: float  # std of the error with only this source acting (common random numbers)
    mean_mc: float  # mean of that error (a systematic effect)
    sensitivity: float  # first-order derivative (RSS over the source's inputs)
    u_first: float  # first-order GUM contribution
    u_second: float  # second-order GUM term (normal inputs)


class CombinedU(_Frozen):
    """The combined uncertainty and the sum check of the one-source runs.

    Attributes
    ----------
    mc : float
        The combined standard uncertainty, every source together (Monte Carlo, common random
        numbers), in the coefficient's unit (the config's form).
    one_at_a_time_rss : float
        The RSS of the one-source runs' u_mc.
    interaction : float
        (mc² − Σ u_mc²) / mc²: what the sources do together.
    gum_first : float
        The first-order GUM combined uncertainty.
    gum_second : float
        With the second-order terms.
    """

    mc: float  # all sources together (common random numbers)
    one_at_a_time_rss: float
    interaction: float  # (mc² − Σ u_mc²) / mc²
    gum_first: float
    gum_second: float


class HigherOrderGum(_Frozen):
    """The higher-order GUM result (GUM 5.1.2, normal inputs), checked as the first-order one.

    Attributes
    ----------
    u : float
        The higher-order combined uncertainty, in the coefficient's unit (the config's
        form).
    mean : float
        The estimate plus the second-order mean shift ½ Σ ∂²y/∂x² u².
    interval : list of float
        estimate ± k_p·u.
    d_low : float
        |its lower end − Monte Carlo's|.
    d_high : float
        |its upper end − Monte Carlo's|.
    decided : bool
        The Monte Carlo endpoints are good to δ/5 (or the run adaptive).
    validated : bool
        Both d within δ.
    """

    u: float
    mean: float  # the estimate plus the second-order mean shift ½ Σ ∂²y/∂x² u²
    interval: list[float]  # estimate ± k_p·u
    d_low: float
    d_high: float
    decided: bool
    validated: bool


class GumValidation(_Frozen):
    """JCGM 101 §8: the GUM uncertainty framework's result — the model at the input
    estimates, the first-order u of the law of propagation — against the Monte Carlo one.

    Attributes
    ----------
    estimate : float
        The GUM framework's estimate: the model at the input estimates, in the coefficient's
        unit (the config's form).
    u_first : float
        The first-order u of the law of propagation.
    u_second : float
        The higher-order u (GUM 5.1.2).
    interval : list of float
        estimate ± k_p·u_first: the interval validated.
    mc_interval : list of float
        Monte Carlo's probabilistically symmetric interval.
    mc_mean : float
        Monte Carlo's mean.
    d_low : float
        |interval[0] − mc_interval[0]|.
    d_high : float
        |interval[1] − mc_interval[1]|.
    delta : float
        The numerical tolerance δ of u at n_dig digits (JCGM 101 §7.9.2).
    mc_endpoint_se : float
        The standard error of Monte Carlo's interval endpoints.
    decided : bool
        The endpoints are good to δ/5 (or the run adaptive); else 'not decided'.
    validated : bool
        d_low and d_high within δ (JCGM 101 §8).
    reason : str
        Why, with the shortfall (first-order u against Monte Carlo's, the mean shift).
    higher_order : HigherOrderGum
        The higher-order result, checked the same way.
    """

    estimate: float
    u_first: float
    u_second: float
    interval: list[float]  # estimate ± k_p·u_first
    mc_interval: list[float]
    mc_mean: float
    d_low: float
    d_high: float
    delta: float
    mc_endpoint_se: float  # standard error of the Monte Carlo interval endpoints
    decided: bool  # the endpoints good to δ/5 (or an adaptive run)
    validated: bool
    reason: str
    higher_order: HigherOrderGum


class AdaptiveCriterion(_Frozen):
    """The four stabilisation statistics (2s) of one coefficient and its tolerance δ.

    Attributes
    ----------
    y : float
        2s of the batch means of the estimate.
    u : float
        2s of the batches' u.
    low : float
        2s of the interval's lower ends.
    high : float
        2s of its upper ends.
    delta : float
        The tolerance δ they are held to.
    """

    y: float
    u: float
    low: float
    high: float
    delta: float


class AdaptiveRecord(_Frozen):
    """samples: auto (JCGM 101 §7.9).

    Attributes
    ----------
    batches : int
        h, the batches run.
    batch_size : int
        M, the samples per batch.
    samples : int
        h·M.
    decided_by : str
        'tolerance' (every criterion within δ) or 'max_samples'.
    n_dig : int
        The significant digits of u held.
    criteria : dict of str to AdaptiveCriterion
        Per coefficient.
    """

    batches: int
    batch_size: int
    samples: int
    decided_by: str  # 'tolerance' or 'max_samples'
    n_dig: int
    criteria: dict[str, AdaptiveCriterion]


class CoefficientSummary(_Frozen):
    """One coefficient of one run: error statistics, pass rate, risks, decision numbers.

    Attributes
    ----------
    unit : str
        The coefficient's unit.
    nominal : float
        The nominal value.
    tolerance : str or None
        The tolerance in words (None: not checked).
    lower : float or None
        The lower tolerance limit.
    upper : float or None
        The upper tolerance limit.
    mean_err : float
        The estimation error's mean (estimate − true), in the coefficient's unit (the
        config's form).
    mean_err_se : float
        Its Monte Carlo standard error.
    std_err : float
        The error's standard deviation.
    rel_mean_err : float or None
        mean_err / |nominal| (None for a nominal of 0).
    median_err : float
        The error's median.
    ci95 : list of float
        The error's central 95 % interval (histogram quantiles).
    min_err : float
        The smallest error.
    max_err : float
        The largest.
    max_abs_err : float
        The largest |error|.
    checked : bool
        The coefficient has a tolerance.
    pass_ : Rate
        The acceptance rate under the decision rule (``pass`` in the file).
    conformity : Conformity
        The JCGM 106 §9.5 rates.
    decision : Decision or None
        The rule's numbers (u, U, w, acceptance limits).
    histogram : Histogram
        The error's histogram.
    budget : dict of str to BudgetTerm or None
        Per source (monte_carlo.budget).
    u_combined : CombinedU or None
        The combined uncertainty and its checks.
    gum : GumValidation or None
        The GUM framework validated against Monte Carlo.
    """

    unit: str
    nominal: float
    tolerance: str | None
    lower: float | None
    upper: float | None
    mean_err: float
    mean_err_se: float
    std_err: float
    rel_mean_err: float | None
    median_err: float
    ci95: list[float]
    min_err: float
    max_err: float
    max_abs_err: float
    checked: bool
    #: The acceptance rate under the decision rule (``pass`` in the file; a Python keyword).
    pass_: Rate = Field(alias="pass")
    conformity: Conformity
    decision: Decision | None
    histogram: Histogram
    budget: dict[str, BudgetTerm] | None = None
    u_combined: CombinedU | None = None
    gum: GumValidation | None = None


class RunSummary(_Frozen):
    """One engine run (one sweep value): its coefficients and the all-coefficient rates.

    Attributes
    ----------
    sweep_value : float or None
        The run's sweep value, in the tilt section's unit.
    samples : int
        Its calibrations.
    path : str
        The engine's path (fast or full).
    quantile_method : str
        How the quantiles were estimated (the streamed histogram).
    coefficients : dict of str to CoefficientSummary
        Per coefficient.
    pass_all : PassAll
        Every checked coefficient accepted.
    conformity_all : Conformity
        The unit's rates: every coefficient together.
    budget_sources : list of dict or None
        The budget's sources, with their words.
    budget_samples : int or None
        Calibrations of each one-source run.
    adaptive : AdaptiveRecord or None
        samples: auto's record.
    """

    sweep_value: float | None
    samples: int
    path: str
    quantile_method: str
    coefficients: dict[str, CoefficientSummary]
    pass_all: PassAll
    conformity_all: Conformity
    budget_sources: list[dict[str, str]] | None = None
    budget_samples: int | None = None
    adaptive: AdaptiveRecord | None = None


class SchemeRecord(_Frozen):
    """The calibration scheme of a run.

    Attributes
    ----------
    name : str
        Its registry name, or 'custom'.
    codes : list of str
        Its position codes, in order.
    """

    name: str
    codes: list[str]


class SweepRecord(_Frozen):
    """The tilt sweep of a campaign.

    Attributes
    ----------
    angle : str
        The swept angle (or 'all').
    values : list of float
        Its values.
    unit : str
        Their unit (the tilt section's).
    """

    angle: str
    values: list[float]
    unit: str


class GuardRecord(_Frozen):
    """The guard band as configured.

    Attributes
    ----------
    r : float or None
        w = r·U.
    consumer_risk : float or None
        The risk target a guard band is solved for.
    w_given : bool
        w given directly per coefficient.
    """

    r: float | None
    consumer_risk: float | None
    w_given: bool


class DecisionRuleRecord(_Frozen):
    """The decision rule of a campaign (ILAC-G8).

    Attributes
    ----------
    rule : str
        simple, guarded, relaxed or a non-binary rule.
    coverage_factor : float
        k of U = k·u.
    guard : GuardRecord
        The guard band as configured.
    uncertainty : str
        Where u comes from.
    description : str
        The rule in words.
    """

    rule: str
    coverage_factor: float
    guard: GuardRecord
    uncertainty: str
    description: str


class CampaignSummary(_Frozen):
    """summary.json.

    Attributes
    ----------
    schema_version : int
        The file's schema version.
    mcal_version : str
        The mcal that wrote it.
    name : str
        The campaign's name.
    description : str
        Its description.
    serial : str or None
        The unit's serial, where given.
    seed : int
        The random seed.
    samples : int
        Calibrations per run.
    form : str
        The coefficients' form.
    scheme : SchemeRecord
        The calibration scheme.
    convention : str
        The tilt convention.
    config_sha256 : str
        The resolved config's SHA-256.
    source : str
        The config file.
    source_sha256 : str
        Its bytes' SHA-256.
    overrides : dict
        The command line's overrides.
    decision_rule : DecisionRuleRecord
        The decision rule.
    sweep : SweepRecord or None
        The tilt sweep.
    results : list of RunSummary
        One per sweep value.
    run_info : dict
        When and how long (created_utc, elapsed_s [s]).
    """

    schema_version: int = SCHEMA_VERSION
    mcal_version: str
    name: str
    description: str
    serial: str | None
    seed: int
    samples: int
    form: str
    scheme: SchemeRecord
    convention: str
    config_sha256: str
    source: str
    source_sha256: str
    overrides: dict
    decision_rule: DecisionRuleRecord
    sweep: SweepRecord | None
    results: list[RunSummary]
    run_info: dict[str, float | str]


__all__ = [
    "SCHEMA_VERSION",
    "CampaignSummary",
    "CoefficientSummary",
    "Conformity",
    "Decision",
    "Rate",
    "RunSummary",
]
