"""The station's sections of the config schema: the turntable's errors, local gravity, the
instrument model, compute, the calibration and its checks, the history and the laboratory.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import (
    BeforeValidator,
    Field,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ...physics.coefficients import STANDARD_GRAVITY
from ...physics.ieee1293 import term_names
from ...specbase import (
    Count,
    Finite,
    Line,
    NonNegative,
    Positive,
    Probability,
    StrictModel,
    integral,
)
from .base import (
    DistSpec,
    _check_names,
)

_Model = StrictModel
_integral = integral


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
    residual_table: Literal["auto", "always"] = "auto"
    """The per-position residual table on the certificate: 'auto' prints it where a residual
    check warns (an outlier, positions that look exchanged, a residual level beyond the noise
    model) and otherwise states the largest studentised residual with its position and axis;
    'always' prints it on every certificate. The residuals are in calibration.parquet either
    way, and the raw data are attached to the certificate's PDF.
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
