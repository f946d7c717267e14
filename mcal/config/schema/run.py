"""The run's sections of the config schema: the Monte Carlo, the sweep, the outputs and the
reference to check against.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    BeforeValidator,
    Field,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ...specbase import (
    Count,
    Finite,
    StrictModel,
    integral,
)
from .unit import (
    MisalignmentSpec,
    Vector3,
)

_Model = StrictModel
_integral = integral

#: One batch of samples: auto (JCGM 101 §7.9: M = max(100/(1 − p), 10⁴) = 10⁴ at p = 95 %,
#: rounded up to one engine block so that the batches are the run's own blocks).
ADAPTIVE_BATCH = 16384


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
