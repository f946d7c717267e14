"""The tilt in the calibration fit (level convention): which angles a scheme identifies from
the raw outputs (first order), the linear start, and the joint fit of the coefficients with
alpha and beta, per unit (scipy ``least_squares``) and batched over units (variable projection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...physics.model import (
    coefficients_from_M,
    response_matrix,
    specific_forces,
)
from ...physics.positions import E_UP
from ...physics.rotations import rotation_soa
from ...physics.schemes import Scheme
from .terms import ACC, COLUMN

ARCSEC = math.pi / 648000.0
#: An angle is identified when at least this fraction of its first-order effect on the
#: outputs lies outside the span of the design matrix (what the coefficients can absorb).
IDENTIFIED_FRACTION = 0.05
#: Bound of the jointly fitted tilt angles [arcsec].
TILT_BOUND = 7200.0


@dataclass(frozen=True)
class Identifiability:
    """Whether the scheme identifies each free tilt angle from the raw outputs (first order).

    ``fraction[a]`` is the part of angle a's effect on the outputs outside the span of the
    design matrix (1: all of it is seen in the residuals, 0: it is absorbed by the
    coefficients); ``identified`` needs every free angle above :data:`IDENTIFIED_FRACTION`.

    Attributes
    ----------
    identified : bool
        Every free angle is identified.
    fraction : dict[str, float]
        Per angle, the part of its effect outside the design's span.
    reason : str
        In words.
    """

    identified: bool
    fraction: dict[str, float]
    reason: str


def _level_forces(scheme: Scheme, theta_arcsec) -> np.ndarray:
    a, b = theta_arcsec
    R = rotation_soa(a * ARCSEC, b * ARCSEC, 0.0)
    return specific_forces(scheme, R, "level")  # [P, 3]


def _tilt_effect(scheme: Scheme, K: np.ndarray, theta=(0.0, 0.0), h: float = 1.0) -> np.ndarray:
    """∂u[p, i]/∂θ_m per arcsec at θ, ndarray[2, P, 3] (central differences, h arcsec)."""
    out = np.empty((2, scheme.n_positions, 3))
    for m in range(2):
        tp, tm = list(theta), list(theta)
        tp[m] += h
        tm[m] -= h
        df = (_level_forces(scheme, tp) - _level_forces(scheme, tm)) / (2 * h)
        out[m] = df @ K.T
    return out


def identifiability(scheme: Scheme, convention: str, K: np.ndarray) -> Identifiability:
    """Whether a scheme's raw outputs identify the free tilt angles, at
    first order.

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme.
    convention : {'body', 'level'}
        The tilt convention.
    K : ndarray[3, 3]
        The unit's response matrix [output/g] (its nominal one).

    Returns
    -------
    Identifiability
        Per free angle the part of its effect on the outputs outside the design matrix's span,
        and whether every free angle is identified.
    """
    if convention != "level":
        return Identifiability(
            False,
            {},
            "in the body convention the tilt rotates the specific force the same way in every "
            "position, so its whole effect is a change of the response matrix (K̂ = K Rᵀ): it "
            "cannot be told from a mounting misalignment by any scheme",
        )
    D = _tilt_effect(scheme, K)  # [2, P, 3]
    resid = D - np.einsum("pq,mqi->mpi", scheme.A, np.einsum("qp,mpi->mqi", scheme.H, D))
    frac = {}
    for m, name in enumerate(("alpha", "beta")):
        total = np.linalg.norm(D[m])
        frac[name] = float(np.linalg.norm(resid[m]) / total) if total > 0 else 0.0
    # Both angles together: the residual signatures must not be collinear.
    S = resid.reshape(2, -1)
    sv = np.linalg.svd(S, compute_uv=False)
    scale = max(float(np.linalg.norm(D.reshape(2, -1), axis=1).max()), 1e-300)
    joint = float(sv[-1] / scale)
    ok = min(frac.values()) >= IDENTIFIED_FRACTION and joint >= IDENTIFIED_FRACTION
    if ok:
        reason = (
            f"scheme {scheme.name}: {100 * frac['alpha']:.0f} % of α's and "
            f"{100 * frac['beta']:.0f} % of β's first-order effect on the outputs lies outside "
            "what the coefficients can absorb; γ (azimuth) only turns the tilt direction and is "
            "fixed at 0"
        )
    else:
        low = [n for n, f in frac.items() if f < IDENTIFIED_FRACTION]
        which = " and ".join({"alpha": "α", "beta": "β"}[n] for n in low) or "α and β together"
        reason = (
            f"scheme {scheme.name} does not identify {which}: "
            + ", ".join(f"{100 * f:.2g} % of {n}'s" for n, f in frac.items())
            + " first-order effect on the outputs lies outside the span of the design matrix; "
            "the rest is exactly a bias or misalignment change, so the data cannot tell the "
            "tilt from a change of the unit (use twelve-90, twentyfour or a heading-diverse "
            "custom scheme)"
        )
    return Identifiability(ok, frac, reason)


def linear_tilt_start(scheme: Scheme, K: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """The first-order tilt of each unit from its fixed-tilt residuals:
    the least-squares fit of the residuals by the tilt's residual signatures (the joint fit's
    starting point), within the fit's bounds.

    Parameters
    ----------
    scheme : Scheme
        The scheme.
    K : ndarray[3, 3]
        The nominal response [output/g].
    residuals : ndarray[U, P, 3]
        The fixed-tilt fit's residuals [output units].

    Returns
    -------
    ndarray[U, 2]
        (α, β) [arcsec].
    """
    D = _tilt_effect(scheme, K)  # [2, P, 3]
    Dr = D - np.einsum("pq,mqi->mpi", scheme.A, np.einsum("qp,mpi->mqi", scheme.H, D))
    G = Dr.reshape(2, -1)
    theta = np.linalg.solve(G @ G.T, G @ residuals.reshape(len(residuals), -1).T).T
    return np.clip(theta, -0.99 * TILT_BOUND, 0.99 * TILT_BOUND)


def _joint_fit(scheme: Scheme, Y: np.ndarray, s: np.ndarray, x0=None):
    """Coefficients (output form) and tilt (α, β arcsec) fitted together to one unit's outputs.

    Returns (c_out[12], theta[2], cov_full[14, 14] with weights 1/s_i², residuals[P, 3]).
    """
    from scipy import optimize

    P = scheme.n_positions
    w = 1.0 / s

    def design(theta):
        return np.column_stack([np.ones(P), _level_forces(scheme, theta)])

    def fun(theta):
        A = design(theta)
        M = np.linalg.solve(A.T @ A, A.T @ Y)
        return ((Y - A @ M) * w).ravel()

    x0 = np.zeros(2) if x0 is None else np.asarray(x0, dtype=float)
    # Levenberg-Marquardt from the linear start (2 evaluations of the residuals on a clean
    # unit); where it leaves ±2° (the tilt prior's default range) — a gross outlier — the fit
    # is redone bounded, so it cannot wander to a meaningless solution (the checks name it).
    sol = optimize.least_squares(fun, x0, x_scale=10.0, method="lm", xtol=1e-10)
    if not np.all(np.abs(sol.x) < TILT_BOUND):
        sol = optimize.least_squares(
            fun,
            np.clip(x0, -0.99 * TILT_BOUND, 0.99 * TILT_BOUND),
            x_scale=10.0,
            bounds=(-TILT_BOUND, TILT_BOUND),
            xtol=1e-12,
        )
    theta = sol.x
    A = design(theta)
    M, *_ = np.linalg.lstsq(A, Y, rcond=None)
    c = coefficients_from_M(M)
    # Weighted Jacobian of the outputs in (c[12], θ[2]); rows (p, i).
    Jm = np.zeros((P, 3, 14))
    for j in range(12):
        Jm[:, ACC[j], j] = A[:, COLUMN[j]]
    D = _tilt_effect(scheme, response_matrix(c), theta)  # [2, P, 3]
    Jm[:, :, 12] = D[0]
    Jm[:, :, 13] = D[1]
    Jw = (Jm * w[None, :, None]).reshape(3 * P, 14)
    cov = np.linalg.inv(Jw.T @ Jw)
    return c, theta, cov, Y - A @ M


def _forces_batch(C: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The level-convention specific forces at each unit's tilt θ[U, 2] (arcsec), [U, P, 3]:
    f_p = C_pᵀ w with w = Rᵀ e_U (:mod:`mcal.physics.model`), for the position matrices
    ``C`` of one scheme [P, 3, 3] or of one scheme per unit [U, P, 3, 3].
    """
    R = rotation_soa(theta[:, 0] * ARCSEC, theta[:, 1] * ARCSEC, 0.0)  # [3, 3, U]
    w = np.tensordot(E_UP, R, axes=(0, 0))  # [3, U]
    if C.ndim == 3:
        return np.einsum("plj,lu->upj", C, w)
    return np.einsum("uplj,lu->upj", C, w)


def _dforces_batch(C: np.ndarray, theta: np.ndarray, h: float = 1.0) -> np.ndarray:
    """∂f/∂θ_m per arcsec at each unit's θ, [2, U, P, 3] (central differences, h arcsec —
    the same differences as :func:`_tilt_effect`).
    """
    out = np.empty((2, len(theta), C.shape[-3], 3))
    for m in range(2):
        e = np.zeros(2)
        e[m] = h
        out[m] = (_forces_batch(C, theta + e) - _forces_batch(C, theta - e)) / (2 * h)
    return out


def _project(C: np.ndarray, theta: np.ndarray, Y: np.ndarray):
    """Variable projection at θ[U, 2]: the design A[U, P, 4], AᵀA, the coefficients M[U, 4, 3]
    that are linear given the tilt, and the residuals Y − A M.
    """
    F = _forces_batch(C, theta)
    A = np.concatenate([np.ones(F.shape[:2] + (1,)), F], axis=2)
    AtA = np.einsum("upq,upr->uqr", A, A)
    M = np.linalg.solve(AtA, np.einsum("upq,upi->uqi", A, Y))
    return A, AtA, M, Y - np.einsum("upq,uqi->upi", A, M)


#: The batched joint fit stops a unit when its step is below this × (|θ| + 1 arcsec).
JOINT_XTOL = 1e-10
#: Iterations before a unit that has not converged is handed to the per-unit fit.
JOINT_MAX_ITER = 60
#: Hypotheses of the exchanged-position search that get the joint fit (the best by the fit
#: without the tilt).
JOINT_CANDIDATES = 8
#: Units per batch of the joint fit (bounds its memory: about 30 kB a unit at 24 positions).
JOINT_CHUNK = 4096


def joint_fit_batch(C: np.ndarray, Y: np.ndarray, x0: np.ndarray, bounded: bool = False):
    """The joint fit of the coefficients and the tilt for every unit at
    once: a Levenberg-Marquardt iteration in the tilt alone, with the coefficients projected out
    (variable projection: they are linear given θ). The Jacobian of the projected residuals is
    Kaufman's, −P⊥ (∂A/∂θ) M; its gradient Jᵀr equals the exact one (the dropped term lies in
    A's range, orthogonal to r), so the minimum is the same as the per-unit fit's.

    Parameters
    ----------
    C : ndarray[P, 3, 3] or ndarray[U, P, 3, 3]
        The position matrices of the scheme (``Scheme.C``), or of one scheme per unit (the
        exchanged-position search fits each hypothesis so).
    Y : ndarray[U, P, 3]
        The outputs [output units].
    x0 : ndarray[U, 2]
        Starting tilts [arcsec].
    bounded : bool
        Keep every step within ±:data:`TILT_BOUND` and accept a unit whose cost no step within
        it lowers (for the exchanged-position search, which needs each hypothesis's residual
        sum of squares, not a tilt).

    Returns
    -------
    c_out : ndarray[U, 12]
        Output-form coefficients.
    theta : ndarray[U, 2]
        (α, β) [arcsec].
    cov : ndarray[U, 14, 14]
        Their covariance for unit weights.
    residuals : ndarray[U, P, 3]
        [output units].
    ok : ndarray[U] of bool
        False for a unit that does not converge within :data:`JOINT_MAX_ITER` steps or leaves
        the bound: it is left to the per-unit fit (scipy, bounded).

    References
    ----------
    Golub and Pereyra, Separable nonlinear least squares, Inverse Problems 19 (2003) R1-R26;
    Kaufman, BIT 15 (1975) 49-57.
    """
    n = len(Y)
    theta = np.array(x0, dtype=float, copy=True)
    A, AtA, M, r = _project(C, theta, Y)
    cost = np.einsum("upi,upi->u", r, r)
    lam = np.zeros(n)
    active = np.ones(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    for _ in range(JOINT_MAX_ITER):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        Ck = C if C.ndim == 3 else C[idx]
        dF = _dforces_batch(Ck, theta[idx])  # [2, k, P, 3]
        X = np.einsum("mkpj,kji->mkpi", dF, M[idx, 1:, :])  # (∂A/∂θ_m) M
        coef = np.linalg.solve(AtA[idx][None], np.einsum("kpq,mkpi->mkqi", A[idx], X))
        J = -(X - np.einsum("kpq,mkqi->mkpi", A[idx], coef)).reshape(2, idx.size, -1)
        JtJ = np.einsum("mkr,lkr->kml", J, J)
        Jtr = np.einsum("mkr,kr->km", J, r[idx].reshape(idx.size, -1))
        diag = np.diagonal(JtJ, axis1=1, axis2=2)[:, :, None] * np.eye(2)
        damp = JtJ + lam[idx, None, None] * diag
        step = -np.linalg.solve(damp, Jtr[:, :, None])[:, :, 0]
        trial = theta[idx] + step
        if bounded:
            trial = np.clip(trial, -TILT_BOUND, TILT_BOUND)
            step = trial - theta[idx]
        A2, AtA2, M2, r2 = _project(Ck, trial, Y[idx])
        cost2 = np.einsum("upi,upi->u", r2, r2)
        better = cost2 <= cost[idx]
        good = idx[better]
        theta[good], A[good], AtA[good], M[good], r[good] = (
            trial[better], A2[better], AtA2[better], M2[better], r2[better]
        )  # fmt: skip
        cost[good] = cost2[better]
        lam[good] = lam[good] * 0.1
        bad = idx[~better]
        lam[bad] = np.maximum(lam[bad] * 10.0, 1e-6)
        small = np.max(np.abs(step), axis=1) <= JOINT_XTOL * (np.max(np.abs(trial), axis=1) + 1.0)
        finished = idx[better & small]
        done[finished] = True
        active[finished] = False
        stuck = idx[lam[idx] > 1e12]  # no step lowers the cost any more
        active[stuck] = False
        if bounded:
            done[stuck] = True  # a minimum within the bound (at it, or too flat to move)
        else:  # the per-unit fit decides, as it does for a tilt beyond the bound
            active[idx[np.max(np.abs(theta[idx]), axis=1) >= TILT_BOUND]] = False
    ok = done if bounded else done & (np.max(np.abs(theta), axis=1) < TILT_BOUND)
    c = coefficients_from_M(np.moveaxis(M, 0, -1)).T  # [U, 12]
    # The weighted (unit) Jacobian of the outputs in (c[12], θ[2]) at the solution, as the
    # per-unit fit forms it: rows (p, i).
    P = Y.shape[1]
    Jm = np.zeros((n, P, 3, 14))
    for j in range(12):
        Jm[:, :, ACC[j], j] = A[:, :, COLUMN[j]]
    K = response_matrix(c.T)  # [3, 3, U]
    D = np.einsum("mupj,iju->mupi", _dforces_batch(C, theta), K)
    Jm[..., 12], Jm[..., 13] = D[0], D[1]
    Jw = Jm.reshape(n, 3 * P, 14)
    cov = np.linalg.inv(np.einsum("ura,urb->uab", Jw, Jw))
    return c, theta, cov, r, ok


__all__ = [
    "ARCSEC",
    "Identifiability",
    "identifiability",
    "IDENTIFIED_FRACTION",
    "JOINT_CANDIDATES",
    "JOINT_CHUNK",
    "joint_fit_batch",
    "JOINT_MAX_ITER",
    "JOINT_XTOL",
    "linear_tilt_start",
    "TILT_BOUND",
]
