"""Calibration from the station's outputs: eq. 9 least squares with its uncertainty budget.

For a batch of units (vectorised over units; DESIGN §2.1, paper eq. 8-9):

- **Fit.** ``M = H Y`` per unit (H the scheme's least-squares estimator), residuals
  ``e = Y − A M`` per position and accelerometer, residual standard deviation ``s_i`` with
  ``P − 4`` degrees of freedom per accelerometer.
- **Budget** (GUM §4-5, per coefficient, in the config's form). Output noise enters once, by
  the ``calibration.noise`` choice — Type A from the residuals (``s_i²(AᵀA)⁻¹``, ν = P − 4),
  Type A from each position's standard error (``H diag(se²) Hᵀ``, ν by Welch-Satterthwaite
  from the positions' own degrees of freedom) or Type B from the noise model
  (``Scheme.estimate_covariance``, ν = ∞); the others are listed beside it, not added, since
  they estimate the same effect. The turntable tilt enters as a Type B term from the tilt
  section's distributions — the second moment (mean included) of the noise-free tilt effect
  ``ΔM = K (F(R) − F(I))``, from ``levelling_samples`` draws — or, where the tilt is
  estimated jointly, as the Type A term its estimation adds. The normalised form is reached
  by the first-order Jacobian of K0 = k0/k1, e = E/k1 (exact to the printed digits: the
  relative uncertainties are ≤ 1e-4). Combined ``u_c``, effective degrees of freedom
  (Welch-Satterthwaite, GUM G.4), coverage factor ``k = t_ν((1 + p)/2)`` for the coverage
  probability p of the configured k on a normal distribution (EA-4/02 §5), U = k·u_c.
- **Joint tilt** (level convention). First order: the tilt's effect on the outputs,
  projected out of the span of the design matrix, is what the data can see; an angle whose
  effect lies (almost) in that span changes the outputs exactly as a bias or misalignment
  change would, and cannot be told from one. Where both free angles are identified the
  coefficients and the tilt are fitted together (scipy ``least_squares`` over α, β with the
  coefficients profiled), their covariance from the weighted Jacobian.
- **Checks.** Externally studentised residuals (the residual against the fit without its
  position); above ``outlier_limit`` the position is named, and the orientation whose
  specific force explains its outputs (or a pair of exchanged positions) is searched. On a
  level table only the up-pointing body axis changes the outputs: orientations with the same
  up axis (DNE, DSW) give the same outputs and cannot be told apart, so the message names the
  up axis and a code with it. The residual level is tested against the noise model (χ²) and
  against the within-position scatter (F).

The package, by job: :mod:`.terms` (the budget's lines and their combination), :mod:`.tilt`
(identifiability and the joint tilt fit), :mod:`.checks` (the residual checks and the
orientation search), :mod:`.batch` (:func:`calibrate_batch`), :mod:`.certify` (the per-unit
records, the decision and the certificate's numbers), :mod:`.temperature` (the temperature
models of a unit calibrated at several temperatures) and :mod:`.results` (calibration.json's
pydantic models).
"""

from __future__ import annotations

from .batch import BatchFit, CalibrationSetup, calibrate_batch
from .checks import (
    CHECK_P,
    Finding,
    LevelTests,
    drift_findings,
    level_tests,
    normal_equivalent,
    orientation_search,
    studentised,
)
from .terms import (
    ACC,
    COLUMN,
    SHORT_JOINT_TILT,
    SHORT_LEVELLING,
    SHORT_NOISE_MODEL,
    SHORT_PER_POSITION,
    SHORT_RESIDUALS,
    ForceSource,
    Term,
    blocks_to_cov,
    coverage_factor,
    coverage_probability,
    force_term,
    levelling_moments,
    levelling_term,
    output_to_form_jacobian,
    parameters_jacobian,
    reported,
    table_sources,
)
from .tilt import (
    ARCSEC,
    IDENTIFIED_FRACTION,
    JOINT_CHUNK,
    TILT_BOUND,
    Identifiability,
    identifiability,
    joint_fit_batch,
    linear_tilt_start,
)

__all__ = [
    "ACC",
    "ARCSEC",
    "BatchFit",
    "CHECK_P",
    "COLUMN",
    "CalibrationSetup",
    "Finding",
    "ForceSource",
    "IDENTIFIED_FRACTION",
    "Identifiability",
    "JOINT_CHUNK",
    "LevelTests",
    "SHORT_JOINT_TILT",
    "SHORT_LEVELLING",
    "SHORT_NOISE_MODEL",
    "SHORT_PER_POSITION",
    "SHORT_RESIDUALS",
    "TILT_BOUND",
    "Term",
    "blocks_to_cov",
    "calibrate_batch",
    "coverage_factor",
    "coverage_probability",
    "drift_findings",
    "force_term",
    "identifiability",
    "joint_fit_batch",
    "level_tests",
    "levelling_moments",
    "levelling_term",
    "linear_tilt_start",
    "normal_equivalent",
    "orientation_search",
    "output_to_form_jacobian",
    "parameters_jacobian",
    "reported",
    "studentised",
    "table_sources",
]
