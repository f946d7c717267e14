"""The calibration's checks: externally studentised residuals, the orientation search for a
position measured in the wrong orientation (or two exchanged), the residual level against
the noise model and the within-position scatter, and the bias drift test.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ...physics.coefficients import AXES, COEFFICIENTS
from ...physics.model import (
    coefficients_from_M,
    response_matrix,
)
from ...physics.positions import all_right_handed, position_matrix, specific_force
from ...physics.schemes import Scheme
from ..estimator import DRIFT_UNIT, Estimator
from .terms import ACC, reported
from .tilt import JOINT_CANDIDATES, _joint_fit, joint_fit_batch, linear_tilt_start

#: Residual-level checks flag p-values below this.
CHECK_P = 1e-3
_AXIS_WORDS = {(0, 1): "x up", (0, -1): "x down", (1, 1): "y up", (1, -1): "y down"}
_AXIS_WORDS.update({(2, 1): "z up", (2, -1): "z down"})


@dataclass(frozen=True)
class Finding:
    """One check's finding for one unit.

    Attributes
    ----------
    kind : str
        'outlier', 'orientation', 'noise-level', 'between-within', 'info'.
    severity : str
        'warning' or 'info'.
    message : str
        The finding, in words.
    position : int | None
        1-based.
    axis : str | None
        The accelerometer, where one.
    p : float | None
        The test's p-value (noise-level, between-within).
    """

    kind: str  # 'outlier', 'orientation', 'noise-level', 'between-within', 'info'
    severity: str  # 'warning' or 'info'
    message: str
    position: int | None = None  # 1-based
    axis: str | None = None
    p: float | None = None  # the test's p-value (noise-level, between-within)


#: The checks whose evidence is the per-position residuals (Finding.kind): where one warns, a
#: certificate tabulates the residuals (``calibration.residual_table: auto``).
RESIDUAL_KINDS = ("outlier", "orientation", "noise-level", "between-within")


# --- checks ------------------------------------------------------------------------------------


def studentised(res: np.ndarray, s: np.ndarray, h: np.ndarray, dof: float) -> np.ndarray:
    """Externally studentised residuals t = e / (s₍ₚ₎ √(1 − h)).

    ``s₍ₚ₎² = (ν s² − e²/(1 − h)) / (ν − 1)`` is the residual variance without position p (ν =
    ``dof``, P − 4 for the linear model); undefined (NaN) with fewer than 2 degrees of freedom.

    Parameters
    ----------
    res : ndarray[U, P, 3]
        Residuals [output units].
    s : ndarray[U, 3]
        Residual standard deviations [output units].
    h : ndarray[P] or ndarray[P, 3]
        Leverages, per position (or per position and accelerometer with its own design).
    dof : float
        The fit's residual degrees of freedom.

    Returns
    -------
    ndarray[U, P, 3]
        The studentised residuals (t on ν − 1 degrees of freedom under the model).

    References
    ----------
    Cook and Weisberg, Residuals and Influence in Regression (Chapman & Hall, 1982).
    """
    if dof < 2:
        return np.full(res.shape, np.nan)
    h = np.asarray(h)
    one_h = (1.0 - (h if h.ndim == 2 else h[:, None]))[None]
    with np.errstate(divide="ignore", invalid="ignore"):  # h = 1: a position fitted exactly
        s2_del = (dof * np.square(s)[:, None, :] - np.square(res) / one_h) / (dof - 1)
        t = res / np.sqrt(np.maximum(s2_del, 1e-300) * one_h)
    with np.errstate(invalid="ignore"):
        limit = np.where(res == 0, 0.0, np.copysign(np.inf, res))
    return np.where(s2_del > 0, t, limit)


def normal_equivalent(t: np.ndarray, nu: float) -> np.ndarray:
    """The normal deviate with the same two-sided tail probability as
    t on ν degrees of freedom: the outlier limit is read on this scale, so that it means the same
    false-alarm rate (6e-5 per residual at 4σ) whatever the number of positions.

    Parameters
    ----------
    t : ndarray
        Studentised residuals.
    nu : float
        Their degrees of freedom.

    Returns
    -------
    ndarray
        The normal deviates, like ``t``, capped at ±37.
    """
    from scipy import stats

    t = np.asarray(t, dtype=float)
    if not nu > 0:
        return np.full(t.shape, np.nan)
    with np.errstate(invalid="ignore"):
        tail = stats.t.sf(np.abs(t), nu)
        z = stats.norm.isf(np.maximum(tail, 1e-300))
    return np.where(np.isnan(t), np.nan, np.sign(t) * np.minimum(z, 37.0))


def _p(p: float) -> str:
    return f"p = {p:.1e}" if p > 1e-300 else "p < 1e-300"


def _axis_words(f: np.ndarray) -> str:
    k = int(np.argmax(np.abs(f)))
    return _AXIS_WORDS[(k, int(np.sign(f[k])))]


@functools.cache
def _matrix(code: str) -> np.ndarray:
    m = position_matrix(code)
    m.setflags(write=False)
    return m


@functools.cache
def _first_code_by_up_axis() -> dict[tuple[int, ...], str]:
    out: dict[tuple[int, ...], str] = {}
    for c in all_right_handed():
        out.setdefault(tuple(int(round(v)) for v in specific_force(c)), c)
    return out


def _code_for(f: np.ndarray, codes: tuple[str, ...]) -> str:
    """A code with specific force f: the scheme's own first, else the first right-handed."""
    key = tuple(int(round(v)) for v in f)
    for c in codes:
        if tuple(int(round(v)) for v in _matrix(c)[2]) == key:
            return c
    return _first_code_by_up_axis()[key]


def _variant(scheme: Scheme, codes: tuple[str, ...]) -> Scheme | None:
    """The scheme with its positions replaced by ``codes`` (None if not of full rank); built
    from the position matrices directly (cheaper than :func:`build_scheme`).
    """
    from dataclasses import replace

    C = np.stack([_matrix(c) for c in codes])
    A = np.column_stack([np.ones(len(codes)), C[:, 2, :]])
    AtA = A.T @ A
    if np.linalg.matrix_rank(AtA) < 4:
        return None
    AtA_inv = np.linalg.inv(AtA)
    return replace(scheme, codes=codes, C=C, U=C[:, 2, :], A=A, H=AtA_inv @ A.T, AtA_inv=AtA_inv)


def _fit_codes(
    scheme: Scheme, codes: tuple[str, ...], Y: np.ndarray, joint: bool, with_t: bool = True
) -> tuple[float, float]:
    """(residual sum of squares, largest |studentised residual| as a normal deviate) of one
    unit's outputs fitted with the scheme's positions replaced by ``codes`` (the tilt fitted
    too where ``joint``).
    """
    sch = _variant(scheme, codes)
    if sch is None:
        return np.inf, np.inf
    P = sch.n_positions
    if joint:
        fixed = Y - sch.A @ (sch.H @ Y)
        K = response_matrix(coefficients_from_M(sch.H @ Y))
        start = linear_tilt_start(sch, K, fixed[None])[0]
        _, _, _, res = _joint_fit(sch, Y, np.ones(3), start)
        dof = P - 4.0 - 2.0 / 3.0
    else:
        res = Y - sch.A @ (sch.H @ Y)
        dof = P - 4.0
    rss = float(np.sum(np.square(res)))
    if not with_t:
        return rss, np.nan
    s = np.sqrt(np.sum(np.square(res), axis=0) / dof)
    t = studentised(res[None], s[None], np.einsum("pq,qp->p", sch.A, sch.H), dof)[0]
    z = normal_equivalent(t, dof - 1.0)
    return rss, float(np.nanmax(np.abs(z)))


def _rss_of(scheme: Scheme, variants: list, Y: np.ndarray, joint: bool) -> list[float]:
    """The residual sum of squares of one unit's outputs under each variant of the scheme's
    codes (:func:`_fit_codes` without the studentised residuals), the joint fits of all the
    variants at once (:func:`joint_fit_batch`; a variant it leaves is fitted alone).
    """
    if not joint:
        return [_fit_codes(scheme, v, Y, joint, with_t=False)[0] for v in variants]
    out = [np.inf] * len(variants)
    plain: list[tuple[float, int, Scheme, np.ndarray]] = []
    for k, v in enumerate(variants):
        sch = _variant(scheme, v)
        if sch is not None:  # a variant without full rank keeps rss = inf
            fixed = Y - sch.A @ (sch.H @ Y)  # the fit without the tilt
            plain.append((float(np.sum(np.square(fixed))), k, sch, fixed))
    # The joint fit lowers a hypothesis's residuals by what two tilt angles explain, a wrong
    # orientation leaves errors of order 1 g: the hypotheses are ranked by their fit without
    # the tilt, and only the best JOINT_CANDIDATES get the joint fit (the others keep the
    # tilt-free sum, an upper bound of theirs).
    plain.sort(key=lambda t: t[0])
    for rss, k, _, _ in plain[JOINT_CANDIDATES:]:
        out[k] = rss
    schemes = [(k, sch) for _, k, sch, _ in plain[:JOINT_CANDIDATES]]
    if not schemes:
        return out
    starts = [
        linear_tilt_start(sch, response_matrix(coefficients_from_M(sch.H @ Y)), fixed[None])[0]
        for _, _, sch, fixed in plain[:JOINT_CANDIDATES]
    ]
    C = np.stack([sch.C for _, sch in schemes])
    Ys = np.broadcast_to(Y, (len(schemes),) + Y.shape)
    _, _, _, res, ok = joint_fit_batch(C, np.ascontiguousarray(Ys), np.array(starts), True)
    for j, (k, _) in enumerate(schemes):
        if ok[j]:
            out[k] = float(np.sum(np.square(res[j])))
        else:
            out[k] = _fit_codes(scheme, variants[k], Y, joint, with_t=False)[0]
    return out


def orientation_search(
    scheme: Scheme, Y: np.ndarray, flagged: list[int], limit: float, joint: bool = False
) -> Finding | None:
    """The orientation (or exchange of two positions) that explains
    flagged outliers.

    Hypotheses: each flagged position set at each of the other up axes (represented by a code of
    the scheme with that up axis, else the first right-handed one), and each flagged position
    exchanged with any position of another up axis. The best is reported when it cuts the
    residual sum of squares 100-fold and leaves no outlier.

    Parameters
    ----------
    scheme : Scheme
        The scheme.
    Y : ndarray[P, 3]
        The unit's outputs [output units].
    flagged : list of int
        The outlying positions (indices).
    limit : float
        The outlier limit (normal-equivalent studentised residual).
    joint : bool
        Fit each hypothesis with the tilt (the joint fit), not at zero tilt.

    Returns
    -------
    Finding or None
        The best hypothesis in words with its numbers; None when none explains the outliers.
    """
    P = scheme.n_positions
    codes = tuple(scheme.codes)
    rss0, _ = _fit_codes(scheme, codes, Y, joint, with_t=False)
    ups = [np.array(v, dtype=float) for v in np.vstack([np.eye(3), -np.eye(3)])]
    hypotheses: list[tuple[tuple[str, ...], str]] = []
    for p in flagged:
        for f in ups:
            if np.allclose(f, scheme.U[p]):
                continue
            code = _code_for(f, codes)
            msg = (
                f"position {p + 1} ({codes[p]}, {_axis_words(scheme.U[p])}) looks like {code} "
                f"({_axis_words(f)}), not {codes[p]}: its outputs fit that orientation "
                "(orientations with the same up axis give the same outputs on a level table); "
                "check how the position was set"
            )
            hypotheses.append((codes[:p] + (code,) + codes[p + 1 :], msg))
    pairs = set()
    for a in flagged:
        for b in range(P):
            if b == a or np.allclose(scheme.U[a], scheme.U[b]):
                continue
            lo, hi = sorted((a, b))
            if (lo, hi) in pairs:
                continue
            pairs.add((lo, hi))
            swapped = list(codes)
            swapped[lo], swapped[hi] = codes[hi], codes[lo]
            msg = (
                f"positions {lo + 1} ({codes[lo]}) and {hi + 1} ({codes[hi]}) look exchanged: "
                "their outputs fit the other's orientation; check the order of the file or of "
                "the run"
            )
            hypotheses.append((tuple(swapped), msg))
    best = None
    for (hyp, msg), rss in zip(hypotheses, _rss_of(scheme, [h for h, _ in hypotheses], Y, joint),
                               strict=True):  # fmt: skip
        if best is None or rss < best[0]:
            best = (rss, hyp, msg)
    if best is None or not best[0] < rss0 / 100.0:
        return None
    if _fit_codes(scheme, best[1], Y, joint)[1] > limit:
        return None
    return Finding("orientation", "warning", best[2])


@dataclass(frozen=True)
class LevelTests:
    """The residual-level tests of a batch, computed once for all units (arrays [U, 3]):
    χ² of s against the noise model's σ and F of s² against the within-position variance,
    with their upper-tail p-values (nan where a test does not apply).

    Attributes
    ----------
    chi2 : ndarray[U, 3]
        ν s²/σ² against the noise model.
    chi2_p : ndarray[U, 3]
        Its upper-tail p-value.
    F : ndarray[U, 3]
        s² over the positions' mean se² (between/within).
    F_p : ndarray[U, 3]
        Its upper-tail p-value.
    """

    chi2: np.ndarray
    chi2_p: np.ndarray
    F: np.ndarray
    F_p: np.ndarray


def level_tests(s: np.ndarray, dof: float, sigma_model: float, ses, se_dofs) -> LevelTests:
    """The residual level's tests: each accelerometer's residual standard
    deviation against the noise model (χ²) and, where the positions' standard errors are given,
    against them.

    Parameters
    ----------
    s : ndarray[U, 3]
        Residual standard deviations [output units].
    dof : float
        Their degrees of freedom.
    sigma_model : float
        The noise model's σ per position [output units].
    ses : ndarray or None
        The positions' standard errors of the mean from the station [output units].
    se_dofs : ndarray or None
        Their degrees of freedom.

    Returns
    -------
    LevelTests
        Per unit and accelerometer: χ² = ν s²/σ² and its p-value, and F = s² / (mean se²) and
        its p-value (NaN where not applicable).
    """
    from scipy import stats

    nan = np.full(s.shape, np.nan)
    chi2, chi2_p, F, F_p = nan, nan, nan, nan
    if sigma_model > 0 and dof > 0:
        chi2 = dof * np.square(s) / sigma_model**2
        chi2_p = stats.chi2.sf(chi2, dof)
    if ses is not None and dof > 0:
        within = np.mean(np.square(ses), axis=1)  # [U, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            F = np.where(within > 0, np.square(s) / within, np.nan)
        d2 = np.sum(se_dofs, axis=1)[:, None]  # [U, 1]
        F_p = stats.f.sf(F, dof, d2)
    return LevelTests(chi2, chi2_p, F, F_p)


def _checks(
    scheme: Scheme,
    Y: np.ndarray,
    t: np.ndarray,
    z: np.ndarray,
    s: np.ndarray,
    dof: float,
    sigma_model: float,
    level: LevelTests,
    u: int,
    limit: float,
    joint: bool = False,
    p_invalid: float = 0.0,
    search: bool = True,
) -> list[Finding]:
    """Findings of unit ``u`` (t, z: its studentised residuals [P, 3] and their normal
    equivalents; s [3]; ``level`` the batch's level tests). A level test is reported below
    :data:`CHECK_P`, or below ``p_invalid`` (``checks.p_invalid``) where that is larger.
    ``search``: look for the orientation or exchanged pair that explains a flagged position
    (the search fits the linear model: off where IEEE 1293 terms are fitted).
    """
    check_p = max(CHECK_P, p_invalid)
    out: list[Finding] = []
    if dof < 2:
        out.append(
            Finding(
                "info",
                "info",
                f"with {scheme.n_positions} positions the residuals have {dof} degree(s) of "
                "freedom per accelerometer: no outlier check is possible",
            )
        )
    flagged = []
    for p, i in zip(*np.nonzero(np.abs(z) > limit), strict=True):
        out.append(
            Finding(
                "outlier",
                "warning",
                f"position {p + 1} ({scheme.codes[p]}), accelerometer {AXES[i]}: "
                f"studentised residual {t[p, i]:+.1f} (t on {dof - 1:.3g} degrees of "
                f"freedom, as improbable as {abs(z[p, i]):.1f}σ of a normal "
                f"distribution; limit {limit:g}σ)",
                int(p) + 1,
                AXES[i],
            )
        )
        if p not in flagged:
            flagged.append(int(p))
    for i in np.flatnonzero(level.chi2_p[u] < check_p):
        out.append(
            Finding(
                "noise-level",
                "warning",
                f"accelerometer {AXES[i]}: residual standard deviation {s[i]:.3g} is "
                f"{s[i] / sigma_model:.1f}× the noise model's {sigma_model:.3g} (χ² = "
                f"{level.chi2[u, i]:.4g} on {dof:.3g} degrees of freedom, "
                f"{_p(level.chi2_p[u, i])}): an effect the noise model does not hold (outlier, "
                "position error, drift) or a noise model that is too optimistic",
                axis=AXES[i],
                p=float(level.chi2_p[u, i]),
            )
        )
    # Several wrong positions mask each other in the studentised residuals (each inflates the
    # others' deleted variance): a residual level far above the noise model also starts the
    # search, over every position.
    level_failed = any(f.kind == "noise-level" for f in out)
    candidates = flagged or (list(range(scheme.n_positions)) if level_failed else [])
    if candidates and search:
        found = orientation_search(scheme, Y, candidates, limit, joint)
        if found is not None:
            out.insert(0, found)  # the most useful finding first
    for i in np.flatnonzero(level.F_p[u] < check_p):
        F = level.F[u, i]
        out.append(
            Finding(
                "between-within",
                "warning",
                f"accelerometer {AXES[i]}: the scatter between positions (s = "
                f"{s[i]:.3g}) is {math.sqrt(F):.1f}× the standard error within them "
                f"(F = {F:.4g}, {_p(level.F_p[u, i])}): a systematic effect per position "
                "(tilt, position error, drift) that the per-position std does not see",
                axis=AXES[i],
                p=float(level.F_p[u, i]),
            )
        )
    return out


def drift_findings(
    est: Estimator, Y: np.ndarray, plain: np.ndarray, U: np.ndarray, form: str
) -> list[list[Finding]]:
    """``calibration.drift = estimate``: per unit and accelerometer, the
    linear bias drift of the fit with it, its standard uncertainty from that fit's residuals
    (Type A, P − Q degrees of freedom), its two-sided t-test against no drift, and how far
    correcting it moves the accelerometer's coefficients from the plain fit against their U: a
    warning where p < :data:`CHECK_P`, else an info line.

    Parameters
    ----------
    est : Estimator
        The estimator with the drift.
    Y : ndarray[U, P, 3]
        The outputs [output units].
    plain : ndarray[U, N0]
        The plain fit's parameters, config form.
    U : ndarray[U, N0]
        Their expanded uncertainties.
    form : {'output', 'normalised'}
        The config's form.

    Returns
    -------
    list of list of Finding
        Per unit, one per accelerometer.
    """
    from scipy import stats

    M = est.fit(Y)
    c = est.parameters(M)
    corrected = reported(est, c, form)
    res = Y - est.predict(M)
    dof = est.dof
    if dof < 1:
        note = Finding(
            "info",
            "info",
            f"calibration.drift = estimate: the {est.scheme.n_positions} positions leave no "
            "residual degrees of freedom with the drift; repeat a position to estimate it",
        )
        return [[note] for _ in range(len(Y))]
    s2 = np.sum(np.square(res), axis=1) / dof  # [U, 3]
    # the statistics of every unit and accelerometer at once; the loop only words them
    j = np.array([est.names.index(f"drift_{a}") for a in AXES])  # [3]
    q = est.row[j]
    ub = np.sqrt(s2 * est.DtD_inv[np.arange(3), q, q]) / np.abs(c[:, 3:6])  # [U, 3]
    d = corrected[:, j]
    with np.errstate(divide="ignore"):
        t = np.where(ub > 0, d / np.where(ub > 0, ub, 1.0), np.inf)
    p = 2.0 * stats.t.sf(np.abs(t), dof)
    shift = corrected[:, :12] - plain[:, :12]
    out: list[list[Finding]] = []
    for u in range(len(Y)):
        found = []
        for i, a in enumerate(AXES):
            moved = [
                f"{n} by {shift[u, m]:+.3g} ({abs(shift[u, m]) / U[u, m]:.2g} U)"
                for m, n in enumerate(COEFFICIENTS)
                if ACC[m] == i and U[u, m] > 0
            ]
            bad = p[u, i] < CHECK_P
            found.append(
                Finding(
                    "drift",
                    "warning" if bad else "info",
                    f"accelerometer {a}: bias drift {d[u, i]:+.3g} {DRIFT_UNIT} (u = "
                    f"{ub[u, i]:.2g}, t = {t[u, i]:+.2f} on {dof} degrees of freedom, "
                    f"{_p(float(p[u, i]))}); correcting it would move "
                    + ", ".join(moved)
                    + (" — calibrate with calibration.drift: correct" if bad else ""),
                    axis=a,
                    p=float(p[u, i]),
                )
            )
        out.append(found)
    return out


def _se_dof(d) -> np.ndarray:
    """Degrees of freedom of each position's standard error, ndarray[P]."""
    if getattr(d, "se_dof", None) is not None:
        return np.asarray(d.se_dof, dtype=float)
    return np.maximum(np.asarray(d.n, dtype=float) - 1.0, 1.0)


__all__ = [
    "CHECK_P",
    "RESIDUAL_KINDS",
    "drift_findings",
    "Finding",
    "level_tests",
    "LevelTests",
    "normal_equivalent",
    "orientation_search",
    "studentised",
]
