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
def _mark(x, lo, hi, row, n):  # pragma: no cover - compiled
    """``row[i] = lo <= x[i] <= hi`` (uint8) for i < n; returns how many are."""
    k = 0
    for i in range(n):
        v = x[i]
        ok = np.uint8((v >= lo) & (v <= hi))
        row[i] = ok
        k += ok
    return k


@numba.njit(cache=True, nogil=True)
def _joint(a, b, n):  # pragma: no cover - compiled
    """How many i < n have both flags a[i] and b[i]."""
    k = 0
    for i in range(n):
        k += a[i] & b[i]
    return k


@numba.njit(cache=True, nogil=True)
def _and_into(acc, row, n):  # pragma: no cover - compiled
    for i in range(n):
        acc[i] &= row[i]


@numba.njit(cache=True, nogil=True)
def post(
    est, true, scale, shift, first, last, limits, guarded, hist, err, mean, m2, counts, flags
):  # pragma: no cover - compiled; tested against the numpy path to the bit
    """The engine's post-estimate work on one block, in one
    compiled pass: errors, histogram, moments and the conformity counts (added to).

    ``limits`` rows: acceptance low/high, tolerance low/high, outer (T ± w) low/high. Counts
    rows: passed, good, good ∧ passed (the joint event), within tolerance, within T ± w (the
    last two only when ``guarded``); column c counts the samples where the event holds for every
    coefficient. ``flags`` rows 0-3 are those events for every coefficient so far (passed, good,
    within T, within T ± w), rows 4-5 one coefficient's event.

    Parameters
    ----------
    est : ndarray[c, n]
        Estimates.
    true : ndarray[c, n] or ndarray[c, 1]
        True values.
    scale, shift, first, last : ndarray[c]
        The histogram's bins per column.
    limits : ndarray[6, c]
        The limits above.
    guarded : bool
        Count the last two rows.
    hist : ndarray
        The histogram's counts (added to).
    err : ndarray[c, n]
        Filled with est − true.
    mean, m2 : ndarray[c]
        The block's mean and sum of squared deviations (filled).
    counts : ndarray[5, c + 1]
        Added to.
    flags : ndarray[6, n] of uint8
        Scratch.
    """
    ncol, n = est.shape
    fixed = true.shape[1] == 1
    flags[:4] = 1
    tmp = np.empty(n)
    idx = np.empty(n, np.intp)
    row, row_good = flags[4], flags[5]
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
        counts[0, c] += _mark(e_row, limits[0, c], limits[1, c], row, n)
        if fixed:  # one true value: good is the same flag for every sample
            row_good[:] = np.uint8((true[c, 0] >= limits[2, c]) & (true[c, 0] <= limits[3, c]))
            counts[1, c] += n * row_good[0]
        else:
            counts[1, c] += _mark(true[c], limits[2, c], limits[3, c], row_good, n)
        counts[2, c] += _joint(row, row_good, n)
        _and_into(flags[0], row, n)
        _and_into(flags[1], row_good, n)
        if guarded:  # the estimate within T (limits rows 2-3) and within T ± w (rows 4-5)
            for k in (3, 4):
                counts[k, c] += _mark(e_row, limits[2 * k - 4, c], limits[2 * k - 3, c], row, n)
                _and_into(flags[k - 1], row, n)
        mu = _sum(x, tmp, n) / n
        mean[c] = mu
        m2[c] = _sum_sq_dev(x, mu, tmp, n)
    counts[0, ncol] += _joint(flags[0], flags[0], n)
    counts[1, ncol] += _joint(flags[1], flags[1], n)
    counts[2, ncol] += _joint(flags[0], flags[1], n)
    if guarded:
        counts[3, ncol] += _joint(flags[2], flags[2], n)
        counts[4, ncol] += _joint(flags[3], flags[3], n)
