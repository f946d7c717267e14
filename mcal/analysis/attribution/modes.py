"""Where the tilt posterior's modes are.

The spike-and-slab prior makes the tilt posterior multimodal: a shift of two misalignments
can be a tilt, or the same shift explained by one changed coefficient and a smaller tilt —
one mode per way of explaining the data. A chain started from one Gauss-Newton point finds
one of them. :func:`pattern_candidates` lists a candidate tilt for every change pattern with
at most two changed coefficients (a Gauss-Newton solve of the data linearised in the tilt,
with that pattern's marginal covariance, refined at the candidate), so that each explanation
has a starting point; :func:`laplace_covariance` gives each mode a Gaussian width for the
importance proposal when the chain did not visit it.
"""

from __future__ import annotations

import itertools

import numpy as np

from .likelihood import SpikeSlabLikelihood
from .priors import PATTERNS

#: Step of the numerical derivatives of the predicted data in the tilt [arcsec].
H = 1.0
#: Gauss-Newton refinements of each candidate (the data are nearly linear in the tilt).
ITERATIONS = 3


def _pattern_index(bits) -> int:
    return int(np.flatnonzero((PATTERNS == np.asarray(bits, dtype=bool)).all(axis=1))[0])


def _global_patterns(max_changes: int) -> list[tuple[int, int, int]]:
    """Per-accelerometer pattern indices of every change pattern of the 12 coefficients with
    at most ``max_changes`` changed ones.
    """
    out: list[tuple[int, int, int]] = []
    for k in range(max_changes + 1):
        for changed in itertools.combinations(range(12), k):
            bits = np.zeros((3, 4), dtype=bool)
            for c in changed:
                bits[c // 4, c % 4] = True
            out.append((_pattern_index(bits[0]), _pattern_index(bits[1]), _pattern_index(bits[2])))
    return out


def _jacobian(lik: SpikeSlabLikelihood, theta: np.ndarray):
    """Predicted data D(θ) x_ref [K, 3, m] and its derivative in θ [K, 3, m, 3]."""
    K = len(theta)
    pts = np.repeat(theta, 4, axis=0) + np.tile(np.vstack([np.zeros(3), H * np.eye(3)]), (K, 1))
    D = lik.design(pts)  # [4K, m, 4]
    pred = np.einsum("nmk,ik->nim", D, lik.prior.x_ref).reshape(K, 4, 3, -1)
    base = pred[:, 0]
    J = np.moveaxis((pred[:, 1:] - base[:, None]) / H, 1, -1)  # [K, 3, m, 3]
    return base, J


def _marginal_precision(lik: SpikeSlabLikelihood) -> np.ndarray:
    """(G Σ_z Gᵀ + S)⁻¹ at zero tilt for every accelerometer and pattern, [3, 16, m, m]."""
    D = lik.design(np.zeros((1, 3)))[0]
    G = np.einsum("mk,ikl->iml", D, lik.prior.J)  # [3, m, 4]
    S = lik.obs.S if lik.obs.S.ndim == 2 else lik.obs.S[:, None]  # [m, m] or [3, 1, m, m]
    C = np.einsum("iml,izl,ipl->izmp", G, lik.prior.pattern_variance, G) + S
    return np.linalg.inv(C)


def pattern_candidates(
    liks: list[SpikeSlabLikelihood], free: list[int], max_changes: int = 2
) -> np.ndarray:
    """A candidate tilt for each change pattern of each unit with at
    most ``max_changes`` changed coefficients (the other units unchanged).

    Parameters
    ----------
    liks : list of SpikeSlabLikelihood
        The units sharing the tilt.
    free : list of int
        The free angles (0, 1, 2 for α, β, γ).
    max_changes : int
        The most changed coefficients per pattern.

    Returns
    -------
    ndarray[K, 3]
        The candidates [arcsec].
    """
    patterns = np.array(_global_patterns(max_changes))  # [P, 3]
    precs = [_marginal_precision(lk) for lk in liks]
    cands = []
    for u in range(len(liks)):
        # Unit u takes each pattern; the others stay unchanged (pattern 0).
        theta = np.zeros((len(patterns), 3))
        for _ in range(ITERATIONS):
            A = np.zeros((len(patterns), 3, 3))
            b = np.zeros((len(patterns), 3))
            for v, (lk, W) in enumerate(zip(liks, precs, strict=True)):
                base, J = _jacobian(lk, theta)  # [P, 3, m], [P, 3, m, 3]
                r = lk.obs.y[None] - base
                pat = patterns if v == u else np.zeros_like(patterns)
                Wp = W[np.arange(3)[None], pat]  # [P, 3, m, m]
                A += np.einsum("nimk,nimp,nipl->nkl", J, Wp, J)
                b += np.einsum("nimk,nimp,nip->nk", J, Wp, r)
            step = np.zeros_like(theta)
            Af = A[:, free][:, :, free]
            bf = b[:, free]
            for n in range(len(patterns)):
                step[n, free] = np.linalg.lstsq(Af[n], bf[n], rcond=1e-12)[0]
            theta = theta + step
            if np.max(np.abs(step)) < 1e-3:
                break
        cands.append(theta)
    return np.vstack(cands)


def distinct(points: np.ndarray, scores: np.ndarray, scale: np.ndarray, keep: int) -> list[int]:
    """Indices of up to ``keep`` points, best score first, each more than
    5 ``scale`` away (max over coordinates) from the points kept before it.

    Parameters
    ----------
    points : ndarray[n, d]
        The points.
    scores : ndarray[n]
        Their scores (higher is better).
    scale : ndarray[d]
        The coordinates' scales.
    keep : int
        The most points kept.

    Returns
    -------
    list of int
    """
    order = np.argsort(-scores)
    chosen: list[int] = []
    for i in order:
        if not np.isfinite(scores[i]):
            break
        if all(np.max(np.abs(points[i] - points[j]) / scale) > 5 for j in chosen):
            chosen.append(int(i))
        if len(chosen) == keep:
            break
    return chosen


def laplace_covariance(log_prob, x: np.ndarray, step: np.ndarray) -> np.ndarray | None:
    """The Laplace covariance −H⁻¹ from a central-difference Hessian
    of a log density (one vectorised call).

    Parameters
    ----------
    log_prob : callable
        The log density of points [n, d].
    x : ndarray[d]
        The point (a mode).
    step : ndarray[d]
        The differences' steps.

    Returns
    -------
    ndarray[d, d] or None
        None where the Hessian is not negative definite.
    """
    d = len(x)
    E = np.diag(step)
    pts = [x]
    for i in range(d):
        pts += [x + E[i], x - E[i]]
    for i, j in itertools.combinations(range(d), 2):
        pts += [x + E[i] + E[j], x + E[i] - E[j], x - E[i] + E[j], x - E[i] - E[j]]
    f = log_prob(np.array(pts))
    f0 = f[0]
    Hm = np.zeros((d, d))
    for i in range(d):
        Hm[i, i] = (f[1 + 2 * i] - 2 * f0 + f[2 + 2 * i]) / step[i] ** 2
    k = 1 + 2 * d
    for i, j in itertools.combinations(range(d), 2):
        pp, pm, mp, mm = f[k : k + 4]
        Hm[i, j] = Hm[j, i] = (pp - pm - mp + mm) / (4 * step[i] * step[j])
        k += 4
    if not np.all(np.isfinite(Hm)):
        return None
    w, V = np.linalg.eigh(-Hm)
    if np.any(w <= 0):
        return None
    return (V / w) @ V.T


__all__ = ["distinct", "laplace_covariance", "pattern_candidates"]
