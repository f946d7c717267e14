"""The campaign config schema (pydantic 2): types, ranges, unknown keys.

Every model forbids unknown keys and is strict about types (a number where a number is
expected, no silent conversion of strings or booleans). Floats must be finite. Meaning checks
that need more than one field (a scheme that spans the axes, a relative tolerance on a zero
nominal, the memory a sample count needs) are made in :mod:`.campaign`.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, TypeAlias, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ..engine.distributions import DISTRIBUTIONS, Fixed, Normal, TruncNormal, Uniform
from ..physics.coefficients import COEFFICIENTS, GROUPS, STANDARD_GRAVITY
from ..physics.ieee1293 import term_names
from ..physics.model import CONVENTIONS
from ..specbase import (  # noqa: F401 - re-exported for the config modules
    Count,
    Finite,
    Line,
    NonNegative,
    Positive,
    Probability,
    Serial,
    StrictModel,
    Text,
    integral,
)

_Model = StrictModel
_integral = integral
#: One batch of samples: auto (JCGM 101 §7.9: M = max(100/(1 − p), 10⁴) = 10⁴ at p = 95 %,
#: rounded up to one engine block so that the batches are the run's own blocks).
ADAPTIVE_BATCH = 16384

# --- distributions: one registry entry each (mcal.engine.distributions) --------------------

FixedSpec = Fixed.Spec
NormalSpec = Normal.Spec
UniformSpec = Uniform.Spec
TruncNormalSpec = TruncNormal.Spec
DIST_SPECS = {name: cls.Spec for name, cls in DISTRIBUTIONS.items()}


def _dist_tag(v: Any) -> str | None:
    if isinstance(v, BaseModel):  # serialising a validated spec
        return getattr(v, "dist", None)
    if isinstance(v, int | float):
        return "number"
    if isinstance(v, dict):
        return v.get("dist") if isinstance(v.get("dist"), str) else None
    return None


if TYPE_CHECKING:  # the registry's union is built at run time; statically a number or a spec
    DistSpec: TypeAlias = float | BaseModel
else:
    DistSpec = Annotated[
        Union[  # noqa: UP007 - built from the registry
            (Annotated[Finite, Tag("number")],)
            + tuple(Annotated[spec, Tag(name)] for name, spec in DIST_SPECS.items())
        ],
        Discriminator(_dist_tag),
    ]
#: The loc entries pydantic adds for the branches of DistSpec (stripped from error paths).
UNION_TAGS = frozenset({"number", *DIST_SPECS})


# --- sections ------------------------------------------------------------------------------


class MisalignmentSpec(_Model):
    """Installation (misalignment) errors E_ij of the unit [rad or dimensionless]."""

    xy: Finite = 0.0
    """E_xy: accelerometer x's response to a specific force along y (output/g in the output form,
    rad in the normalised form).
    """
    xz: Finite = 0.0
    """E_xz: accelerometer x's response to a specific force along z (output/g in the output form,
    rad in the normalised form).
    """
    yx: Finite = 0.0
    """E_yx: accelerometer y's response to a specific force along x (output/g in the output form,
    rad in the normalised form).
    """
    yz: Finite = 0.0
    """E_yz: accelerometer y's response to a specific force along z (output/g in the output form,
    rad in the normalised form).
    """
    zx: Finite = 0.0
    """E_zx: accelerometer z's response to a specific force along x (output/g in the output form,
    rad in the normalised form).
    """
    zy: Finite = 0.0
    """E_zy: accelerometer z's response to a specific force along y (output/g in the output form,
    rad in the normalised form).
    """

    def values(self) -> list[float]:
        """E_xy … E_zy in :data:`COEFFICIENTS` order."""
        return [getattr(self, name[2:]) for name in GROUPS["E"]]


Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
_NAMES = (*GROUPS, *COEFFICIENTS)


def _check_names(value: dict, what: str) -> dict:
    for key in value:
        if key not in _NAMES:
            raise PydanticCustomError(
                "unknown_name",
                "unknown {what} '{key}'; use a group (k0, k1, E) or a coefficient name "
                "(k0_x ... E_zy)",
                {"what": what, "key": key},
            )
    return value


_OUTPUT_UNIT = re.compile(r"^[A-Za-z0-9 /·.^_µΩ%-]{1,24}$")


def _output_unit(v: str) -> str:
    if not _OUTPUT_UNIT.match(v) or not v.strip():
        raise PydanticCustomError(
            "output_unit",
            "not a unit: letters, digits, spaces and / · . ^ - _ µ Ω %, at most 24 characters "
            "(e.g. 'pulse/s', 'mA')",
        )
    return v.strip()


class UnitSpec(_Model):
    """The unit under calibration: nominal coefficients, their form and their spread."""

    serial: Serial | None = None
    """The unit's serial number, printed on the reports (one line, at most 64 characters)."""
    output_unit: Annotated[str, AfterValidator(_output_unit)] = "output"
    """The unit of the accelerometers' output, as the certificate prints it ("pulse/s",
    "mA", "V"): letters, digits, spaces and / · . ^ - _ µ Ω %, at most 24 characters; k1 is
    then in output_unit per g. Default "output" (unnamed)."""
    form: Literal["output", "normalised"] = "output"
    """The form of the coefficients: 'output' (output units, E in output/g) or 'normalised' (K0 =
    k0/k1 in g, E/k1 in rad).
    """
    k0: Vector3 = [0.0, 0.0, 0.0]
    """Bias of the x, y, z accelerometers [output units, or g when normalised]."""
    k1: Vector3 = [1.0, 1.0, 1.0]
    """Scale factor of the x, y, z accelerometers [output units per g]; never 0."""
    E: MisalignmentSpec = MisalignmentSpec()
    """Installation (misalignment) errors; missing entries are 0."""
    spread: dict[str, DistSpec] = {}
    """Optional lot spread of the true coefficients (true − nominal): a distribution per group (k0,
    k1, E) or per coefficient name (a name overrides its group).
    """

    @field_validator("k1")
    @classmethod
    def _k1_nonzero(cls, v):
        if any(x == 0 for x in v):
            raise PydanticCustomError("k1_zero", "a scale factor of 0 is not an accelerometer")
        return v

    @field_validator("spread")
    @classmethod
    def _spread_names(cls, v):
        return _check_names(v, "spread entry")


if TYPE_CHECKING:
    ConventionName: TypeAlias = str
else:
    ConventionName = Literal[tuple(CONVENTIONS)]  # the registry's names


#: The largest tilt value or distribution parameter the config accepts [°]: any angle is
#: within ±180°; a value beyond it is a typo or a unit mistake, not a turntable.
MAX_TILT_DEG = 180
#: One degree in each tilt unit.
DEG_IN = {"arcsec": 3600.0, "deg": 1.0, "rad": 3.141592653589793 / 180.0}


class TiltSpec(_Model):
    """Turntable tilt: convention, unit and a distribution (or value) per angle."""

    convention: ConventionName = "body"
    """Tilt convention (a registry entry of mcal.physics.model): 'body' rotates the unit's frame,
    'level' the turntable's base about East, North, Up.
    """
    unit: Literal["arcsec", "deg", "rad"] = "arcsec"
    """Unit of every tilt value of the config: 'arcsec', 'deg' or 'rad'."""
    equal: DistSpec | None = None
    """α = β = γ drawn once (the paper's case); excludes alpha, beta, gamma."""
    alpha: DistSpec | None = None
    """Tilt about x (body) or East (level): a number or a distribution; missing = 0."""
    beta: DistSpec | None = None
    """Tilt about y (body) or North (level): a number or a distribution; missing = 0."""
    gamma: DistSpec | None = None
    """Tilt about z (body) or Up (level): a number or a distribution; missing = 0."""

    @field_validator("equal", "alpha", "beta", "gamma")
    @classmethod
    def _an_angle(cls, v, info):
        if v is None:
            return v
        unit = info.data.get("unit", "arcsec")
        bound = MAX_TILT_DEG * DEG_IN[unit]
        values = (
            [v]
            if isinstance(v, int | float)
            else [x for x in v.model_dump().values() if isinstance(x, int | float)]
        )
        if any(abs(x) > bound for x in values):
            raise PydanticCustomError(
                "no_such_tilt",
                "a tilt beyond ±{deg}° ({bound} {unit}) is not an angle a turntable has; "
                "give the tilt in tilt.unit ({unit})",
                {"deg": MAX_TILT_DEG, "bound": f"{bound:g}", "unit": unit},
            )
        return v

    @model_validator(mode="after")
    def _equal_or_angles(self):
        if self.equal is not None and any(
            a is not None for a in (self.alpha, self.beta, self.gamma)
        ):
            raise PydanticCustomError(
                "equal_and_angles",
                "give either equal (α = β = γ) or alpha/beta/gamma, not both",
            )
        return self


class NoiseSpec(_Model):
    """Output noise per position [output units]: white noise, quantization and bias drift."""

    white: NonNegative = 0.0
    """Standard deviation of each position's accumulated output [output units]."""
    quantization: NonNegative = 0.0
    """Output resolution [output units]; 0 = off (on, the engine takes the full path)."""
    bias_drift: NonNegative = 0.0
    """Standard deviation of the random bias step between consecutive positions [output units]."""


class ToleranceSpec(_Model):
    """A tolerance: ``abs`` (± about nominal) or ``rel`` (fraction of nominal)."""

    abs: Positive | None = None
    """Absolute tolerance: |est − nominal| ≤ abs (for E: |est| ≤ abs) [the coefficient's units]."""
    rel: Positive | None = None
    """Relative tolerance: |est − nominal| ≤ rel · |nominal|."""

    @model_validator(mode="after")
    def _one(self):
        if (self.abs is None) == (self.rel is None):
            raise PydanticCustomError(
                "tolerance_kind", "give exactly one of abs (absolute) or rel (relative to nominal)"
            )
        return self


class MonteCarloSpec(_Model):
    """Monte Carlo settings: number of calibrations, chunk size and engine path."""

    samples: int | Literal["auto"] = 10000
    """Number of simulated calibrations per run (per sweep value), or 'auto': JCGM 101 §7.9
    adaptive batches until every reported coefficient's estimate, u and 95 % interval
    endpoints are stable to n_dig significant digits (at most max_samples).
    """
    max_samples: Count = 10_000_000
    """The cap of samples: auto (reached: said in the summary and on the console)."""
    n_dig: Annotated[int, BeforeValidator(_integral), Field(ge=1, le=4)] = 2
    """Significant digits of u that the GUM validation and samples: auto are held to (1-4)."""
    budget: bool = True
    """Compute the uncertainty budget (one run per source with common random numbers)."""
    budget_samples: Count = 100_000
    """Samples of each budget run (at most samples)."""
    chunk: Count = 16384  # samples per vectorised step; whole blocks of 16384, at least one
    """Samples per vectorised step, rounded to whole blocks of 16384 (at least one); sets the
    memory only, never the numbers.
    """
    path: Literal["auto", "fast", "full"] = "auto"
    """Engine path: 'fast' draws the least-squares noise directly (Gaussian noise), 'full'
    simulates 12 outputs per accelerometer; 'auto' takes fast unless quantization is on.
    """

    @field_validator("samples", mode="before")
    @classmethod
    def _samples(cls, v):
        if v == "auto":
            return v
        v = _integral(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise PydanticCustomError(
                "samples_type", "allowed: an integer >= 1 or 'auto' (JCGM 101 adaptive)"
            )
        if v < 1:
            raise PydanticCustomError("samples_min", "must be >= 1 (or 'auto')")
        return v

    @model_validator(mode="after")
    def _auto_cap(self):
        if self.samples == "auto" and self.max_samples < ADAPTIVE_BATCH:
            raise PydanticCustomError(
                "max_samples_batch",
                "samples: auto needs max_samples of at least one batch ({b} samples); got {m}",
                {"b": ADAPTIVE_BATCH, "m": self.max_samples},
            )
        return self


class SweepAngleSpec(_Model):
    """A sweep over one tilt angle (or all three with ``equal``)."""

    angle: Literal["equal", "alpha", "beta", "gamma"] = "equal"
    """The swept angle: 'equal' (α = β = γ), 'alpha', 'beta' or 'gamma'."""
    values: Annotated[list[Finite], Field(min_length=1)]
    """The swept values [tilt.unit]; one run each."""


class SweepSpec(_Model):
    """A sweep: a list of tilt values (all angles equal) or an angle with values."""

    tilt: Annotated[list[Finite], Field(min_length=1)] | SweepAngleSpec
    """A list of values (α = β = γ, replacing tilt.equal) or {angle, values}."""

    @property
    def angle(self) -> str:
        """The swept angle ('equal', 'alpha', 'beta' or 'gamma')."""
        return "equal" if isinstance(self.tilt, list) else self.tilt.angle

    @property
    def values(self) -> list[float]:
        """The swept values (in ``tilt.unit``)."""
        return list(self.tilt) if isinstance(self.tilt, list) else list(self.tilt.values)


class OutputSpec(_Model):
    """Where each command writes, and whether samples.parquet is kept. Each command owns its
    folder (its manifest.json names the command): one command never removes another's
    results.
    """

    dir: str | None = None
    """``mcal run``'s folder; default reports/<name>. The other folders default to it with a
    suffix.
    """
    calibration_dir: str | None = None
    """``mcal calibrate``'s folder; default <dir>-calibration."""
    attribution_dir: str | None = None
    """``mcal infer``'s folder; default <dir>-attribution."""
    design_dir: str | None = None
    """``mcal design``'s folder; default <dir>-design."""
    samples: bool = True
    """Keep the per-sample table samples.parquet; false keeps memory flat for large runs."""


class ReferenceSpec(_Model):
    """The reference coefficients attribution compares a unit with (default: nominal)."""

    k0: Vector3 | None = None
    """Reference biases (the unit's last good calibration); default the nominal."""
    k1: Vector3 | None = None
    """Reference scale factors; default the nominal."""
    E: MisalignmentSpec | None = None
    """Reference installation errors; default the nominal."""


#: The attribution's tilt defaults, angles rather than numbers: they do not follow tilt.unit
#: (a value the config gives does).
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
    """Minimum chain length; the chain is checked every 50 steps until converged ..."""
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


class OrthogonalitySpec(_Model):
    """Non-orthogonality of the table's axes [arcsec], fixed or drawn per calibration."""

    inner_middle: DistSpec = 0.0
    """Of the inner axis to the middle one (turns it about the middle frame's z)."""
    middle_outer: DistSpec = 0.0
    """Of the middle axis to the outer one (turns it about the outer frame's y)."""


class TurntableSpec(_Model):
    """Turntable errors beyond the base tilt [arcsec] (the gimbal model of docs/model.md)."""

    position_error: DistSpec = 0.0
    """Angle-setting error of each table axis at each position, drawn independently."""
    orthogonality: OrthogonalitySpec = OrthogonalitySpec()
    """Axis non-orthogonality."""
    wobble: DistSpec = 0.0
    """Wobble of the outer axis at each position, about the two horizontal level axes."""
    certificate: Line | None = None
    """The turntable's own calibration certificate (its id and issuer): the reference the
    setting errors, orthogonality and wobble above come from, named in the certificate's
    budget lines and traceability statement."""


class GravitySpec(_Model):
    """The local gravity the calibration assumes, and its standard uncertainty."""

    value: Annotated[float, Field(allow_inf_nan=False, ge=9.76, le=9.84)] = STANDARD_GRAVITY
    """Stated g [m/s²]: the standard gravity 9.80665 (the default), or the local value, which
    on the Earth's surface lies between 9.76 and 9.84."""
    u: NonNegative = 0.0
    """Its standard uncertainty [m/s²]; the true g is drawn N(value, u²)."""
    source: Line | None = None
    """Where the local value comes from (a gravity survey, an absolute gravimeter's
    certificate), printed on the certificate beside it."""


class ModelSpec(_Model):
    """The instrument model beyond the seed paper's linear one: the IEEE Std 1293 terms
    (:mod:`mcal.physics.ieee1293`) the unit has. ``mcal run``, the budget and the design
    simulate them and fit the linear model, so a term's cost is the bias it leaves
    ("unmodelled K2" in the budget); ``mcal schemes --terms`` tells which scheme identifies
    them. ``mcal calibrate`` fits them with the coefficients (their value, u and U in
    calibration.json's ``terms``) and refuses a term the scheme does not identify; ``mcal
    infer`` does not model them yet and refuses a config that has them.
    """

    terms: list[Literal["K2", "K3", "Koq", "cross_coupling"]] = []
    """The terms: K2, K3, Koq (per accelerometer) and cross_coupling (Kc_xy, Kc_xz, … per
    accelerometer and cross axis)."""
    values: dict[str, Finite] = {}
    """The unit's value of each term coefficient in IEEE 1293's units (K2_x [g/g²],
    K3_y [g/g³], Koq_z [g/g²], Kc_xy [g/g²], …); 0 where not given."""

    @model_validator(mode="after")
    def _values_of_selected_terms(self):
        allowed = term_names(self.terms)
        for name in self.values:
            if name not in allowed:
                hint = (
                    f"the selected terms' coefficients are {', '.join(allowed)}"
                    if allowed
                    else "select its term in model.terms first"
                )
                raise PydanticCustomError(
                    "term_value", f"values.{name}: not a coefficient of the selected terms; {hint}"
                )
        return self


class ComputeSpec(_Model):
    """Where the work runs: this machine's processes or a Dask cluster (mcal[dask])."""

    backend: Literal["local", "dask"] = "local"
    """'local' (worker processes) or 'dask' (a dask.distributed cluster)."""
    address: str | None = None
    """tcp://host:8786 of a running Dask scheduler; null with dask: a LocalCluster mcal starts
    and closes. The CLI's --scheduler sets it (and the dask backend).
    """
    workers: Literal["auto"] | Count = "auto"
    """Processes for the engine's blocks and the fleets' units ('auto': the available CPUs;
    with a LocalCluster its workers). The numbers are bit-identical for any number and either
    backend (each block and unit has its own random stream).
    """
    dashboard: bool = False
    """Serve the Dask dashboard of the LocalCluster mcal starts (on 127.0.0.1:8787 only; its
    link is printed). Every socket of that cluster listens on 127.0.0.1.
    """
    kernel: Literal["auto", "numpy", "numba"] = "auto"
    """The engine's post-estimate work (errors, statistics, conformity counts): 'numpy', or
    'numba', one compiled pass (``pip install 'mcal[fast]'``; 15-23 % less engine time on the
    fast path in ``mcal bench`` and ``scripts/engine_profile.py --kernels``); 'auto': numba
    when installed and the run is long enough to repay loading it (mcal.engine.kernel), or the
    environment's ``MCAL_KERNEL``. The numbers are the same to the bit either way.
    """


class CalibrationSpec(_Model):
    """How ``mcal calibrate`` fits the station's outputs and budgets their uncertainty."""

    noise: Literal["residuals", "per-position", "model"] = "residuals"
    """The output-noise term of the budget: 'residuals' (Type A, the least-squares residual
    standard deviation of each accelerometer, P − 4 degrees of freedom), 'per-position' (Type
    A, the standard error of each position's mean from the n/std columns or the time series)
    or 'model' (Type B, the noise section). One of them is combined; the others are listed
    beside it, as they estimate the same effect.
    """
    tilt: Literal["auto", "joint", "budget"] = "auto"
    """The turntable tilt: 'joint' estimates the base tilt with the coefficients from the raw
    outputs (level convention, a scheme that identifies it), 'budget' counts it as a Type B
    term from the tilt section's distributions, 'auto' is joint where the scheme identifies
    the tilt and budget elsewhere.
    """
    levelling_samples: Annotated[int, BeforeValidator(_integral), Field(ge=1000)] = 20000
    """Tilt draws for the levelling Type B term (its Monte Carlo standard error is stated)."""
    drift: Literal["off", "estimate", "correct"] = "off"
    """A linear bias drift over the test, per accelerometer, in the scheme's order of positions
    (equal intervals: the position's index stands in for its time): 'estimate' fits it beside
    the reported fit and says in the checks how large it is, how significant, and how far
    correcting it would move each coefficient; 'correct' fits it with the coefficients, which
    are then corrected for it, and reports it as ``drift_x`` … [g per position] with its U.
    A position repeated at the end (the first one, say) is what separates a drift from the
    coefficients best.
    """
    reference_temperature: Annotated[float, Field(allow_inf_nan=False)] | None = None
    """The reference temperature [°C] of a calibration at several temperatures (the raw
    file's temperature column, the scheme repeated at each): the temperature models give the
    bias and scale factor there; None: the mean of the runs' temperatures."""
    outlier_limit: Positive = 4.0
    """A position whose externally studentised residual exceeds this is named."""
    attribution: bool = True
    """Attribute every unit that fails its tolerances (turntable or unit) in the same run —
    except a unit whose residual checks found a data problem (outlier, mis-set position).
    """


class ChecksSpec(_Model):
    """When ``mcal calibrate`` calls a measurement not valid: no certificate, no conformity
    statement, an ``invalid_<unit>.pdf`` naming the failed checks instead.
    """

    temperature_span: Positive | None = None
    """The largest spread of the positions' temperatures within one run [°C] (the raw file's
    temperature column): a run beyond it gets a warning naming the positions furthest from its
    median; None: not checked (the span is still stated)."""
    p_invalid: Probability = 1e-6
    """A unit whose residual level is beyond the noise model at a p-value below this (χ² of
    the residual standard deviation against the noise model, any accelerometer) is not valid;
    so is a unit with exchanged or mis-set positions or implausible values (an estimate that
    is not finite, a scale factor off its nominal by more than a factor of 2, a tilt at the
    fit's bound), whatever this is.
    """


class HistorySpec(_Model):
    """The calibration history (``mcal history``, :mod:`mcal.io.history`): where ``mcal
    calibrate`` and ``mcal infer`` append their results.
    """

    url: Line | None = None
    """An SQLAlchemy URL: ``sqlite:///reports/history.db`` (an embedded file, relative to the
    working folder) or a lab's server (``postgresql://…``); None: nothing is appended (a
    database written outside the output folder is the lab's choice, made once here)."""


class LabSpec(_Model):
    """The laboratory and the job, for the calibration certificate (ISO/IEC 17025:2017
    §7.8.2.1). Anything not given is printed as "not stated". Also settable with
    ``mcal calibrate --lab key=value``.
    """

    name: Line | None = None
    """The laboratory's name."""
    address: Line | None = None
    """The laboratory's address."""
    location: Line | None = None
    """Where the calibration was performed, if not at the laboratory's address."""
    country: Line | None = None
    """The laboratory's country, ISO 3166-1 alpha-2 ("DE"), for the Digital Calibration
    Certificate's coreData (written "ZZ", unknown, when not stated)."""

    @field_validator("country")
    @classmethod
    def _country_code(cls, v):
        if v is not None and not re.fullmatch(r"[A-Z]{2}", v):
            raise PydanticCustomError(
                "country_code",
                "a country is its ISO 3166-1 alpha-2 code, two capital letters (DE, FR, US)",
            )
        return v

    customer: Line | None = None
    """The customer's name and contact."""
    customer_address: Line | None = None
    """The customer's contact details (address, e-mail), printed under the customer."""
    cmc: dict[str, Positive] = {}
    """The laboratory's calibration and measurement capability, an expanded uncertainty per
    group (k0, k1, E) or coefficient name in the coefficients' units: the U a certificate
    reports is never below it (ILAC-P14:09/2020 §5.2)."""

    @field_validator("cmc")
    @classmethod
    def _cmc_names(cls, v):
        return _check_names(v, "cmc entry")

    item: Line | None = None
    """Description of the item calibrated (type, manufacturer)."""
    condition: Line | None = None
    """The item's condition on receipt."""
    received: Line | None = None
    """Date of receipt of the item."""
    measured: Line | None = None
    """Date(s) of the calibration."""
    method: Line | None = None
    """The method's reference (the laboratory's procedure); the scheme and model are added."""
    deviations: Line | None = None
    """Deviations from, additions to or exclusions from the method."""
    environment: Line | None = None
    """Environmental conditions during the calibration (temperature, humidity)."""
    sampling: Line | None = None
    """The sampling plan and method, and the date of sampling, where the item was sampled
    (ISO/IEC 17025:2017 §7.8.2.1 h, k); "not applicable" for a unit calibrated as received."""
    external_providers: Line | None = None
    """Results from external providers, identified (§7.8.2.1 p); "none" when there are none."""
    adjustment: Line | None = None
    """Results before and after any adjustment or repair (§7.8.4.1 d); "none" when the unit
    was not adjusted."""
    turntable: Line | None = None
    """Identification of the turntable."""
    levelling_spec: Positive | None = None
    """The turntable's levelling spec [arcsec]; default inference.turntable_spec."""
    station: Line | None = None
    """Identification of the test station (data acquisition)."""
    traceability: Line | None = None
    """Metrological traceability of the results (local gravity, angle standards)."""
    authorised_by: Line | None = None
    """Name and function of the person authorising the certificate."""
    certificate_prefix: Line = "CAL"
    """Prefix of the unique certificate id (prefix-date-serial)."""


_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")


class CampaignSpec(_Model):
    """The whole config file."""

    name: str
    """The campaign's name: letters, digits, - and _ (names the output folder)."""
    description: Text = ""
    """Free text, any language, printed on the report (newlines allowed, no other control
    characters).
    """
    seed: Annotated[int, Field(ge=0)] = 0
    """Seed of every random stream (integer ≥ 0): same seed, same numbers, whatever the chunk size
    or workers.
    """
    unit: UnitSpec = UnitSpec()
    """The unit under calibration."""
    scheme: str | Annotated[list[str], Field(min_length=1)] = "xu2019"
    """A named position scheme (``mcal schemes``) or a list of position codes ([UNW, DNE, ...])."""
    tilt: TiltSpec = TiltSpec()
    """The turntable's tilt."""
    noise: NoiseSpec = NoiseSpec()
    """Output noise."""
    tolerances: dict[str, ToleranceSpec | Line] = {}
    """Tolerance per group (k0, k1, E) or coefficient name; a coefficient without one is not
    checked. ``source``: the specification the tolerances come from (a data sheet, a
    customer's procedure), printed on the certificate.
    """
    monte_carlo: MonteCarloSpec = MonteCarloSpec()
    """Monte Carlo settings."""
    sweep: SweepSpec | None = None
    """Optional: one run per tilt value."""
    output: OutputSpec = OutputSpec()
    """What a run writes and where."""
    decision: DecisionSpec = DecisionSpec()
    """The decision rule and the measurement uncertainty it uses."""
    inference: InferenceSpec = InferenceSpec()
    """Bayesian attribution settings (mcal infer)."""
    turntable: TurntableSpec = TurntableSpec()
    """Turntable errors beyond the base tilt (position setting, orthogonality, wobble)."""
    model: ModelSpec = ModelSpec()
    """The IEEE 1293 terms of the instrument model beyond the linear one."""
    gravity: GravitySpec = GravitySpec()
    """Local gravity and its uncertainty."""
    compute: ComputeSpec = ComputeSpec()
    """Where the work runs (worker processes)."""
    calibration: CalibrationSpec = CalibrationSpec()
    """Calibration from the station's raw outputs (mcal calibrate)."""
    checks: ChecksSpec = ChecksSpec()
    """When a calibration's data are not valid, and a run's temperature span (mcal
    calibrate)."""
    history: HistorySpec = HistorySpec()
    """The calibration history mcal calibrate and mcal infer append to."""
    lab: LabSpec = LabSpec()
    """The laboratory and the job, for the calibration certificate."""

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        if not _NAME_RE.match(v):
            raise PydanticCustomError(
                "bad_name", "use only letters, digits, - and _ (it names files and folders)"
            )
        return v

    @model_validator(mode="after")
    def _sweep_angles(self):
        if self.sweep is not None:
            unit = self.tilt.unit
            bound = MAX_TILT_DEG * DEG_IN[unit]
            bad = [x for x in self.sweep.values if abs(x) > bound]
            if bad:
                raise PydanticCustomError(
                    "no_such_tilt",
                    "sweep.tilt: {value} {unit} is beyond ±{deg}° ({bound} {unit}), not an angle "
                    "a turntable has; give the values in tilt.unit ({unit})",
                    {
                        "value": f"{bad[0]:g}",
                        "unit": unit,
                        "deg": MAX_TILT_DEG,
                        "bound": f"{bound:g}",
                    },
                )
        return self

    @field_validator("tolerances")
    @classmethod
    def _tolerance_names(cls, v):
        for key, value in v.items():
            if key == "source":
                if not isinstance(value, str):
                    raise PydanticCustomError(
                        "tolerance_source", "source: the specification's name, one line of text"
                    )
            elif isinstance(value, str):
                raise PydanticCustomError(
                    "tolerance_kind",
                    "{key}: expected a tolerance {{abs: ...}} or {{rel: ...}}, not text",
                    {"key": key},
                )
        return _check_names({k: x for k, x in v.items() if k != "source"}, "tolerance") | (
            {"source": v["source"]} if "source" in v else {}
        )
