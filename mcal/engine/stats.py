"""Summary statistics accumulated chunk by chunk, independent of the chunk size.

Samples arrive in *blocks* (the engine's random-stream units). For each block the count, mean
and sum of squared deviations are kept; they are merged at the end with the exact parallel
formula (Chan et al. 1979), so the result does not depend on how blocks were grouped into
chunks, and is free of the cancellation of ``E[x²] − E[x]²``. A block's sums are
:func:`tree_sum`'s, an order of additions written down here rather than numpy's internal one,
so that the optional compiled kernel (:mod:`.kernel`) reproduces them to the bit.

Quantiles: while fewer than :data:`PILOT` samples have been seen they are exact; beyond that a
histogram of :data:`N_BINS` bins per column is used, its range fixed by the first PILOT samples
(their span, widened by one span on each side) with under/overflow counted. The quantile is
interpolated linearly within its bin; the bin width is 3·span/N_BINS (≈ 0.011 σ for a normal
error) and the interpolation error within a bin is second order in it (≈ 1e-4 σ), below the
Monte Carlo standard error of a 2.5 % quantile (0.0009 σ at 10⁷ samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PILOT = 8192
N_BINS = 2048
QUANTILES = (0.025, 0.5, 0.975)


def tree_sum(x: np.ndarray) -> np.ndarray:
    """Row sums by pairwise halving, in this order: with m values left,
    ``t[j] = t[j] + t[j + h]`` for j < h = m // 2, then, m odd, ``t[h − 1] = t[h − 1] + t[2h]``;
    until one value is left. As accurate as numpy's pairwise sum (error O(log n) ulp), but each
    addition is specified, so :mod:`.kernel` gives the same bits.

    Parameters
    ----------
    x : ndarray[ncol, n]
        The values.

    Returns
    -------
    ndarray[ncol]
    """
    m = x.shape[1]
    if m == 1:
        return x[:, 0].copy()
    h = m // 2
    t = np.add(x[:, :h], x[:, h : 2 * h])
    if m % 2:
        t[:, h - 1] += x[:, 2 * h]
    m = h
    while m > 1:
        h = m // 2
        np.add(t[:, :h], t[:, h : 2 * h], out=t[:, :h])
        if m % 2:
            t[:, h - 1] += t[:, 2 * h]
        m = h
    return t[:, 0].copy()


def block_slices(block_sizes) -> list[slice]:
    """The column slices of consecutive blocks in a chunk.

    Parameters
    ----------
    block_sizes : sequence of int
        The blocks' sizes.

    Returns
    -------
    list of slice
    """
    ends = np.cumsum(np.asarray(block_sizes)).tolist()
    return [slice(a, b) for a, b in zip([0, *ends[:-1]], ends, strict=True)]


@dataclass(frozen=True)
class ColumnStats:
    """Statistics of ``ncol`` columns over ``n`` samples (arrays of shape ``[ncol]``).

    Attributes
    ----------
    n : int
        Samples.
    mean : ndarray[ncol]
        Means.
    std : ndarray[ncol]
        Standard deviations (ddof = 1).
    minimum : ndarray[ncol]
        Minima.
    maximum : ndarray[ncol]
        Maxima.
    max_abs : ndarray[ncol]
        Largest absolute values.
    quantiles : dict of float to ndarray[ncol]
        Quantiles by probability.
    quantile_method : str
        'exact' (every sample kept) or 'histogram (N bins)'.
    hist_lo : ndarray[ncol]
        The histogram's lower edges.
    hist_hi : ndarray[ncol]
        Its upper edges.
    hist_counts : ndarray[ncol, N_BINS + 2]
        Underflow, the bins, overflow.
    """

    n: int
    mean: np.ndarray
    std: np.ndarray
    minimum: np.ndarray
    maximum: np.ndarray
    max_abs: np.ndarray
    quantiles: dict[float, np.ndarray]
    quantile_method: str
    hist_lo: np.ndarray
    hist_hi: np.ndarray
    hist_counts: np.ndarray  # [ncol, N_BINS + 2]: underflow, bins, overflow


class StreamingStats:
    """Accumulate :class:`ColumnStats` of a stream,
    block by block (the result does not depend on how the blocks are grouped into chunks).

    Parameters
    ----------
    ncol : int
        The stream's columns (the coefficients).
    """

    def __init__(self, ncol: int):
        self.ncol = ncol
        self._counts: list[np.ndarray] = []
        self._means: list[np.ndarray] = []
        self._m2: list[np.ndarray] = []
        self._min = np.full(ncol, np.inf)
        self._max = np.full(ncol, -np.inf)
        self._pilot: list[np.ndarray] = []
        self._n_pilot = 0
        self._hist: np.ndarray | None = None  # None until the pilot has set the bins
        # The bins (set by _start_histogram from the pilot).
        self._lo: np.ndarray
        self._hi: np.ndarray
        self._scale: np.ndarray
        self._offsets = (np.arange(ncol) * (N_BINS + 2))[:, None]

    def __getstate__(self) -> dict:
        """The pickled state: an all-zero histogram as its shape and dtype. An engine task
        carries an empty accumulator (:meth:`empty_like`) to a worker: 5 kB instead of 200.
        """
        state = self.__dict__.copy()
        hist = state["_hist"]
        if hist is not None and not hist.any():
            state["_hist"] = ("zeros", hist.shape, hist.dtype.str)
        return state

    def __setstate__(self, state: dict) -> None:
        """The accumulator of :meth:`__getstate__`'s state (the zero histogram rebuilt)."""
        hist = state["_hist"]
        if isinstance(hist, tuple):
            state["_hist"] = np.zeros(hist[1], dtype=np.dtype(hist[2]))
        self.__dict__.update(state)

    @property
    def binned(self) -> bool:
        """Whether the pilot has set the histogram's bins (partials can then be merged)."""
        return self._hist is not None

    def empty_like(self) -> StreamingStats:
        """A fresh accumulator with this one's histogram bins (set by its pilot): partial
        statistics of later blocks, computed elsewhere, that :meth:`merge` adds exactly.
        """
        assert self._hist is not None, "the pilot has not set the bins yet"
        out = StreamingStats(self.ncol)
        out._n_pilot = self._n_pilot
        for name in ("_lo", "_hi", "_scale", "_shift", "_first", "_last"):
            setattr(out, name, getattr(self, name))
        out._hist = np.zeros_like(self._hist)
        return out

    def merge(self, other: StreamingStats) -> None:
        """Add the blocks of ``other`` (made by :meth:`empty_like`) after this one's: the
        per-block moments are kept in block order and the counts add, so the result equals
        one accumulator fed every block in order.
        """
        assert self._hist is not None and other._hist is not None
        self._counts.extend(other._counts)
        self._means.extend(other._means)
        self._m2.extend(other._m2)
        np.minimum(self._min, other._min, out=self._min)
        np.maximum(self._max, other._max, out=self._max)
        self._hist += other._hist

    def update(self, x: np.ndarray, block_sizes: np.ndarray) -> None:
        """Add samples ``x`` (ndarray[ncol, n]) made of consecutive blocks of the given sizes."""
        # Each block on its own, by the same operations whatever else is in the chunk: the
        # per-block numbers do not depend on the chunking.
        for cut in block_slices(block_sizes):
            self._update_block(x[:, cut])

    def _update_block(self, x: np.ndarray) -> None:
        n = x.shape[1]
        mean = tree_sum(x) / n
        lo, hi = x.min(axis=1), x.max(axis=1)
        buf = np.empty_like(x)
        self._quantile_update(x, lo, hi, buf)  # the histogram indices, then the deviations
        np.subtract(x, mean[:, None], out=buf)
        np.square(buf, out=buf)
        self.add_moments(n, mean, tree_sum(buf), lo, hi)

    def add_moments(
        self, n: int, mean: np.ndarray, m2: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> None:
        """Add one block's count, mean, sum of squared deviations and extremes ([ncol] each)
        — computed here or by :mod:`.kernel`, which also adds its values to :meth:`bins`'
        histogram.
        """
        self._counts.append(np.array([float(n)]))
        self._means.append(mean[:, None])
        self._m2.append(m2[:, None])
        np.minimum(self._min, lo, out=self._min)
        np.maximum(self._max, hi, out=self._max)

    def bins(self) -> tuple[np.ndarray, ...]:
        """(scale, shift, first, last, histogram) of :meth:`_bin`: a value x of column c goes
        to slot ``int(clip(x·scale[c] + shift[c], first[c], last[c]))`` of the flat histogram
        (two roundings: the product, then the sum). Only once the pilot has set the bins.
        """
        assert self._hist is not None, "the pilot has not set the bins yet"
        return self._scale, self._shift[:, 0], self._first[:, 0], self._last[:, 0], self._hist

    def _quantile_update(
        self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, scratch: np.ndarray
    ) -> None:
        if self._hist is None:
            take = min(PILOT - self._n_pilot, x.shape[1])
            self._pilot.append(np.array(x[:, :take]))
            self._n_pilot += take
            x, scratch = x[:, take:], scratch[:, take:]
            if self._n_pilot < PILOT:
                return
            self._start_histogram()
        if x.shape[1]:
            inside = bool(np.all(lo >= self._lo) and np.all(hi < self._hi))
            self._bin(x, inside, scratch)

    def _start_histogram(self) -> None:
        pilot = np.concatenate(self._pilot, axis=1)
        lo, hi = pilot.min(axis=1), pilot.max(axis=1)
        span = hi - lo
        # A constant pilot still gets a usable range around its value.
        span = np.where(span > 0, span, np.maximum(np.abs(lo), 1.0) * 1e-12)
        self._lo = lo - span
        self._hi = hi + span
        self._scale = N_BINS / (self._hi - self._lo)
        self._shift = (1.0 - self._lo * self._scale)[:, None] + self._offsets
        self._first = self._offsets.astype(float)
        self._last = self._first + N_BINS + 1
        self._hist = np.zeros(self.ncol * (N_BINS + 2), dtype=np.int64)
        self._bin(pilot)

    def _bin(self, x: np.ndarray, inside: bool = False, out: np.ndarray | None = None) -> None:
        """Add x to the histogram. ``inside``: every value is known to lie in the range;
        ``out``: a scratch array of x's shape for the indices.
        """
        # Index = column offset + 1 + floor((x − lo) · scale), computed as x·scale + shift;
        # everything is >= its column's offset so truncation is floor. Slot 0 of a column is
        # its underflow, slot N_BINS + 1 its overflow.
        idx = np.multiply(x, self._scale[:, None], out=out)
        idx += self._shift
        if not inside:
            np.clip(idx, self._first, self._last, out=idx)
        assert self._hist is not None
        self._hist += np.bincount(idx.astype(np.intp).ravel(), minlength=self._hist.size)

    def result(self) -> ColumnStats:
        """The streamed statistics of every column."""
        counts = np.concatenate(self._counts)[:, None]
        means = np.concatenate(self._means, axis=1).T
        m2 = np.concatenate(self._m2, axis=1).T
        n = counts.sum()
        mean = (counts * means).sum(axis=0) / n
        m2_total = m2.sum(axis=0) + (counts * (means - mean) ** 2).sum(axis=0)
        std = np.sqrt(m2_total / (n - 1)) if n > 1 else np.zeros(self.ncol)
        if self._hist is None:
            pilot = np.concatenate(self._pilot, axis=1)
            q = np.quantile(pilot, QUANTILES, axis=1)
            quantiles = {p: q[i] for i, p in enumerate(QUANTILES)}
            method = "exact"
            lo, hi = self._min.copy(), self._max.copy()
            hist = _histogram_of(pilot, lo, hi)
        else:
            hist = self._hist.reshape(self.ncol, N_BINS + 2)
            quantiles = {p: self._hist_quantile(hist, p) for p in QUANTILES}
            method = f"histogram ({N_BINS} bins)"
            lo, hi = self._lo, self._hi
        return ColumnStats(
            n=int(n),
            mean=mean,
            std=std,
            minimum=self._min.copy(),
            maximum=self._max.copy(),
            max_abs=np.maximum(np.abs(self._min), np.abs(self._max)),
            quantiles=quantiles,
            quantile_method=method,
            hist_lo=lo,
            hist_hi=hi,
            hist_counts=hist,
        )

    def _hist_quantile(self, hist: np.ndarray, p: float) -> np.ndarray:
        out = np.empty(self.ncol)
        for c in range(self.ncol):
            h = hist[c]
            n = h.sum()
            target = p * n
            cum = np.cumsum(h)
            k = int(np.searchsorted(cum, target, side="left"))
            if self._min[c] == self._max[c]:
                out[c] = self._min[c]
            elif k == 0 or k == N_BINS + 1:
                # The quantile lies outside the histogram's range: the extreme is the bound.
                out[c] = self._min[c] if k == 0 else self._max[c]
            else:
                below = cum[k - 1]
                frac = (target - below) / h[k] if h[k] else 0.0
                width = 1.0 / self._scale[c]
                out[c] = self._lo[c] + (k - 1 + frac) * width
        return np.clip(out, self._min, self._max)


def _histogram_of(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Histogram [ncol, N_BINS + 2] of a small sample over [lo, hi] (no under/overflow)."""
    ncol = x.shape[0]
    out = np.zeros((ncol, N_BINS + 2), dtype=np.int64)
    for c in range(ncol):
        if hi[c] > lo[c]:
            out[c, 1:-1] = np.histogram(x[c], bins=N_BINS, range=(lo[c], hi[c]))[0]
        else:
            out[c, 1] = x.shape[1]
    return out
