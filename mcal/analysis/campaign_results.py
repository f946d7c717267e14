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
    """

    rate: float
    se: float | None
    count: int
    n: int
    rule_of_three_95: float | None = None


class PassAll(Rate):
    limiting: str | None  # the coefficient rejected most often (None when none is)


class Histogram(_Frozen):
    lo: float
    hi: float
    counts: list[int]
    underflow: int
    overflow: int


class Decision(_Frozen):
    """The decision rule applied to one coefficient (u from the campaign's simulation)."""

    u: float
    u_se: float
    U: float
    k: float
    w: float
    accept_lower: float | None
    accept_upper: float | None


class Conformity(_Frozen):
    """JCGM 106 §9.5 rates of one coefficient or of the unit."""

    p_conforming: Rate
    p_accept: Rate
    consumer_risk: Rate  # P(non-conforming and accepted), joint
    producer_risk: Rate  # P(conforming and rejected), joint
    p_nonconforming_given_accepted: Rate | None
    p_rejected_given_conforming: Rate | None
    counts: dict[str, int]
    statements: dict[str, Rate] | None = None  # non-binary rule


class BudgetTerm(_Frozen):
    """One source's contribution to one coefficient (mcal.analysis.budget)."""

    u_mc: float  # std of the error with only this source acting (common random numbers)
    mean_mc: float  # mean of that error (a systematic effect)
    sensitivity: float  # first-order derivative (RSS over the source's inputs)
    u_first: float  # first-order GUM contribution
    u_second: float  # second-order GUM term (normal inputs)


class CombinedU(_Frozen):
    """The combined uncertainty and the sum check of the one-source runs."""

    mc: float  # all sources together (common random numbers)
    one_at_a_time_rss: float
    interaction: float  # (mc² − Σ u_mc²) / mc²
    gum_first: float
    gum_second: float


class HigherOrderGum(_Frozen):
    """The higher-order GUM result (GUM 5.1.2, normal inputs), checked as the first-order one."""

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
    """The four stabilisation statistics (2s) of one coefficient and its tolerance δ."""

    y: float
    u: float
    low: float
    high: float
    delta: float


class AdaptiveRecord(_Frozen):
    """samples: auto (JCGM 101 §7.9)."""

    batches: int
    batch_size: int
    samples: int
    decided_by: str  # 'tolerance' or 'max_samples'
    n_dig: int
    criteria: dict[str, AdaptiveCriterion]


class CoefficientSummary(_Frozen):
    """One coefficient of one run: error statistics, pass rate, risks, decision numbers."""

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
    """One engine run (one sweep value): its coefficients and the all-coefficient rates."""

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
    name: str
    codes: list[str]


class SweepRecord(_Frozen):
    angle: str
    values: list[float]
    unit: str


class GuardRecord(_Frozen):
    r: float | None
    consumer_risk: float | None
    w_given: bool


class DecisionRuleRecord(_Frozen):
    rule: str
    coverage_factor: float
    guard: GuardRecord
    uncertainty: str
    description: str


class CampaignSummary(_Frozen):
    """summary.json."""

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
