"""The decision and inference sections of the config schema: the decision rule and its
guard band, and the attribution's priors, sampler and pooling.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import (
    BeforeValidator,
    Field,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ...specbase import (
    Count,
    NonNegative,
    Positive,
    Probability,
    StrictModel,
    integral,
)
from .base import (
    DistSpec,
    UniformSpec,
    _check_names,
)
from .run import (
    ReferenceSpec,
)

_Model = StrictModel
_integral = integral

DEFAULT_TILT_PRIOR_ARCSEC = 7200.0
DEFAULT_TURNTABLE_SPEC_ARCSEC = 10.0


class TiltPriorAnglesSpec(_Model):
    """A tilt prior given per angle."""

    alpha: DistSpec | None = None
    """Uniform prior bounds of α [tilt.unit]."""
    beta: DistSpec | None = None
    """Uniform prior bounds of β [tilt.unit]."""
    gamma: DistSpec | None = None
    """Uniform prior bounds of γ [tilt.unit]."""


class InferenceSpec(_Model):
    """Bayesian attribution settings (``mcal infer``)."""

    _renamed: ClassVar[dict[str, str]] = {
        "prior_odds_turntable": (
            "replaced by two prior probabilities, one per question: prior_beyond_spec (that "
            "the table is beyond its levelling spec, default 0.5) and p_change (that a "
            "coefficient changed, default 0.1); remove prior_odds_turntable"
        ),
    }

    reference: ReferenceSpec = ReferenceSpec()
    """The reference coefficients the unit is compared with (its last good calibration)."""
    reference_sigma: dict[str, Positive] | None = None
    """Spread of an unchanged coefficient about its reference, per group or name; default 1e-5 of
    full scale.
    """
    changed_sigma: dict[str, Positive] | None = None
    """Spread of a changed coefficient under ``change_prior: normal``, and the scale of the input
    plausibility checks, per group or name; default the tolerance half-width.
    """
    change_prior: Literal["log-uniform", "normal"] = "log-uniform"
    """Prior of a changed coefficient's change: 'log-uniform' in |change| between change_low and
    change_range (scale-free: a change of 10 tolerances is as plausible per decade as one of 1),
    or 'normal' with σ = changed_sigma.
    """
    change_low: dict[str, Positive] | None = None
    """Lower scale of the log-uniform change prior, per group or name; default a tenth of the
    tolerance half-width (ten reference_sigma where a coefficient has no tolerance).
    """
    change_range: dict[str, Positive] | None = None
    """Upper scale of the log-uniform change prior (the coefficient's physical range), per group
    or name; default a change as large as the whole 1 g response: |k1| for every coefficient in
    output form; 1 g, |k1| and 1 rad for k0, k1 and E in normalised form.
    """
    p_change: Probability = 0.1
    """Prior probability that a coefficient changed (a prior: the report shows the verdict at half
    and double the odds).
    """
    prior_beyond_spec: Probability = 0.5
    """Prior probability that the table is beyond its levelling spec (a prior: the report shows it
    at half and double the odds).
    """
    beyond_spec_prior: Literal["log-uniform", "uniform"] = "log-uniform"
    """Shape of the beyond-spec prior of |angle|: 'log-uniform' (scale-free) or 'uniform'."""
    tilt_prior: DistSpec | TiltPriorAnglesSpec = UniformSpec(
        dist="uniform", low=-DEFAULT_TILT_PRIOR_ARCSEC, high=DEFAULT_TILT_PRIOR_ARCSEC
    )
    """Uniform bounds of each angle's prior [tilt.unit], or per angle {alpha, beta, gamma}; must
    reach beyond the spec on both sides. Not given: ±7200 arcsec (2°) whatever tilt.unit is.
    """
    turntable_spec: Positive = DEFAULT_TURNTABLE_SPEC_ARCSEC
    """The table's levelling spec [tilt.unit]: |angle| within it is 'within spec'. Not given:
    10 arcsec whatever tilt.unit is.
    """
    threshold: Annotated[float, Field(allow_inf_nan=False, gt=0.5, lt=1.0)] = 0.95
    """Posterior probability a verdict needs, in (0.5, 1)."""
    credible: Probability = 0.9
    """Level of the credible intervals reported."""
    walkers: Annotated[int, BeforeValidator(_integral), Field(ge=8)] = 32
    """emcee walkers (even, ≥ 8)."""
    steps: Annotated[int, BeforeValidator(_integral), Field(ge=200)] = 600
    """Minimum chain length; the chain is checked every 50 steps (every tenth of its length
    once that is more) until converged ..."""
    max_steps: Annotated[int, BeforeValidator(_integral), Field(ge=200)] = 20000
    """... up to this cap."""
    shared_tilt: bool = False
    """All units of the file were measured on one table: one tilt posterior from all of them."""
    pool_by: Literal["auto", "none"] | list[Literal["table", "session"]] = "auto"
    """Pool the units that share a turntable's levelling: one tilt posterior per group of
    units with the same values of these columns of the measured or raw file (``[table,
    session]``: per table and session), each unit with its own change patterns. 'auto': by
    the columns among table and session that the file has (none: each unit alone); 'none':
    each unit alone whatever the file has.
    """
    spread_shape: Literal["normal", "uniform"] = "normal"
    """Shape of the spikes and slabs: 'normal' (closed form) or 'uniform' (full path)."""
    method: Literal["auto", "closed-form", "full"] = "auto"
    """'closed-form' integrates the coefficients out; 'full' samples them with the tilt; 'auto'
    picks by spread_shape.
    """
    importance_samples: Annotated[int, BeforeValidator(_integral), Field(ge=1000)] = 20000
    """Importance samples of the closed-form evidence and probabilities (≥ 1000)."""
    sampler: Literal["importance", "emcee"] = "importance"
    """How the closed-form tilt posterior is explored: 'importance' (adaptive importance
    sampling from the posterior's modes, a pilot and a refitted proposal, with emcee only where
    an ESS falls below 1000 or the two stages disagree) or 'emcee' (the chain first, its
    samples shaping the proposal). The full path always runs emcee.
    """
    workers: Literal["auto"] | Count = "auto"  # processes for the independent fits
    """Processes for the units' independent fits; 'auto' = the available CPUs. Never changes the
    numbers.
    """

    @field_validator("workers", mode="before")
    @classmethod
    def _workers(cls, v):
        v = _integral(v)
        if v != "auto" and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise PydanticCustomError("workers", "allowed: 'auto' or a whole number >= 1")
        return v

    @field_validator("pool_by", mode="before")
    @classmethod
    def _pool_by(cls, v):
        if not isinstance(v, str | list):
            raise PydanticCustomError(
                "pool_by", "allowed: 'auto', 'none' or a list of the columns table, session"
            )
        if isinstance(v, str) and v not in ("auto", "none"):
            v = [c.strip() for c in v.split(",")]  # "table,session", as on the command line
        if isinstance(v, list):
            if not v:
                raise PydanticCustomError(
                    "pool_by", "an empty list; allowed: 'auto', 'none' or columns of table, session"
                )
            if len(set(v)) != len(v):
                raise PydanticCustomError("pool_by", "a column named twice")
            if any(c not in ("table", "session") for c in v):
                raise PydanticCustomError(
                    "pool_by", "allowed: 'auto', 'none' or a list of the columns table, session"
                )
        return v

    @model_validator(mode="after")
    def _pooling(self):
        if self.shared_tilt and isinstance(self.pool_by, list):
            raise PydanticCustomError(
                "pool_by",
                "shared_tilt pools every unit of the file and pool_by pools by columns; choose one",
            )
        return self

    @field_validator("reference_sigma", "changed_sigma", "change_low", "change_range")
    @classmethod
    def _sigma_names(cls, v):
        return v if v is None else _check_names(v, "sigma entry")

    @field_validator("tilt_prior")
    @classmethod
    def _prior_kinds(cls, v):
        dists = [v] if not isinstance(v, TiltPriorAnglesSpec) else [v.alpha, v.beta, v.gamma]
        for d in dists:
            if d is not None and not isinstance(d, UniformSpec):
                raise PydanticCustomError(
                    "tilt_prior_kind",
                    "the tilt prior must be a uniform distribution {dist: uniform, low, high}: "
                    "its bounds are where the beyond-spec part of the prior ends",
                )
        return v

    @model_validator(mode="after")
    def _steps(self):
        if self.max_steps < self.steps:
            raise PydanticCustomError(
                "max_steps",
                "max_steps = {m} is below steps = {s}",
                {"m": self.max_steps, "s": self.steps},
            )
        if self.walkers % 2:
            raise PydanticCustomError("walkers_odd", "walkers must be even (emcee's ensemble)")
        return self


class GuardSpec(_Model):
    """The guard band w of a guarded or non-binary rule: exactly one of r (w = r·U), w (per
    group or coefficient, the coefficient's units) or consumer_risk (solved per coefficient).
    """

    r: NonNegative | None = None
    """Guard band as a multiple of the expanded uncertainty: w = r·U."""
    w: dict[str, NonNegative] | None = None
    """Guard band per group or coefficient [the coefficient's units]."""
    consumer_risk: Probability | None = None
    """Target global consumer's risk per coefficient; w solved for it (JCGM 106 §9.5.3)."""

    @field_validator("w")
    @classmethod
    def _w_names(cls, v):
        return v if v is None else _check_names(v, "guard band entry")

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("r", "w", "consumer_risk") if getattr(self, k) is not None]
        if len(given) != 1:
            raise PydanticCustomError(
                "guard_kind",
                "give exactly one of r (w = r·U), w (per group or coefficient) or "
                "consumer_risk (solved per coefficient)",
            )
        return self


class DecisionSpec(_Model):
    """The decision rule (ILAC-G8:09/2019 §4.2) and the measurement uncertainty it uses."""

    rule: Literal["simple", "guarded", "non-binary"] = "simple"
    """ILAC-G8 decision rule: 'simple' (accept inside the tolerance), 'guarded' (inside the
    acceptance limits T ∓ w) or 'non-binary' (pass / conditional pass / conditional fail /
    fail).
    """
    guard: GuardSpec | None = None  # default for guarded and non-binary: {r: 1}
    """The guard band of a guarded or non-binary rule; default {r: 1}."""
    coverage_factor: Positive = 2.0
    """k of the expanded uncertainty U = k·u."""
    uncertainty_samples: Annotated[int, BeforeValidator(_integral), Field(ge=1000)] = 20000
    """Size of the pilot simulation giving each coefficient's standard uncertainty u (≥ 1000)."""
    min_tur: Positive = 4.0
    """The smallest test uncertainty ratio (TUR = tolerance half-width / U) at which simple
    acceptance is stated without a word on capability: below it, mcal calibrate says that
    simple acceptance shares the risk at this capability (JCGM 106 §8; ILAC-G8 §4.2.1).
    """

    @model_validator(mode="after")
    def _guard_needs_rule(self):
        if self.rule == "simple" and self.guard is not None:
            raise PydanticCustomError(
                "guard_simple",
                "a guard band needs rule: guarded or non-binary (simple acceptance has w = 0)",
            )
        return self
