"""The calibration of a batch of units: :func:`calibrate_batch` (the fit, the budget, the
checks) from a :class:`CalibrationSetup` resolved from the campaign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError, InputError
from ...physics.model import (
    response_matrix,
)
from ...physics.schemes import Scheme
from ..estimator import Estimator, build_estimator
from .checks import (
    Finding,
    _checks,
    _se_dof,
    drift_findings,
    level_tests,
    normal_equivalent,
    studentised,
)
from .terms import (
    SHORT_JOINT_TILT,
    SHORT_NOISE_MODEL,
    SHORT_PER_POSITION,
    SHORT_RESIDUALS,
    ForceSource,
    Term,
    _to_form,
    _ws_dof,
    coverage_factor,
    force_term,
    levelling_term,
    parameters_jacobian,
    reported,
)
from .tilt import (
    JOINT_CHUNK,
    Identifiability,
    _joint_fit,
    identifiability,
    joint_fit_batch,
    linear_tilt_start,
)


@dataclass(frozen=True)
class BatchFit:
    """The calibration of a batch of U units (arrays over units first).

    Attributes
    ----------
    serials : list[str]
        The units, in order.
    estimator : Estimator
        The estimator of the fit (its terms, their units and words).
    names : tuple[str, ...]
        The parameters: the twelve coefficients, then the fitted terms (N in all).
    dof_acc : float
        Residual degrees of freedom per accelerometer (P − Q, less 2/3 with the joint tilt).
    outputs : ndarray
        [U, P, 3].
    eq9 : ndarray
        [U, N] plain least squares (eq. 9), config form (terms in IEEE units).
    estimate : ndarray
        [U, N] the reported estimate (tilt removed where joint), config form.
    residuals : ndarray
        [U, P, 3] of the reported fit.
    studentised : ndarray
        [U, P, 3] externally studentised (nan where undefined).
    s : ndarray
        [U, 3].
    dof : float
        Of s per accelerometer.
    terms : list[Term]
        The budget's lines.
    cov : ndarray
        [U, N, N] combined.
    u : ndarray
        [U, N].
    nu_eff : ndarray
        [U, N].
    k : ndarray
        [U, N].
    U : ndarray
        [U, N].
    coverage : float
        The coverage probability.
    tilt : ndarray | None
        [U, 2] arcsec (alpha, beta) when estimated.
    tilt_cov : ndarray | None
        [U, 2, 2] arcsec².
    identifiability : Identifiability
        Whether the scheme identifies the tilt.
    tilt_mode : str
        'joint' or 'budget'.
    findings : list[list[Finding]]
        Per unit, the checks' findings.
    """

    serials: list[str]
    #: The estimator of the fit (its terms, their units and words).
    estimator: Estimator
    #: The parameters: the twelve coefficients, then the fitted terms (N in all).
    names: tuple[str, ...]
    #: Residual degrees of freedom per accelerometer (P − Q, less 2/3 with the joint tilt).
    dof_acc: float
    outputs: np.ndarray  # [U, P, 3]
    eq9: np.ndarray  # [U, N] plain least squares (eq. 9), config form (terms in IEEE units)
    estimate: np.ndarray  # [U, N] the reported estimate (tilt removed where joint), config form
    residuals: np.ndarray  # [U, P, 3] of the reported fit
    studentised: np.ndarray  # [U, P, 3] externally studentised (nan where undefined)
    s: np.ndarray  # [U, 3]
    dof: float  # of s per accelerometer
    terms: list[Term]
    cov: np.ndarray  # [U, N, N] combined
    u: np.ndarray  # [U, N]
    nu_eff: np.ndarray  # [U, N]
    k: np.ndarray  # [U, N]
    U: np.ndarray  # [U, N]
    coverage: float
    tilt: np.ndarray | None  # [U, 2] arcsec (alpha, beta) when estimated
    tilt_cov: np.ndarray | None  # [U, 2, 2] arcsec²
    identifiability: Identifiability
    tilt_mode: str  # 'joint' or 'budget'
    findings: list[list[Finding]]


@dataclass(frozen=True)
class CalibrationSetup:
    """What a calibration needs besides the outputs (resolved from the campaign).

    Attributes
    ----------
    scheme : Scheme
        The calibration scheme.
    convention : str
        The tilt convention.
    form : str
        The config's form.
    noise_white : float
        White ⊕ quantisation/√12 [output units].
    bias_drift : float
        The bias drift's step [output units].
    noise_choice : str
        Residuals | per-position | model.
    tilt_choice : str
        Auto | joint | budget.
    tilt_mean : ndarray
        [3P] of δf (:func:`levelling_moments`).
    tilt_second : ndarray
        [3P, 3P] of δf.
    tilt_draws : int
        The levelling moments' draws.
    nominal_out : ndarray
        [12] output form.
    coverage : float
        The coverage probability of the configured k.
    outlier_limit : float
        The outlier limit (normal-equivalent studentised residual).
    p_invalid : float
        Checks.p_invalid: a residual level below this p-value makes the data not valid.
    table : tuple[ForceSource, ...]
        The configured turntable and gravity sources (:func:`table_sources`), Type B terms.
    estimator : Estimator | None
        The estimator with the IEEE 1293 terms the config fits (None: the linear model).
    drift_estimator : Estimator | None
        Calibration.drift = estimate: the same estimator with the drift, fitted beside the
        reported fit for the checks (:func:`drift_findings`).
    """

    scheme: Scheme
    convention: str
    form: str
    noise_white: float  # white ⊕ quantisation/√12 [output units]
    bias_drift: float
    noise_choice: str  # residuals | per-position | model
    tilt_choice: str  # auto | joint | budget
    tilt_mean: np.ndarray  # [3P] of δf (:func:`levelling_moments`)
    tilt_second: np.ndarray  # [3P, 3P] of δf
    tilt_draws: int
    nominal_out: np.ndarray  # [12] output form
    coverage: float
    outlier_limit: float
    #: checks.p_invalid: a residual level below this p-value makes the data not valid
    p_invalid: float = 1e-6
    #: The configured turntable and gravity sources (:func:`table_sources`), Type B terms.
    table: tuple[ForceSource, ...] = ()
    #: The estimator with the IEEE 1293 terms the config fits (None: the linear model).
    estimator: Estimator | None = None
    #: calibration.drift = estimate: the same estimator with the drift, fitted beside the
    #: reported fit for the checks (:func:`drift_findings`).
    drift_estimator: Estimator | None = None


@dataclass(frozen=True)
class _JointTilt:
    """The joint fit of the coefficients with α, β for every unit of a batch."""

    c_out: np.ndarray  # [U, 12] output form, the tilt removed
    tilt: np.ndarray  # [U, 2] arcsec
    tilt_cov: np.ndarray  # [U, 2, 2] arcsec²
    fixed_cov: np.ndarray  # [U, 12, 12] the coefficients' covariance with the tilt known
    extra: np.ndarray  # [U, 12, 12] what estimating the tilt adds to it
    residuals: np.ndarray  # [U, P, 3]
    s: np.ndarray  # [U, 3]
    dof: float  # of the pooled residual variance (3P − 14)


def _joint_tilt(sch: Scheme, Y: np.ndarray, res: np.ndarray, K_nominal, dof, progress):
    """Fit the tilt with the coefficients, every unit at once in bounded chunks (the rare unit
    the batch leaves is fitted alone). The three accelerometers are weighted equally (the
    noise model gives them one level) and the covariance is scaled by the pooled residual
    variance on 3P − 14 degrees of freedom: per-accelerometer weights from s_i with ~7
    degrees of freedom each made the tilt's uncertainty 20 % too small (z spread 1.24 over
    400 units).
    """
    n_units, P = len(Y), sch.n_positions
    c_out = np.empty((n_units, 12))
    tilt = np.empty((n_units, 2))
    res_fit = np.empty_like(res)
    nu_joint = 3.0 * P - 14.0
    start = linear_tilt_start(sch, K_nominal, res)
    cov_joint = np.empty((n_units, 14, 14))
    for lo in range(0, n_units, JOINT_CHUNK):
        sl = slice(lo, min(lo + JOINT_CHUNK, n_units))
        c_b, th_b, cov_b, r_b, ok = joint_fit_batch(sch.C, Y[sl], start[sl])
        c_out[sl], tilt[sl], cov_joint[sl], res_fit[sl] = c_b, th_b, cov_b, r_b
        for i in lo + np.flatnonzero(~ok):  # the rare unit the batch leaves: per unit
            c_out[i], tilt[i], cov_joint[i], res_fit[i] = _joint_fit(
                sch, Y[i], np.ones(3), start[i]
            )
        if progress is not None:
            progress(sl.stop, n_units)
    pooled = np.einsum("upi,upi->u", res_fit, res_fit) / nu_joint
    cov_joint *= pooled[:, None, None]
    fixed_cov = np.linalg.inv(np.linalg.inv(cov_joint)[:, :12, :12])
    return _JointTilt(
        c_out=c_out,
        tilt=tilt,
        tilt_cov=cov_joint[:, 12:, 12:].copy(),
        fixed_cov=fixed_cov,
        extra=cov_joint[:, :12, :12] - fixed_cov,
        residuals=res_fit,
        s=np.sqrt(np.sum(np.square(res_fit), axis=1) / (dof - 2.0 / 3.0)),
        dof=nu_joint,
    )


def _joint_tilt_term(fit: _JointTilt, J: np.ndarray) -> Term:
    """The budget line of the jointly estimated tilt (Type A)."""
    return Term(
        "turntable tilt, estimated jointly (Type A)",
        "A",
        _to_form(fit.extra, J),
        np.full((len(J), 12), fit.dof),
        True,
        "what estimating α and β from the same outputs adds to the coefficients' covariance",
        short=SHORT_JOINT_TILT,
    )


def _per_position_term(est: Estimator, J: np.ndarray, stations: list, choice: str) -> Term:
    """The output noise's Type A term from each position's standard error (std/√n or the
    Allan deviation), ν by Welch-Satterthwaite over the positions.
    """
    ses = [d.se for d in stations]
    se = np.stack(ses)  # [U, P, 3]
    se_dof = np.stack([_se_dof(d) for d in stations])  # [U, P]
    V = np.einsum("iqp,upi,irp->uiqr", est.H, np.square(se), est.H)
    parts = np.einsum("iqp,upi->uiqp", np.square(est.H), np.square(se))  # [U, 3, Q, P]
    nu_m = np.square(parts.sum(-1)) / np.sum(np.square(parts) / se_dof[:, None, None], -1)
    nu = nu_m[:, est.acc, est.row]  # [U, N] (a first-order stand-in for the form's mixing)
    return Term(
        "output noise, Type A from each position's standard error",
        "A",
        _to_form(est.blocks_to_cov(V), J),
        nu,
        choice == "per-position",
        "standard error of each position's mean (std/√n or the Allan deviation), ν by "
        "Welch-Satterthwaite over the positions",
        short=SHORT_PER_POSITION,
    )


def _noise_terms(
    setup: CalibrationSetup,
    est: Estimator,
    J: np.ndarray,
    stations: list,
    s: np.ndarray,
    joint: _JointTilt | None,
) -> list[Term]:
    """The output noise: three evaluations of one effect, the configured one combined."""
    n_units, N = J.shape[0], len(est.names)
    P = setup.scheme.n_positions
    dof = est.dof
    choice = setup.noise_choice
    terms: list[Term] = []
    ses = [d.se for d in stations]
    have_se = all(x is not None for x in ses)
    if choice == "per-position" and not have_se:
        raise InputError(
            "calibration.noise = per-position needs the per-position std (columns n, std_x, "
            "std_y, std_z) or a time series; the raw file has only the averaged outputs"
        )
    if dof > 0:
        if joint is not None:
            cov_res_out = joint.fixed_cov  # s_i² (A_θᵀA_θ)⁻¹ blocks: the tilt-known part
            dof_fit = joint.dof
            note = (
                f"pooled residual standard deviation of the joint fit, {dof_fit:g} degrees "
                "of freedom"
            )
        else:
            V = np.square(s)[:, :, None, None] * est.DtD_inv[None]
            cov_res_out = est.blocks_to_cov(V)
            dof_fit = float(dof)
            note = (
                f"residual standard deviation of each accelerometer, {dof_fit:g} degrees of freedom"
            )
        terms.append(
            Term(
                "output noise, Type A from the residuals",
                "A",
                _to_form(cov_res_out, J),
                np.full((n_units, N), dof_fit),
                choice == "residuals",
                note,
                short=SHORT_RESIDUALS,
            )
        )
    elif choice == "residuals":
        raise InputError(
            f"calibration.noise = residuals: the scheme's {P} positions leave no residual "
            "degrees of freedom; use per-position or model"
        )
    if have_se:
        terms.append(_per_position_term(est, J, stations, choice))
    if setup.noise_white > 0 or setup.bias_drift > 0:
        V4 = est.noise_covariance(setup.noise_white, setup.bias_drift)
        Vm = np.broadcast_to(V4, (n_units, 3, est.Q, est.Q))
        terms.append(
            Term(
                "output noise, Type B from the noise model",
                "B",
                _to_form(est.blocks_to_cov(Vm), J),
                np.full((n_units, N), np.inf),
                choice == "model",
                "white noise and quantisation (q/√12) per position, bias drift between positions",
                short=SHORT_NOISE_MODEL,
            )
        )
    elif choice == "model":
        raise InputError(
            "calibration.noise = model: the noise section is all zero; give noise.white (or "
            "quantization, bias_drift) or use residuals"
        )
    return terms


def _tilt_note(setup: CalibrationSetup, extended: str, joint: bool, identified: bool):
    """The info line on a tilt that is budgeted although the scheme identifies it (or None)."""
    if extended and setup.tilt_choice == "auto" and identified:
        return Finding(
            "info",
            "info",
            "the tilt is budgeted, not estimated: the joint tilt fit has the linear model "
            f"only, and this fit has {extended}",
        )
    if not joint and identified and setup.noise_choice == "residuals":
        return Finding(
            "info",
            "info",
            "the tilt is budgeted (calibration.tilt = budget) although this scheme identifies "
            "it: its signal is in the residuals as well, so the Type A noise term also holds "
            "part of the tilt and the budget is conservative",
        )
    return None


def _findings(setup, Y, t_res, s_fit, dof_acc, stations, joint: bool, linear: bool, note):
    """Each unit's check findings. The tests' statistics are computed for the whole batch at
    once; the loop over units only words them.
    """
    have_se = all(d.se is not None for d in stations)
    z_res = normal_equivalent(t_res, dof_acc - 1.0)
    ses_all = np.stack([d.se for d in stations]) if have_se else None
    se_dofs = np.stack([_se_dof(d) for d in stations]) if have_se else None
    level = level_tests(s_fit, dof_acc, setup.noise_white, ses_all, se_dofs)
    return [
        _checks(
            setup.scheme,
            Y[idx],
            t_res[idx],
            z_res[idx],
            s_fit[idx],
            dof_acc,
            setup.noise_white,
            level,
            idx,
            setup.outlier_limit,
            joint,
            setup.p_invalid,
            linear,
        )
        + ([note] if note is not None else [])
        for idx in range(len(Y))
    ]


def _extended(est: Estimator) -> str:
    """What the fit has beyond the linear model, in words ('' for the linear model)."""
    return ", ".join(
        ([f"the IEEE 1293 terms of model.terms ({', '.join(est.terms)})"] if est.terms else [])
        + (["the drift of calibration.drift = correct"] if est.drift else [])
    )


def _is_joint(choice: str, ident: Identifiability, extended: str) -> bool:
    """Whether the tilt is fitted with the coefficients (calibration.tilt: auto, joint or
    budget); a joint fit the model or the scheme does not allow is a one-line error.
    """
    if extended and choice == "joint":
        raise ConfigError(
            f"calibration.tilt = joint: the joint tilt fit has the linear model only, not "
            f"{extended}; use calibration.tilt: budget"
        )
    joint = not extended and (choice == "joint" or (choice == "auto" and ident.identified))
    if joint and not ident.identified:
        raise ConfigError(f"calibration.tilt = joint: {ident.reason}")
    return joint


def _combined(terms: list[Term], coverage: float):
    """The combined covariance [U, N, N], u_c, ν_eff (Welch-Satterthwaite) and the coverage
    factor k of the budget's combined lines.
    """
    used = [t for t in terms if t.combined]
    cov = sum(t.cov for t in used)
    assert isinstance(cov, np.ndarray)
    u2 = [np.diagonal(t.cov, axis1=1, axis2=2) for t in used]
    nu_eff = _ws_dof(u2, [t.dof for t in used])
    u = np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0))
    return cov, u, nu_eff, coverage_factor(nu_eff, coverage)


def calibrate_batch(
    setup: CalibrationSetup, serials: list[str], stations: list, progress=None
) -> BatchFit:
    """Calibrate a batch of units (see the package docstring): the fit, the joint tilt where
    the scheme identifies it, the uncertainty budget and the checks.

    Parameters
    ----------
    setup : CalibrationSetup
        What the calibration needs besides the outputs (the campaign's resolution).
    serials : list of str
        The units' serials, in the order of ``stations``.
    stations : list of :class:`~mcal.io.station.StationData`
        Each unit's per-position outputs [output units] (and standard errors where read).
    progress : callable(done, total), optional
        Called as the units' joint fits (the tilt with the coefficients) finish.

    Returns
    -------
    BatchFit
        Arrays over the units first.
    """
    sch = setup.scheme
    est = setup.estimator if setup.estimator is not None else build_estimator(sch)
    n_units = len(serials)
    Y = np.stack([d.outputs for d in stations])  # [U, P, 3]
    M = est.fit(Y)
    c_out = est.parameters(M)  # [U, N]: the twelve coefficients, then the terms (b = k1·K)
    eq9 = reported(est, c_out, setup.form)  # the plain fit, kept when the tilt is fitted
    res = Y - est.predict(M)
    dof = est.dof
    s = np.sqrt(np.sum(np.square(res), axis=1) / max(dof, 1)) if dof > 0 else np.zeros((n_units, 3))
    K_nominal = response_matrix(setup.nominal_out)
    ident = identifiability(sch, setup.convention, K_nominal)
    extended = _extended(est)
    joint = _is_joint(setup.tilt_choice, ident, extended)
    fit = _joint_tilt(sch, Y, res, K_nominal, dof, progress) if joint else None
    if fit is not None:
        c_out = fit.c_out
    s_fit = fit.s if fit is not None else s
    dof_fit = fit.dof if fit is not None else float(dof)
    res_fit = fit.residuals if fit is not None else res
    J = parameters_jacobian(est, c_out, setup.form)
    estimate = reported(est, c_out, setup.form)

    terms = _noise_terms(setup, est, J, stations, s, fit)
    terms.append(
        _joint_tilt_term(fit, J)
        if fit is not None
        else levelling_term(est, c_out, J, setup.tilt_mean, setup.tilt_second, setup.tilt_draws)
    )
    terms += [force_term(est, c_out, J, src) for src in setup.table]
    cov, u, nu_eff, k = _combined(terms, setup.coverage)
    dof_acc = dof - 2.0 / 3.0 if joint else float(dof)
    t_res = studentised(res_fit, s_fit, est.hat(), dof_acc)
    note = _tilt_note(setup, extended, joint, ident.identified)
    findings = _findings(setup, Y, t_res, s_fit, dof_acc, stations, joint, not extended, note)
    if setup.drift_estimator is not None:
        for idx, found in enumerate(
            drift_findings(setup.drift_estimator, Y, eq9, k * u, setup.form)
        ):
            findings[idx] += found
    return BatchFit(
        serials=list(serials),
        estimator=est,
        names=est.names,
        dof_acc=dof_acc,
        outputs=Y,
        eq9=eq9,
        estimate=estimate,
        residuals=res_fit,
        studentised=t_res,
        s=s_fit,
        dof=float(dof_fit),
        terms=terms,
        cov=cov,
        u=u,
        nu_eff=nu_eff,
        k=k,
        U=k * u,
        coverage=setup.coverage,
        tilt=fit.tilt if fit is not None else None,
        tilt_cov=fit.tilt_cov if fit is not None else None,
        identifiability=ident,
        tilt_mode="joint" if joint else "budget",
        findings=findings,
    )


__all__ = [
    "BatchFit",
    "calibrate_batch",
    "CalibrationSetup",
]
