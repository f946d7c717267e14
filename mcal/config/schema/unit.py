"""The unit's sections of the config schema: the unit (nominal coefficients, lot spread,
form, output unit), the tilt, the output noise and the tolerances.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal, TypeAlias

from pydantic import (
    AfterValidator,
    Field,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ...physics.coefficients import GROUPS
from ...physics.model import CONVENTIONS
from ...specbase import (
    Finite,
    NonNegative,
    Positive,
    Serial,
    StrictModel,
)
from .base import (
    DistSpec,
    _check_names,
    _output_unit,
)

_Model = StrictModel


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
