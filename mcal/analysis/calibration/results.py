"""Typed results of ``mcal calibrate``: what calibration.json holds, as frozen pydantic models.

``UnitCalibration`` is one unit's entry, ``CalibrationFile`` the whole file (JSON Schema
shipped as ``mcal/schemas/calibration.schema.json``). Coefficients are in the config's form;
``u`` is the combined standard uncertainty, ``U = k·u`` the expanded uncertainty for the
coverage probability ``p`` of the configured coverage factor on a normal distribution, with
``k`` from the t distribution at the effective degrees of freedom (``dof_eff``; None =
infinite). ``p_c`` is the specific conformance probability P(true value within the tolerance |
measured value) of a t (or Gaussian) measurement with that u and ν (JCGM 106 §7).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

from ..._repr import compact, scalar_fields
from ..attribution.results import UnitVerdict

#: 3: status, a unit whose data are not valid has no certificate or decision; 4: the per-unit
#: covariance and per-position residuals moved to calibration.parquet; 5: the fitted IEEE 1293
#: terms (unit.terms); 6: temperature (unit.temperature_c, unit.item, file.temperature).
SCHEMA_VERSION = 7  # 7: units' table and session


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    def __repr__(self) -> str:
        """One line: the type and its first scalar fields (:mod:`mcal._repr`)."""
        return compact(type(self).__name__, **scalar_fields(self))


class BudgetLine(_Frozen):
    """One source of the uncertainty budget: u per coefficient and its degrees of freedom.

    Attributes
    ----------
    source : str
        The source, in words.
    short : str
        Its short label (the certificate's budget table).
    type : str
        GUM evaluation type, 'A' or 'B'.
    combined : bool
        Added into u (False: shown beside the combined term: another evaluation of the same
        effect).
    note : str
        How it was evaluated.
    u : dict of str to float
        Per coefficient, the standard uncertainty it contributes, in the coefficient's unit
        (the config's form).
    dof : dict of str to float or None
        Its degrees of freedom (None: infinite).
    mean : dict of str to float or None
        The mean effect of a Type B term from a distribution (included in its u: an
        uncorrected systematic effect).
    reference : str or None
        The reference standard or data the term rests on ("turntable T-01, calibration
        certificate TT-0142: angle-setting error u = 30″"): the budget's traceability.
    """

    source: str
    short: str
    type: str  # GUM evaluation type 'A' or 'B'
    combined: bool  # added into u (False: shown beside the combined term, same effect)
    note: str
    u: dict[str, float]
    dof: dict[str, float | None]  # None = infinite
    mean: dict[str, float] | None = None  # mean effect of a Type B term from a distribution
    reference: str | None = None


class CoefficientResult(_Frozen):
    """One calibrated coefficient with its uncertainty and decision.

    Attributes
    ----------
    value : float
        The calibrated value, in the coefficient's unit (the config's form).
    unit : str
        Its unit.
    u : float
        The combined standard uncertainty u_c (the budget's combined lines).
    dof_eff : float or None
        Its effective degrees of freedom (Welch-Satterthwaite; None: infinite).
    k : float
        The coverage factor t_ν at the configured coverage probability.
    U : float
        The expanded uncertainty k·u (or the CMC, where larger).
    least_squares : float
        The plain estimate of the paper's eq. 9 (equal to value unless the tilt is fitted).
    lower : float or None
        The lower tolerance limit.
    upper : float or None
        The upper tolerance limit.
    tolerance : str or None
        The tolerance in words (None: not checked).
    w : float
        The guard band.
    statement : str or None
        'accept', 'reject' or a non-binary statement; None unchecked.
    p_c : float or None
        The conformance probability P(true value within the tolerance | value, u, ν), JCGM
        106 §7.
    tur : float or None
        The test uncertainty ratio: tolerance half-width / U (two-sided tolerances).
    nominal : float or None
        The specification's nominal value.
    cmc_floor : bool
        U is the laboratory's CMC (the computed U was below it).
    """

    value: float
    unit: str
    u: float
    dof_eff: float | None
    k: float
    U: float
    least_squares: float  # the plain eq. 9 estimate (equal to value unless the tilt is fitted)
    lower: float | None
    upper: float | None
    tolerance: str | None
    w: float  # guard band
    statement: str | None  # 'accept'/'reject' or the non-binary statements; None unchecked
    p_c: float | None
    tur: float | None = None  # test uncertainty ratio: tolerance half-width / U (two-sided)
    nominal: float | None = None  # the specification's nominal value
    cmc_floor: bool = False  # U is the laboratory's CMC (the computed U was below it)


class TermResult(_Frozen):
    """One fitted IEEE Std 1293 term coefficient (``model.terms``), in IEEE 1293's units
    whatever the output unit: no tolerance and no conformity statement (the specification
    gives tolerances for the twelve coefficients).

    Attributes
    ----------
    value : float
        The fitted term coefficient, in IEEE 1293's units.
    unit : str
        g/g², g/g³, …
    words : str
        The term, in words.
    u : float
        Its combined standard uncertainty.
    dof_eff : float or None
        Effective degrees of freedom (None: infinite).
    k : float
        The coverage factor.
    U : float
        The expanded uncertainty.
    least_squares : float
        The fit's estimate before the tilt's correction.
    """

    value: float
    unit: str  # g/g², g/g³
    words: str  # the term, in words
    u: float
    dof_eff: float | None
    k: float
    U: float
    least_squares: float


class TemperatureCoefficient(_Frozen):
    """One coefficient's temperature model (:mod:`mcal.analysis.calibration.temperature`): its
    value at the reference temperature and its temperature coefficients, with u and U.

    Attributes
    ----------
    unit : str
        The coefficient's unit; the slope is per °C, the quadratic per °C².
    order : int
        1 linear, 2 quadratic.
    model : str
        Why this order, in words (the F-test).
    at_reference : float
        The value at the reference temperature.
    u_at_reference : float
        Its standard uncertainty.
    U_at_reference : float
        Its expanded uncertainty.
    slope : float
        The temperature coefficient, per °C.
    u_slope : float
        Its standard uncertainty.
    U_slope : float
        Its expanded uncertainty.
    quadratic : float or None
        The quadratic coefficient, per °C² (None: linear).
    u_quadratic : float or None
        Its standard uncertainty.
    p_quadratic : float or None
        The F-test's p-value for the quadratic term (None with fewer than 4 temperatures).
    chi2 : float
        χ² of the weighted fit.
    dof : int
        Its degrees of freedom (runs − order − 1).
    k : float
        The coverage factor.
    dof_u : float or None
        ν of the u (None: infinite, the runs' u as known).
    """

    unit: str  # the coefficient's; the slope is per °C, the quadratic per °C²
    order: int  # 1 linear, 2 quadratic
    model: str  # why this order, in words (the F-test)
    at_reference: float
    u_at_reference: float
    U_at_reference: float
    slope: float
    u_slope: float
    U_slope: float
    quadratic: float | None = None
    u_quadratic: float | None = None
    p_quadratic: float | None = None
    chi2: float
    dof: int
    k: float
    dof_u: float | None = None  # ν of the u (None: ∞, the runs' u as known)


class TemperatureModel(_Frozen):
    """A unit calibrated at several temperatures: its runs and the temperature model of its
    bias and scale factor.

    Attributes
    ----------
    runs : dict of str to float
        Run serial to its mean temperature [°C].
    reference_c : float
        The reference temperature [°C].
    coefficients : dict of str to TemperatureCoefficient
        Bias and scale factor.
    excluded : list of str
        Runs left out of the fit (their data are not valid).
    """

    runs: dict[str, float]  # run serial -> its mean temperature [°C]
    reference_c: float
    coefficients: dict[str, TemperatureCoefficient]
    excluded: list[str] = []  # runs left out of the fit (their data are not valid)


class TiltResult(_Frozen):
    """The base tilt: estimated from the outputs, or budgeted from the tilt section.

    Attributes
    ----------
    mode : str
        'joint' (estimated with the coefficients) or 'budget' (a Type B term from the tilt
        section).
    identified : bool
        The scheme's raw outputs identify the tilt.
    reason : str
        Why this mode, in words.
    fraction_outside : dict of str to float
        Per angle, the part of its effect on the outputs outside the design matrix's span
        (1: seen in the residuals, 0: absorbed).
    alpha : float or None
        The estimated α [arcsec].
    beta : float or None
        The estimated β [arcsec].
    u_alpha : float or None
        Its standard uncertainty [arcsec].
    u_beta : float or None
        β's [arcsec].
    correlation : float or None
        The correlation of α and β.
    levelling_spec_arcsec : float
        The turntable's levelling spec [arcsec].
    beyond_spec : list of str
        Angles whose |estimate| − U exceeds the spec.
    """

    mode: str  # 'joint' or 'budget'
    identified: bool
    reason: str
    fraction_outside: dict[str, float]
    alpha: float | None = None  # arcsec
    beta: float | None = None
    u_alpha: float | None = None
    u_beta: float | None = None
    correlation: float | None = None
    levelling_spec_arcsec: float
    beyond_spec: list[str] = []  # angles whose |estimate| − U exceeds the spec


class CheckResult(_Frozen):
    """One finding of the residual checks.

    Attributes
    ----------
    kind : str
        What was checked (outlier, orientation, level, tilt, tilt-bound, implausible, noise,
        capability, temperature, …).
    severity : str
        'warning' or 'info'.
    message : str
        The finding, in words, with its numbers.
    position : int or None
        The position at fault (1-based), where one is.
    axis : str or None
        The accelerometer at fault.
    p_value : float or None
        The test's p-value (residual level, between/within).
    invalidates : bool
        The finding makes the measurement not valid.
    """

    kind: str
    severity: str
    message: str
    position: int | None = None
    axis: str | None = None
    p_value: float | None = None  # the test's p-value (residual level, between/within)
    invalidates: bool = False  # the finding makes the measurement not valid


class ResidualsResult(_Frozen):
    """Residuals of the fit per position (rows, scheme order) and accelerometer (x, y, z).

    Attributes
    ----------
    positions : list of str
        The scheme's position codes, in order.
    values : list of list of float or None
        Per position and accelerometer [output units]; in calibration.parquet (not in
        calibration.json).
    studentised : list of list of float or None
        The externally studentised residuals, likewise.
    s : dict of str to float
        Per accelerometer, the residual standard deviation [output units].
    dof : float
        Its degrees of freedom.
    """

    positions: list[str]
    values: list[list[float]] | None = None
    studentised: list[list[float | None]] | None = None
    s: dict[str, float]
    dof: float


class AllanNoise(_Frozen):
    """One accelerometer's noise from a time series (IEEE Std 952 conventions): the Allan
    deviation pooled over the unit's positions and what is read from it. Output units: N in
    output·√s, B and the Allan deviation in output, K in output/√s.

    Attributes
    ----------
    taus_s : list of float
        The averaging times [s].
    adev : list of float
        The Allan deviation at each [output].
    white : float
        N: σ(τ) = N/√τ, from the first averaging time [output·√s].
    tau_min_s : float
        Where the curve is lowest: the recommended dwell per position [s].
    adev_min : float
        The lowest Allan deviation [output].
    bias_instability : float or None
        B = σ_min / 0.664 [output]; None where the curve has not turned up within the
        record.
    rate_random_walk : float or None
        K: σ(τ) = K √(τ/3), from the last point [output/√s]; None where the curve still
        falls.
    minimum_reached : bool
        The curve turns up within the record.
    """

    taus_s: list[float]
    adev: list[float]
    white: float
    tau_min_s: float
    adev_min: float
    bias_instability: float | None = None
    rate_random_walk: float | None = None
    minimum_reached: bool


class DecisionResult(_Frozen):
    """The unit's conformity statement (ISO/IEC 17025 §7.8.6) under the config's rule.

    Attributes
    ----------
    rule : str
        The decision rule.
    conforms : bool
        Every checked coefficient is accepted.
    statement : str
        The worst coefficient's statement.
    failed : list of str
        The coefficients rejected.
    conditional : list of str
        Those with a conditional statement.
    text : str
        The statement of conformity, in words.
    """

    rule: str
    conforms: bool
    statement: str
    failed: list[str]
    conditional: list[str]
    text: str


class UnitCalibration(_Frozen):
    """One unit's calibration.

    Attributes
    ----------
    serial : str
        The unit (or run: serial@T for one of several temperatures).
    status : {'valid', 'invalid'}
        'invalid': a check found the data not valid (see ``checks``, ``invalidates``): no
        certificate number, no conformity statement, and the fit's values are not results.
    certificate_id : str or None
        The certificate number (None for invalid data).
    layout : str
        The raw file's layout (per-position or time-series).
    positions : int
        The scheme's positions.
    coefficients : dict of str to CoefficientResult
        The twelve, calibrated.
    terms : dict of str to TermResult or None
        The fitted IEEE 1293 terms with their uncertainty; None without ``model.terms``.
    covariance : list of list of float or None
        The 12 × 12 covariance of the coefficients (config form, COEFFICIENTS order); in
        calibration.parquet.
    budget : list of BudgetLine
        The uncertainty budget.
    residuals : ResidualsResult
        The fit's residuals.
    tilt : TiltResult
        The base tilt.
    checks : list of CheckResult
        The residual checks' findings.
    decision : DecisionResult or None
        The conformity statement (None for invalid data).
    verdict : UnitVerdict or None
        The attribution of a failing unit.
    input_sha256 : str
        The SHA-256 of the unit's input rows.
    noise : dict of str to AllanNoise or None
        Per accelerometer, from a time series.
    temperature_c : float or None
        The positions' mean temperature [°C].
    item : str or None
        The unit's serial when this record is one run of a calibration at several
        temperatures.
    table : str or None
        The turntable, from the raw file's table column.
    session : str or None
        The session, from the raw file's session column.
    """

    serial: str
    status: Literal["valid", "invalid"] = "valid"
    certificate_id: str | None
    layout: str
    positions: int
    coefficients: dict[str, CoefficientResult]
    terms: dict[str, TermResult] | None = None
    covariance: list[list[float]] | None = None
    budget: list[BudgetLine]
    residuals: ResidualsResult
    tilt: TiltResult
    checks: list[CheckResult]
    decision: DecisionResult | None
    verdict: UnitVerdict | None = None
    input_sha256: str
    noise: dict[str, AllanNoise] | None = None
    temperature_c: float | None = None
    item: str | None = None
    table: str | None = None
    session: str | None = None

    def __repr__(self) -> str:
        """One line: serial, certificate and the decision."""
        if self.decision is None:
            return compact("UnitCalibration", self.serial, status=self.status)
        return compact(
            "UnitCalibration",
            self.serial,
            self.certificate_id,
            conforms=self.decision.conforms,
            failed=", ".join(self.decision.failed) or "none",
        )

    @property
    def valid(self) -> bool:
        """Whether the data passed the validity checks (a certificate is issued)."""
        return self.status == "valid"

    @property
    def invalid_checks(self) -> list[CheckResult]:
        """The findings that made the measurement not valid."""
        return [c for c in self.checks if c.invalidates]


class CalibrationFile(_Frozen):
    """calibration.json.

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
    config_sha256 : str
        The resolved config's SHA-256.
    raw : str
        The raw-outputs file.
    raw_sha256 : str
        Its bytes' SHA-256.
    form : str
        The coefficients' form.
    scheme : dict
        The scheme's name and codes.
    convention : str
        The tilt convention.
    noise : str
        The configured noise evaluation (calibration.noise).
    coverage_probability : float
        The coverage probability of U.
    coverage_factor_configured : float
        decision.coverage_factor.
    decision_rule : str
        The rule in words (w = r·U, U = k·u, k = t_ν(p)).
    lab : dict
        The lab section as stated.
    units : dict of str to UnitCalibration
        Per serial.
    cmc : dict of str to float
        The laboratory's CMC (lab.cmc): no U reported below it.
    software : dict
        mcal's version and the SHA-256 of its installed files.
    specification : str or None
        The specification the tolerances come from (tolerances.source).
    traceability : str
        The traceability statement (ISO/IEC 17025:2017 §7.8.4.1 c).
    gravity : dict
        The g the outputs are per: value [m/s²], u, source, standard or not.
    temperature : dict of str to TemperatureModel
        Per unit calibrated at several temperatures.
    counts : dict of str to int
        Units by outcome: conforms, does not conform, conditional, invalid.
    run_info : dict
        When (created_utc, date) and how long (elapsed_s [s]).
    """

    schema_version: int = SCHEMA_VERSION
    mcal_version: str
    name: str
    description: str
    config_sha256: str
    raw: str
    raw_sha256: str
    form: str
    scheme: dict
    convention: str
    noise: str
    coverage_probability: float
    coverage_factor_configured: float
    decision_rule: str
    lab: dict[str, str | float | None]
    units: dict[str, UnitCalibration]
    cmc: dict[str, float] = {}
    software: dict = {}
    specification: str | None = None
    traceability: str = ""
    gravity: dict = {}
    temperature: dict[str, TemperatureModel] = {}
    counts: dict[str, int] = {}
    run_info: dict


def unit_outcome(unit: UnitCalibration) -> str:
    """A unit's outcome in one word.

    Parameters
    ----------
    unit : UnitCalibration
        The unit's record.

    Returns
    -------
    str
        'invalid', 'conforms', 'does not conform' or 'conditional'.
    """
    if unit.decision is None:
        return "invalid"
    if unit.decision.conforms:
        return "conforms"
    return "does not conform" if unit.decision.failed else "conditional"


#: The certificate items of ISO/IEC 17025:2017 §7.8.2.1 taken from the lab section, in the
#: order printed; each missing one is printed as "not stated".
LAB_ITEMS = (
    ("name", "Laboratory"),
    ("address", "Address"),
    ("country", "Country (ISO 3166-1)"),
    ("location", "Location of the calibration"),
    ("customer", "Customer"),
    ("customer_address", "Customer's contact details"),
    ("item", "Item calibrated"),
    ("condition", "Condition on receipt"),
    ("received", "Date of receipt"),
    ("measured", "Date(s) of calibration"),
    ("method", "Method"),
    ("deviations", "Deviations from the method"),
    ("environment", "Environmental conditions"),
    ("sampling", "Sampling plan, method and date"),
    ("external_providers", "Results from external providers"),
    ("adjustment", "Adjustment or repair"),
    ("turntable", "Turntable"),
    ("station", "Test station"),
    ("traceability", "Metrological traceability"),
    ("authorised_by", "Authorised by"),
)
NOT_STATED = "not stated"


__all__ = [
    "BudgetLine",
    "CalibrationFile",
    "CheckResult",
    "CoefficientResult",
    "DecisionResult",
    "ResidualsResult",
    "TemperatureCoefficient",
    "TemperatureModel",
    "TermResult",
    "TiltResult",
    "UnitCalibration",
]
