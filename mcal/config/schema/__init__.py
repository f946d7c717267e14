"""The campaign config schema (pydantic 2): types, ranges, unknown keys.

Every model forbids unknown keys and is strict about types (a number where a number is
expected, no silent conversion of strings or booleans). Floats must be finite. Meaning checks
that need more than one field (a scheme that spans the axes, a relative tolerance on a zero
nominal, the memory a sample count needs) are made in :mod:`.campaign`.
"""

from __future__ import annotations

import re
from typing import Annotated

from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from ...specbase import Line, StrictModel, Text
from .base import (
    DIST_SPECS,
    UNION_TAGS,
    DistSpec,
    FixedSpec,
    NormalSpec,
    TruncNormalSpec,
    UniformSpec,
    _check_names,
)
from .inference import (
    DEFAULT_TILT_PRIOR_ARCSEC,
    DEFAULT_TURNTABLE_SPEC_ARCSEC,
    DecisionSpec,
    GuardSpec,
    InferenceSpec,
    TiltPriorAnglesSpec,
)
from .run import (
    ADAPTIVE_BATCH,
    MonteCarloSpec,
    OutputSpec,
    ReferenceSpec,
    SweepAngleSpec,
    SweepSpec,
)
from .station import (
    CalibrationSpec,
    ChecksSpec,
    ComputeSpec,
    GravitySpec,
    HistorySpec,
    LabSpec,
    ModelSpec,
    OrthogonalitySpec,
    TurntableSpec,
)
from .unit import (
    DEG_IN,
    MAX_TILT_DEG,
    ConventionName,
    MisalignmentSpec,
    NoiseSpec,
    TiltSpec,
    ToleranceSpec,
    UnitSpec,
    Vector3,
)

_Model = StrictModel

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


__all__ = [
    "ADAPTIVE_BATCH",
    "CalibrationSpec",
    "CampaignSpec",
    "ChecksSpec",
    "ComputeSpec",
    "ConventionName",
    "DecisionSpec",
    "DEFAULT_TILT_PRIOR_ARCSEC",
    "DEFAULT_TURNTABLE_SPEC_ARCSEC",
    "DEG_IN",
    "DIST_SPECS",
    "DistSpec",
    "FixedSpec",
    "GravitySpec",
    "GuardSpec",
    "HistorySpec",
    "InferenceSpec",
    "LabSpec",
    "MAX_TILT_DEG",
    "MisalignmentSpec",
    "ModelSpec",
    "MonteCarloSpec",
    "NoiseSpec",
    "NormalSpec",
    "OrthogonalitySpec",
    "OutputSpec",
    "ReferenceSpec",
    "SweepAngleSpec",
    "SweepSpec",
    "TiltPriorAnglesSpec",
    "TiltSpec",
    "ToleranceSpec",
    "TruncNormalSpec",
    "TurntableSpec",
    "UniformSpec",
    "UNION_TAGS",
    "UnitSpec",
    "Vector3",
]
