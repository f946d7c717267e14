"""The compiled pattern sums of :class:`.likelihood.SpikeSlabLikelihood` (imports numba: load
it only through :func:`.likelihood.resolve_kernel`).

For every tilt, accelerometer and change pattern: the 4 × 4 Cholesky factor of A + diag(1/var),
the forward solution, the pattern's Gaussian log term and, under the scale-free change prior,
the log expected slab density g(μ_j, P_jj) of each changed coefficient
(:class:`.slab.ExpectedDensity`, the table's bilinear interpolation and its closed-form limits).
The operations are numpy's in :mod:`.likelihood` and :mod:`.slab`, without fast-math, with
two economies that move results by a few units in the last place: the solves multiply by the
pivots' reciprocals, and the
special functions (log, exp, erf, asinh) are the C library's rather than numpy's and scipy's.
The two kernels agree to about 1e-14 relative (tested to 1e-12 on the terms,
tests/test_slab.py), not to the bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .slab import DL, DS, L_MAX, L_MIN, S_MAX

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_SQRT2 = math.sqrt(2.0)


@numba.njit(cache=True, nogil=True)
def _closed(x, rho):  # pragma: no cover - compiled; tested against slab
    """slab._log_h_closed_large_rho."""
    if x < 1e-8 * rho:
        return -_LOG_SQRT_2PI - math.log(rho)
    return math.log(0.5 * math.erf(x / (_SQRT2 * rho)) / x)


@numba.njit(cache=True, nogil=True)
def _log_h_at(x, s, lr, table):  # pragma: no cover - compiled
    """slab._log_h_at: the table's bilinear interpolation, or its limits off the grid."""
    ns, nl = table.shape
    fs = min(s * (1.0 / DS), ns - 1.000001)
    fl = min(max((lr - L_MIN) * (1.0 / DL), 0.0), nl - 1.000001)
    i = int(fs)
    j = int(fl)
    a = fs - i
    b = fl - j
    top = table[i, j] * (1.0 - b) + table[i, j + 1] * b
    bottom = table[i + 1, j] * (1.0 - b) + table[i + 1, j + 1] * b
    out = top * (1.0 - a) + bottom * a
    if lr < L_MIN:
        extra = -0.5 * x**2 - _LOG_SQRT_2PI + math.log(max(L_MIN - lr, 1e-300))
        hi, lo = (out, extra) if out >= extra else (extra, out)
        out = hi + math.log1p(math.exp(lo - hi))
    if lr > L_MAX or s > S_MAX:
        out = _closed(x, math.exp(lr))
    return out


@numba.njit(cache=True, nogil=True)
def _log_expected(mu, var, low, high, table, gl_t, gl_w):  # pragma: no cover - compiled
    """slab.log_expected_density of one element (the changes near the physical range)."""
    if abs(mu) > 0.1 * high:  # slab._log_expected_direct: Gauss-Legendre over ln σ
        la = math.log(low)
        lr = math.log(high)
        half, mid = 0.5 * (lr - la), 0.5 * (lr + la)
        nk = gl_t.shape[0]
        log_f = np.empty(nk)
        top = -math.inf
        for k in range(nk):
            v = math.exp(2.0 * (half * gl_t[k] + mid)) + var
            log_f[k] = -0.5 * mu**2 / v - 0.5 * math.log(v) - _LOG_SQRT_2PI
            top = max(top, log_f[k])
        total = 0.0
        for k in range(nk):
            total += math.exp(log_f[k] - top) * gl_w[k]
        return top + math.log(total * 0.5)
    sd = math.sqrt(var)
    x = abs(mu) / sd
    ha = _log_h_at(x, math.asinh(x), math.log(low / sd), table)
    rho_r = high / sd
    if rho_r <= 1e3:
        hr = _log_h_at(x, math.asinh(x), math.log(min(rho_r, 1e3)), table)
    else:
        hr = _closed(x, rho_r)
    e = math.exp(min(hr - ha, 0.0))
    out = ha + (math.log1p(-e) if e < 1.0 else -math.inf)
    return out - math.log(sd) - math.log(math.log(high / low))


@numba.njit(cache=True, nogil=True)
def terms(
    A,
    b,
    q,
    inv_var,
    logdet_sigma,
    const,
    flat,
    changed,
    log_low,
    log_high,
    norm,
    high,
    table,
    gl_t,
    gl_w,
    out,
    g,
):  # pragma: no cover - compiled; tested against the numpy path
    """The pattern sums of the
    spike-and-slab likelihood, compiled: fill ``out`` with log N_z(y_i | θ) and, if ``flat``,
    ``g`` with the log expected slab density of each (pattern, coefficient) pair, in the order
    of ``np.nonzero(changed)``. Changes beyond R/100 take the exact expected density
    (:func:`_log_expected`), as in :class:`.slab.ExpectedDensity`.

    Parameters
    ----------
    A : ndarray[n, 3, 4, 4]
        Per tilt and accelerometer, Jᵀ(LDᵀLD)J of the projection.
    b : ndarray[n, 3, 4]
        Jᵀ LDᵀ r.
    q : ndarray[n, 3]
        |r|².
    inv_var : ndarray[3, 16, 4]
        The patterns' prior precisions of the offsets.
    logdet_sigma : ndarray[3, 16]
        Their log-determinants.
    const : float
        The pattern-free constant.
    flat : bool
        The changed coefficients have the scale-free slab (their g filled).
    changed : ndarray[16, 4] of bool
        The patterns.
    log_low, log_high, norm, high : ndarray[3, 32]
        The pairs' slab scales and constants.
    table : ndarray
        The slab's tabulated log H.
    gl_t, gl_w : ndarray
        Its Gauss-Legendre rule.
    out : ndarray[n, 3, 16]
        Filled.
    g : ndarray[n, 3, 32]
        Filled where ``flat``.

    Returns
    -------
    int
        0.
    """
    n = A.shape[0]
    npat = inv_var.shape[1]
    any_changed = np.empty(npat, dtype=np.bool_)
    for z in range(npat):
        any_changed[z] = changed[z, 0] or changed[z, 1] or changed[z, 2] or changed[z, 3]
    L = np.empty((4, 4))
    r = np.empty(4)
    w = np.empty(4)
    x = np.empty(4)
    inv = np.empty((4, 4))
    for t in range(n):
        for i in range(3):
            p = 0  # the pair index: the patterns' changed coefficients in order
            for z in range(npat):
                # Cholesky of A + diag(inv_var) (likelihood.cholesky4's order)
                for jj in range(4):
                    s = A[t, i, jj, jj] + inv_var[i, z, jj]
                    for m in range(jj):
                        s = s - L[jj, m] * L[jj, m]
                    L[jj, jj] = math.sqrt(s)
                    r[jj] = 1.0 / L[jj, jj]
                    for ii in range(jj + 1, 4):
                        s = A[t, i, ii, jj]
                        for m in range(jj):
                            s = s - L[ii, m] * L[jj, m]
                        L[ii, jj] = s * r[jj]
                quad = 0.0
                for ii in range(4):
                    s = b[t, i, ii]
                    for m in range(ii):
                        s = s - L[ii, m] * w[m]
                    w[ii] = s * r[ii]
                    quad = quad + w[ii] * w[ii]
                logdet = 0.0
                for ii in range(4):
                    logdet = logdet + math.log(L[ii, ii])
                logdet = 2.0 * logdet
                out[t, i, z] = const - 0.5 * ((q[t, i] - quad) + logdet + logdet_sigma[i, z])
                if not flat or not any_changed[z]:
                    continue
                for ii in range(3, -1, -1):  # backward4: the flat-prior posterior mean
                    s = w[ii]
                    for m in range(ii + 1, 4):
                        s = s - L[m, ii] * x[m]
                    x[ii] = s * r[ii]
                for jj in range(4):  # L⁻¹ (inverse_diagonal4)
                    inv[jj, jj] = r[jj]
                    for ii in range(jj + 1, 4):
                        s = L[ii, jj] * inv[jj, jj]
                        for m in range(jj + 1, ii):
                            s = s + L[ii, m] * inv[m, jj]
                        inv[ii, jj] = -s * r[ii]
                for jc in range(4):
                    if not changed[z, jc]:
                        continue
                    var = 0.0
                    for ii in range(jc, 4):
                        var = var + inv[ii, jc] * inv[ii, jc]
                    mu = x[jc]
                    if abs(mu) > 1e-2 * high[i, p]:
                        g[t, i, p] = _log_expected(
                            mu, var, math.exp(log_low[i, p]), high[i, p], table, gl_t, gl_w
                        )
                    else:
                        log_sd = 0.5 * math.log(var)
                        xs = abs(mu) / math.sqrt(var)
                        ha = _log_h_at(xs, math.asinh(xs), log_low[i, p] - log_sd, table)
                        hr = -_LOG_SQRT_2PI - (log_high[i, p] - log_sd)
                        d = hr - ha
                        # log1p(−e^d) = −e^d to the last place for d < −40 (e^d < 5e-18)
                        if d < -40.0:
                            corr = 0.0 if d < -745.0 else -math.exp(d)
                        elif d < 0.0:
                            corr = math.log1p(-math.exp(d))
                        else:
                            corr = -math.inf
                        g[t, i, p] = ha + corr - log_sd - norm[i, p]
                    p += 1
    return 0
