"""Typed results of attribution: what verdict.json holds, as frozen pydantic models.

``UnitVerdict`` is one unit's entry; ``VerdictFile`` the whole file. Both carry
``schema_version``; ``to_json``/``from_json`` round-trip them, and their JSON Schema is
``VerdictFile.model_json_schema()``. Probabilities are named by their definition:

- ``p_tilt_beyond_spec`` — P(the table is beyond its levelling spec | data): posterior
  probability, under the whole model, that a tilt angle the data identify is outside ±spec;
- ``p_changed[c]`` — P(coefficient c changed from the reference | data);
- ``p_within_tolerance[c]`` / ``p_out_of_tolerance[c]`` — P(the unit's true coefficient,
  with the tilt removed, within / outside its tolerance | data); ``all`` / ``any`` for the
  joint events.

Text for people (the recommendation and warnings) is added by the command line from
:mod:`mcal.analysis.wording`; the analysis fills the numbers and codes.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

from ..._repr import compact, scalar_fields

# 5: pools, units' pool, settings.pool_by; 4: diagnostics.sampler; 3: probabilities null
# when withheld, fit.largest
SCHEMA_VERSION = 5


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    def to_json(self) -> str:
        return self.model_dump_json(indent=2)

    @classmethod
    def from_json(cls, text: str):
        return cls.model_validate_json(text)

    def __repr__(self) -> str:
        """One line: the type and its first scalar fields (:mod:`mcal._repr`)."""
        return compact(type(self).__name__, **scalar_fields(self))


class Interval(_Frozen):
    """A central credible interval of a posterior (its level, lower and upper bounds).

    Attributes
    ----------
    median : float
        The posterior median, in the quantity's unit.
    lo : float
        The interval's lower bound (the (1 − credible)/2 quantile).
    hi : float
        Its upper bound (the (1 + credible)/2 quantile).
    """

    median: float
    lo: float
    hi: float


class AngleSummary(_Frozen):
    """Posterior of one tilt angle [arcsec] at the credible level.

    Attributes
    ----------
    median : float
        Posterior median [arcsec].
    lo : float
        Lower bound of the central credible interval [arcsec].
    hi : float
        Its upper bound [arcsec].
    sd : float
        Posterior standard deviation [arcsec].
    sd_within_modes : float
        The same within the posterior's modes, pooled [arcsec]: an angle resolved at each of
        several discrete explanations has a small one.
    prior_sd : float
        The tilt prior's standard deviation [arcsec].
    p_beyond_spec : float or None
        P(|angle| > spec | data), conditional on the data under the whole model; None for an
        angle not sampled.
    identified : bool
        The modes resolve the angle within the levelling spec (its within-mode sd at most
        the spec).
    sampled : bool
        The angle is free in this convention (γ is not, in the level one).
    """

    median: float
    lo: float
    hi: float
    sd: float  # posterior standard deviation
    sd_within_modes: float  # the same within the posterior's modes (pooled)
    prior_sd: float
    p_beyond_spec: float | None  # P(|angle| > spec | data); None for an angle not sampled
    identified: bool  # the modes resolve the angle within the levelling spec
    sampled: bool = True


class CoefficientSummary(_Frozen):
    """One coefficient of a measured unit: measured value, limits, posterior and decision.

    Attributes
    ----------
    unit : str
        The coefficient's unit (the config's form).
    measured : float
        The measured value.
    lower : float or None
        Lower tolerance limit of the true coefficient (None: not checked).
    upper : float or None
        Upper tolerance limit.
    tolerance : str or None
        The tolerance in words.
    measured_passes : bool or None
        The measured value is accepted under the decision rule (None: not checked).
    decision : str or None
        The rule's statement (accept, reject, or a non-binary one).
    u : float or None
        Standard uncertainty of the measured value, from the campaign's simulation (the
        pilot).
    U : float or None
        Expanded uncertainty k·u.
    k : float or None
        The coverage factor.
    guard_band : float or None
        The guard band w.
    conformance_probability : float or None
        p_c = P(true value within the tolerance | measured value, u), JCGM 106 §7:
        conditional on the measured value alone, no tilt removed.
    p_changed : float or None
        P(the coefficient changed from the reference | data), under the spike-and-slab
        prior; None where the probabilities are withheld.
    p_within_tolerance : float or None
        P(the true coefficient, the tilt removed, within its tolerance | data).
    corrected : Interval or None
        The true coefficient with the tilt removed: posterior median and credible interval.
    standardised_residual : float or None
        The measured value under the fitted explanation (the fit check); None for raw data,
        whose residuals are per position.
    """

    unit: str
    measured: float
    lower: float | None  # tolerance limits of the true coefficient (None: not checked)
    upper: float | None
    tolerance: str | None
    measured_passes: bool | None  # accepted under the decision rule (None: not checked)
    decision: str | None = None  # the rule's statement (accept/reject, or non-binary)
    u: float | None = None  # standard uncertainty of the measured value (campaign simulation)
    U: float | None = None  # expanded uncertainty k·u
    k: float | None = None
    guard_band: float | None = None  # w
    conformance_probability: float | None = None  # p_c = P(true within T | y, u), JCGM 106 §7
    p_changed: float | None  # None where the probabilities are withheld (UnitVerdict.withheld)
    p_within_tolerance: float | None
    corrected: Interval | None  # the true coefficient with the tilt removed
    standardised_residual: float | None  # the measured value under the fitted model (fit
    # check); None for raw data, whose residuals are per position (FitCheck.worst)


class FitCheck(_Frozen):
    """Posterior predictive check of the measurement at the posterior mode: the measured
    values against their prediction under the most probable tilt and change pattern, the
    changed coefficients fitted (:func:`mcal.analysis.attribution.fit_check`).

    Attributes
    ----------
    chi2 : float
        χ² of the measured data under the fitted explanation (tilt at the posterior mode,
        the most probable change pattern, changed coefficients fitted).
    dof : int
        Its degrees of freedom (the observations less the changed coefficients and the
        identified angles).
    p_value : float
        P(χ² ≥ observed) under the explanation.
    misfit : bool
        p_value below ``threshold``: the data fit no explanation, and the verdict's
        probabilities are withheld.
    threshold : float
        The misfit's p-value threshold.
    worst : list of str
        The observations with |standardised residual| > 4.
    implausible : list of str
        Those with |standardised residual| > 20 under every explanation: a gross error in
        the data.
    largest : dict of str to float
        The 8 largest standardised residuals, largest first.
    """

    chi2: float
    dof: int
    p_value: float
    misfit: bool  # p_value below `threshold`: the data fit no explanation
    threshold: float = 0.001
    worst: list[str]  # |standardised residual| > 4
    implausible: list[str]  # |standardised residual| > 20 under every explanation
    largest: dict[str, float] = {}  # the 8 largest standardised residuals, largest first


class DataAloneCheck(_Frozen):
    """The best tilt-only and the best change-only explanations compared by their fit alone
    (no prior): χ² and degrees of freedom of each, the log likelihood ratio tilt/change, and
    whether the data alone cannot tell them apart.

    Attributes
    ----------
    chi2_tilt_only : float
        χ² of the best tilt-only explanation (every coefficient at its reference, the tilt
        free within the prior's bounds).
    dof_tilt_only : int
        Its degrees of freedom.
    tilt_only_arcsec : list of float
        α, β, γ of that explanation [arcsec].
    chi2_change_only : float
        χ² of the best change-only explanation (a level table, up to two coefficients free).
    dof_change_only : int
        Its degrees of freedom.
    change_only : list of str
        The coefficients it frees.
    log_likelihood_ratio : float
        log L(tilt only) − log L(change only): no prior in it.
    undecided : bool
        The data alone cannot tell the two apart: the verdict's cause is then prior-decided.
    """

    chi2_tilt_only: float
    dof_tilt_only: int
    tilt_only_arcsec: list[float]  # α, β, γ of the best tilt-only explanation
    chi2_change_only: float
    dof_change_only: int
    change_only: list[str]  # the coefficients the best change-only explanation frees
    log_likelihood_ratio: float  # tilt only against change only
    undecided: bool


class SensitivityCase(_Frozen):
    """The verdict and probabilities under one alternative prior (the sensitivity table).

    Attributes
    ----------
    label : str
        The alternative prior.
    p_change : float
        Its prior P(changed) per coefficient.
    prior_beyond_spec : float
        Its prior P(table beyond spec).
    verdict : str
        The verdict under it.
    p_tilt_beyond_spec : float or None
        P(table beyond spec | data) under it; None where no angle is identified.
    p_out_of_tolerance_any : float
        P(some coefficient out of tolerance, the tilt removed | data) under it.
    verdict_changed : bool
        The verdict differs from the stated prior's.
    """

    label: str
    p_change: float
    prior_beyond_spec: float
    verdict: str
    p_tilt_beyond_spec: float | None  # None where no angle is identified
    p_out_of_tolerance_any: float
    verdict_changed: bool


class Diagnostics(_Frozen):
    """Sampler diagnostics of one unit (steps, acceptance, autocorrelation, ESS, notes).

    Attributes
    ----------
    steps : int
        The chain's steps (0: no chain was needed, sampler 'importance').
    walkers : int
        The chain's walkers.
    acceptance_fraction : float or None
        Its mean acceptance fraction.
    sampler : {'emcee', 'importance'}
        'importance': adaptive importance sampling stood on its checks; 'emcee': a chain
        ran.
    converged : bool
        The sampler's convergence checks passed (chain longer than 50 autocorrelation times,
        or the importance ESS above its floor).
    autocorrelation_time : dict of str to float or None
        Per angle, in steps.
    effective_sample_size : dict of str to int or None
        Per angle, of the chain.
    importance_ess : float
        The importance weights' effective sample size.
    log_evidence : float
        log p(data) under the stated priors.
    log_evidence_se : float
        Its Monte Carlo standard error.
    p_tilt_beyond_spec_chain : float or None
        P(beyond spec | data) from the chain, re-weighted: a cross-check of the importance
        estimate.
    notes : list of str
        What the sampler reported (an unsettled estimate, a low acceptance).
    """

    steps: int  # 0: no chain was needed (sampler 'importance')
    walkers: int
    acceptance_fraction: float | None
    #: 'importance': adaptive importance sampling stood on its checks; 'emcee': a chain ran
    sampler: Literal["emcee", "importance"] = "emcee"
    converged: bool
    autocorrelation_time: dict[str, float] | None
    effective_sample_size: dict[str, int] | None
    importance_ess: float
    log_evidence: float
    log_evidence_se: float
    p_tilt_beyond_spec_chain: float | None  # the same probability from the chain: a cross-check
    notes: list[str] = []


class UnitVerdict(_Frozen):
    """Everything inferred about one unit (one entry of verdict.json).

    Attributes
    ----------
    schema_version : int
        verdict.json's schema version.
    serial : str
        The unit.
    data : str
        'coefficients' or 'raw per-position outputs'.
    verdict : str
        accept, suspect-turntable, reject-unit, turntable-and-unit or inconclusive.
    reasons : list of str
        Why inconclusive: codes of :data:`mcal.analysis.attribution.decision.REASONS`.
    qualifiers : list of str
        What a standing verdict does not claim (codes of
        :data:`~mcal.analysis.attribution.decision.QUALIFIERS`).
    measured_fails : bool
        A measured coefficient fails its tolerance under the rule.
    failed : list of str
        The coefficients that fail.
    withheld : str or None
        Why the posterior numbers are null: every explanation fails the fit check, and a
        probability from a rejected model would be more confident than the data.
    p_tilt_beyond_spec : float or None
        P(an identified tilt angle is outside the turntable's levelling spec | data):
        posterior, under the whole model and the stated priors; None where withheld or no
        angle is identified.
    p_tilt_beyond_spec_se : float or None
        Its Monte Carlo standard error.
    beyond_spec_angles : list of str
        The angles that probability is about (the identified ones).
    p_changed : dict of str to float or None
        Per coefficient, P(changed from the reference | data).
    p_within_tolerance : dict of str to float or None
        Per checked coefficient, P(the true coefficient with the tilt removed within its
        tolerance | data); 'all': the joint event.
    p_out_of_tolerance : dict of str to float or None
        The complements; 'any': some coefficient out.
    changed : list of str
        The coefficients with p_changed ≥ threshold.
    coefficients : dict of str to CoefficientSummary
        Per coefficient.
    tilt : dict of str to AngleSummary
        alpha_arcsec, beta_arcsec, gamma_arcsec.
    identifiable : dict of str to bool
        Per angle, whether the data identify it.
    cause_identifiable : bool
        The data alone decide between the table and the unit.
    cause_identifiable_reason : str or None
        Why not, where not.
    data_alone : DataAloneCheck or None
        The cause by the data alone (no prior).
    fit : FitCheck
        The posterior predictive check.
    prior_sensitivity : list of SensitivityCase
        The verdict and probabilities under the other reasonable priors.
    verdict_robust : bool or None
        The verdict is the same under every one of them.
    log_bayes_factor_beyond_within : float or None
        log Z(beyond spec) − log Z(within spec).
    log_bayes_factor_se : float or None
        Its standard error; None when not estimable (no draw on one side).
    log_likelihood_ratio_beyond_within : float or None
        The best beyond-spec explanation's log likelihood less the best within-spec one's,
        no tilt prior.
    diagnostics : Diagnostics
        The sampler's.
    prior_beyond_spec : float
        The stated prior P(table beyond spec).
    p_change : float
        The stated prior P(changed) (mean over the coefficients).
    threshold : float
        The decision threshold t.
    credible : float
        The credible intervals' level.
    turntable_spec_arcsec : float
        The turntable's levelling spec [arcsec].
    convention : str
        The tilt convention.
    shared_tilt : bool
        The tilt was fitted with other units'.
    units_sharing : int
        How many units shared it.
    pool : dict of str to str or None
        The pooling columns' values of the units whose tilt this unit shares; None when
        fitted alone by choice.
    pool_excluded : bool
        The pooled model did not fit this unit: it was attributed alone, outside its pool's
        tilt.
    measured : dict of str to float
        The measured coefficients (config form).
    recommendation : str or None
        What to do, in words.
    warnings : list of str
        Facts a reviewer must see next to the verdict.
    """

    schema_version: int = SCHEMA_VERSION
    serial: str
    data: str  # 'coefficients' or 'raw per-position outputs'
    verdict: str
    reasons: list[str]  # why inconclusive: codes of mcal.analysis.decision.REASONS
    qualifiers: list[str] = []  # what a standing verdict does not claim (decision.QUALIFIERS)
    measured_fails: bool
    failed: list[str]
    #: Why the posterior numbers below are null: every explanation fails the fit check, and
    #: a probability computed from a rejected model would be more confident than the data.
    withheld: str | None = None
    p_tilt_beyond_spec: float | None
    p_tilt_beyond_spec_se: float | None
    beyond_spec_angles: list[str]  # the angles P(beyond spec) is about (the identified ones)
    p_changed: dict[str, float] | None
    p_within_tolerance: dict[str, float] | None  # checked coefficients and 'all'
    p_out_of_tolerance: dict[str, float] | None  # checked coefficients and 'any'
    changed: list[str]  # coefficients with p_changed >= threshold
    coefficients: dict[str, CoefficientSummary]
    tilt: dict[str, AngleSummary]  # alpha_arcsec, beta_arcsec, gamma_arcsec
    identifiable: dict[str, bool]
    cause_identifiable: bool
    cause_identifiable_reason: str | None
    data_alone: DataAloneCheck | None = None  # the cause by the data alone (no prior)
    fit: FitCheck
    prior_sensitivity: list[SensitivityCase]
    verdict_robust: bool | None  # the verdict is the same under every prior variant
    log_bayes_factor_beyond_within: float | None  # log Z(beyond spec) − log Z(within spec)
    log_bayes_factor_se: float | None  # None when not estimable (no draw on one side)
    log_likelihood_ratio_beyond_within: float | None  # best beyond − best within, no tilt prior
    diagnostics: Diagnostics
    prior_beyond_spec: float
    p_change: float
    threshold: float
    credible: float
    turntable_spec_arcsec: float
    convention: str
    shared_tilt: bool = False
    units_sharing: int = 1
    #: The pooling columns' values of the units whose tilt this unit shares ({table: T-01,
    #: session: 2026-12-01}); None when the unit was fitted alone by choice (no pooling).
    pool: dict[str, str] | None = None
    #: The pooled model did not fit this unit's data: it was attributed alone, outside its
    #: pool's shared tilt (:mod:`.pooling`).
    pool_excluded: bool = False
    measured: dict[str, float]
    recommendation: str | None = None
    warnings: list[str] = []

    def __repr__(self) -> str:
        """One line: serial, verdict and the two probabilities behind it."""
        return compact(
            "UnitVerdict",
            self.serial,
            self.verdict,
            p_tilt_beyond_spec=self.p_tilt_beyond_spec,
            p_out_of_tolerance=(self.p_out_of_tolerance or {}).get("any"),
            changed=", ".join(self.changed) or "none",
        )


class DecisionRecord(_Frozen):
    """The decision rule as applied (verdict.json ``decision``).

    Attributes
    ----------
    rule : str
        The conformity decision rule (simple, guarded, …).
    coverage_factor : float
        Its k.
    description : str
        The rule in words (ILAC-G8).
    uncertainty : str
        Where u comes from (the campaign's simulation).
    """

    rule: str
    coverage_factor: float
    description: str
    uncertainty: str


class InferenceSettingsRecord(_Frozen):
    """The inference settings a verdict file was produced with.

    Attributes
    ----------
    turntable_spec_arcsec : float
        The turntable's levelling spec [arcsec].
    prior_beyond_spec : float
        The prior P(table beyond spec).
    beyond_spec_prior : str
        The beyond-spec tilt prior's shape.
    p_change : float
        The prior P(changed) per coefficient.
    threshold : float
        The decision threshold.
    credible : float
        The credible intervals' level.
    method : str
        The posterior's method (closed form or full).
    shared_tilt : bool
        One tilt for every unit.
    pool_by : list of str
        The pooling columns (empty: each unit alone).
    tilt_bounds_arcsec : dict of str to list of float
        The tilt prior's support per angle [arcsec].
    """

    turntable_spec_arcsec: float
    prior_beyond_spec: float
    beyond_spec_prior: str
    p_change: float
    threshold: float
    credible: float
    method: str
    shared_tilt: bool
    pool_by: list[str] = []  # the pooling columns (empty: each unit alone)
    tilt_bounds_arcsec: dict[str, list[float]]


class PoolRecord(_Frozen):
    """One pool of verdict.json: the units that shared one levelling of a turntable (the same
    values of the pooling columns) and the table's state given all of them.

    ``p_tilt_beyond_spec`` is P(some identified angle beyond the spec | every pooled unit's
    data), under the tilt's mixture prior and each unit's own spike-and-slab; ``table_state``
    is 'beyond spec' when it reaches the threshold, 'within spec' when it is at most 1 −
    threshold, 'undetermined' between and 'not observed' when the data identify no angle.

    Attributes
    ----------
    label : str
        The pool's name ('table T-01, session 2026-12-01').
    columns : dict of str to str
        Its pooling columns' values.
    units : list of str
        The units pooled, in the input's order.
    excluded : list of str
        Units the fit check rejected in the pool: refitted alone.
    p_tilt_beyond_spec : float or None
        P(some identified angle beyond the spec | every pooled unit's data).
    p_tilt_beyond_spec_se : float or None
        Its Monte Carlo standard error.
    beyond_spec_angles : list of str
        The angles it is about.
    tilt : dict of str to AngleSummary
        The shared tilt's posterior.
    table_state : str
        'beyond spec', 'within spec', 'undetermined' or 'not observed'.
    threshold : float
        The decision threshold.
    p_tilt_beyond_spec_under : dict of str to float or None
        The same probability under the other reasonable priors (label to probability).
    table_state_robust : bool or None
        The same state under every one of them.
    """

    label: str
    columns: dict[str, str]
    units: list[str]  # the units pooled, in the input's order
    excluded: list[str] = []  # fit check rejected: refitted alone, outside the pool's tilt
    p_tilt_beyond_spec: float | None
    p_tilt_beyond_spec_se: float | None
    beyond_spec_angles: list[str]
    tilt: dict[str, AngleSummary]
    table_state: str
    threshold: float
    #: P(beyond spec | every pooled unit) under the other reasonable priors of the
    #: sensitivity check (label -> probability): the pool's number depends on
    #: prior_beyond_spec and p_change as a unit's does.
    p_tilt_beyond_spec_under: dict[str, float | None] = {}
    table_state_robust: bool | None = None  # the same state under every one of those priors


class VerdictFile(_Frozen):
    """verdict.json.

    Attributes
    ----------
    schema_version : int
        The file's schema version.
    mcal_version : str
        The mcal that wrote it.
    name : str
        The campaign's name.
    description : str
        The campaign's description.
    config_sha256 : str
        The config's SHA-256.
    measured : str or None
        The measured-coefficients file.
    raw : str or None
        The raw-outputs file.
    form : str
        The coefficients' form.
    scheme : str
        The calibration scheme.
    convention : str
        The tilt convention.
    settings : InferenceSettingsRecord
        The inference settings.
    decision : DecisionRecord or None
        The conformity decision rule (ILAC-G8).
    decision_rule : str
        The attribution's rule in words.
    units : dict of str to UnitVerdict
        Per serial.
    pools : list of PoolRecord
        One per table and session pooled.
    run_info : dict
        When and how long (created_utc, elapsed_s).
    """

    schema_version: int = SCHEMA_VERSION
    mcal_version: str
    name: str
    description: str = ""
    config_sha256: str
    measured: str | None
    raw: str | None
    form: str
    scheme: str
    convention: str
    settings: InferenceSettingsRecord
    decision: DecisionRecord | None = None  # the conformity decision rule (ILAC-G8)
    decision_rule: str  # the attribution's rule in words
    units: dict[str, UnitVerdict]
    pools: list[PoolRecord] = []  # inference.pool_by: one per table and session pooled
    run_info: dict[str, float | str]


__all__ = [
    "SCHEMA_VERSION",
    "AngleSummary",
    "CoefficientSummary",
    "DataAloneCheck",
    "Diagnostics",
    "FitCheck",
    "InferenceSettingsRecord",
    "Interval",
    "PoolRecord",
    "SensitivityCase",
    "UnitVerdict",
    "VerdictFile",
]
