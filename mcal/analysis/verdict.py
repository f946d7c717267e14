"""The acceptance result of one unit: its checks, the attribution verdict and the numbers
behind it. Frozen; filled by the inference (``mcal infer``) and consumed by the acceptance
report. Nothing here computes: it is the contract between analysis and report."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

VERDICTS = {
    "accept": "ACCEPT — every coefficient is within its tolerance",
    "suspect-turntable": "SUSPECT TURNTABLE — the failure is explained by the table's tilt",
    "reject-unit": "REJECT UNIT — the unit's coefficients have changed",
    "inconclusive": "INCONCLUSIVE — the data cannot tell the table from the unit",
}


@dataclass(frozen=True)
class CoefficientCheck:
    """One measured coefficient against its tolerance (in the config's form)."""

    name: str
    unit: str
    measured: float
    lower: float | None  # None: not checked
    upper: float | None
    tolerance: str | None
    passed: bool | None  # None: not checked
    p_within: float | None = None  # P(corrected value within tolerance | data)
    corrected: tuple[float, float, float] | None = None  # median, lo, hi at `credible`


@dataclass(frozen=True)
class AngleInterval:
    """Posterior summary of one tilt angle [arcsec]."""

    name: str  # alpha, beta, gamma
    median: float
    lo: float
    hi: float
    identifiable: bool
    note: str = ""


@dataclass(frozen=True)
class AcceptanceResult:
    """Everything the acceptance report of one unit shows."""

    serial: str
    campaign: str
    description: str
    form: str
    convention: str
    scheme: str
    checks: tuple[CoefficientCheck, ...]
    verdict: str
    p_turntable: float | None
    p_unit: float | None
    p_tilt_beyond_spec: float | None
    p_within_all: float | None
    threshold: float
    credible: float
    turntable_spec_arcsec: float
    tilt: tuple[AngleInterval, ...]
    recommendation: str
    warnings: tuple[str, ...] = ()
    diagnostics: dict = field(default_factory=dict)
    posterior: np.ndarray | None = field(default=None, repr=False)  # [n, d] arcsec
    posterior_labels: tuple[str, ...] = ()
    config_sha256: str = ""
    measured_source: str = ""

    @property
    def verdict_text(self) -> str:
        return VERDICTS[self.verdict]

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if c.passed is False]


def decision_rule(threshold: float, spec_arcsec: float) -> str:
    """The decision rule in words (printed in the acceptance report)."""
    t = f"{100 * threshold:g} %"
    return (
        "If every measured coefficient is within its tolerance, the unit is accepted. "
        "Otherwise two explanations of the measurement are compared by their Bayesian "
        "evidence: (turntable) the unit is healthy — its coefficients are close to its "
        "reference calibration — and the table's tilt is unknown; (unit) the table is within "
        f"its levelling specification of ±{spec_arcsec:g}″ and the unit's coefficients have "
        f"changed. If P(turntable | data) ≥ {t}, the table is suspected: re-level it and "
        f"recalibrate. If P(unit | data) ≥ {t}, the unit is rejected. Otherwise the result "
        "is inconclusive and the report says what would decide it."
    )
