"""The compiled pass of :mod:`.kernel` (imports numba: load it only through that module).

Every floating-point operation here is the one :class:`~.stats.StreamingStats` and
``_ConformityCounter`` do in numpy, in the same order and without fast-math (no contraction
into fused multiply-adds, no reassociation), so the results are the same bits:

- the error ``est − true``;
- the histogram slot ``int(clip(err·scale + shift, first, last))`` (two roundings);
- the block mean ``tree_sum(err) / n`` and ``tree_sum((err − mean)²)``
  (:func:`~.stats.tree_sum`'s order of additions);
- the conformity flags, comparisons with the limits (inclusive).

The extremes are left to numpy (exact either way; numba's scalar min/max loop was 4× slower).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _tree_rest(t, m):  # pragma: no cover - compiled; tested against stats.tree_sum
    """tree_sum's levels after the first, on its first level's m values t[:m] (overwritten)."""
    while m > 1:
        h = m // 2
        for j in range(h):
            t[j] = t[j] + t[j + h]
        if m % 2:
            t[h - 1] = t[h - 1] + t[2 * h]
        m = h
    return t[0]


@numba.njit(cache=True, nogil=True)
def _sum(x, t, n):  # pragma: no cover - compiled
    """tree_sum of x[:n], the first level written into the scratch t."""
    if n == 1:
        return x[0]
    h = n // 2
    for j in range(h):
        t[j] = x[j] + x[j + h]
    if n % 2:
        t[h - 1] = t[h - 1] + x[2 * h]
    return _tree_rest(t, h)


@numba.njit(cache=True, nogil=True)
def _sum_sq_dev(x, mu, t, n):  # pragma: no cover - compiled
    """tree_sum of (x[:n] − mu)², the squares formed in the first level."""
    if n == 1:
        d = x[0] - mu
        return d * d
    h = n // 2
    for j in range(h):
        a = x[j] - mu
        b = x[j + h] - mu
        t[j] = a * a + b * b
    if n % 2:
        d = x[2 * h] - mu
        t[h - 1] = t[h - 1] + d * d
    return _tree_rest(t, h)


@numba.njit(cache=True, nogil=True)
def _within(x, lo, hi, flags, n):  # pragma: no cover - compiled
    """Count of x[:n] within [lo, hi]; ``flags[i] &= within``."""
    k = 0
    for i in range(n):
        v = x[i]
        ok = np.uint8((v >= lo) & (v <= hi))
        k += ok
        flags[i] &= ok
    return k


@numba.njit(cache=True, nogil=True)
def post(
    est, true, scale, shift, first, last, limits, guarded, hist, err, mean, m2, counts, flags
):  # pragma: no cover - compiled; tested against the numpy path to the bit
    """One block: errors ``err`` [c, n], histogram, moments ``mean``/``m2`` [c] and the
    conformity counts ``counts`` [5, c + 1] (added to), for estimates ``est`` [c, n] and true
    values ``true`` [c, n] or [c, 1].

    ``limits`` [6, c]: acceptance low/high, tolerance low/high, outer (T ± w) low/high;
    counts rows: passed, good, good ∧ passed, within tolerance, within T ± w (the last two
    only when ``guarded``); column c is the samples with every coefficient so. ``flags``
    [5, n] uint8 is scratch.
    """
    ncol, n = est.shape
    fixed = true.shape[1] == 1
    flags[:] = 1
    tmp = np.empty(n)
    idx = np.empty(n, np.intp)
    passed, good = flags[0], flags[1]
    for c in range(ncol):
        e_row, x = est[c], err[c]
        if fixed:
            tv = true[c, 0]
            for i in range(n):
                x[i] = e_row[i] - tv
        else:
            t_row = true[c]
            for i in range(n):
                x[i] = e_row[i] - t_row[i]
        s, sh, f, la = scale[c], shift[c], first[c], last[c]
        for i in range(n):
            v = x[i] * s
            v = v + sh
            idx[i] = np.intp(min(max(v, f), la))
        for i in range(n):
            hist[idx[i]] += 1
        k_pass = _within(e_row, limits[0, c], limits[1, c], passed, n)
        lo, hi = limits[2, c], limits[3, c]
        if fixed:
            tv = true[c, 0]
            if (tv >= lo) & (tv <= hi):
                k_good, k_gp = n, k_pass
            else:
                k_good, k_gp = 0, 0
                good[:] = 0
        else:
            k_good = _within(true[c], lo, hi, good, n)
            k_gp = 0
            t_row = true[c]
            for i in range(n):
                v, e = t_row[i], e_row[i]
                k_gp += ((v >= lo) & (v <= hi)) & ((e >= limits[0, c]) & (e <= limits[1, c]))
        counts[0, c] += k_pass
        counts[1, c] += k_good
        counts[2, c] += k_gp
        if guarded:
            counts[3, c] += _within(e_row, limits[2, c], limits[3, c], flags[3], n)
            counts[4, c] += _within(e_row, limits[4, c], limits[5, c], flags[4], n)
        mu = _sum(x, tmp, n) / n
        mean[c] = mu
        m2[c] = _sum_sq_dev(x, mu, tmp, n)
    a, b, ab, wt, wo = 0, 0, 0, 0, 0
    for i in range(n):
        a += passed[i]
        b += good[i]
        ab += passed[i] & good[i]
        wt += flags[3, i]
        wo += flags[4, i]
    counts[0, ncol] += a
    counts[1, ncol] += b
    counts[2, ncol] += ab
    if guarded:
        counts[3, ncol] += wt
        counts[4, ncol] += wo
