"""The noise of a time series from its Allan deviation (``mcal calibrate`` on a station's
time series, :mod:`.station`): the standard error of a position's mean, the pooled
overlapping Allan deviation of an accelerometer, and the noise terms read from it (IEEE Std
952 conventions), computed with allantools.
"""

from __future__ import annotations

import math

import numpy as np


def octave(n: int) -> int:
    """The largest power of two m with m ≤ n/8.

    Parameters
    ----------
    n : int
        Samples.

    Returns
    -------
    int
        m (the averaging time τ = m samples), at least 1.
    """
    m = 1
    while 2 * m <= n // 8:
        m *= 2
    return m


def allan_standard_error(x: np.ndarray, rate: float) -> float:
    """Standard error of the mean of one accelerometer's samples in
    one position, from the overlapping Allan deviation at the largest octave τ ≤ T/8, scaled to
    the duration T as white noise: ADEV(τ)·√(τ/T). For white noise this is std/√n; for
    correlated noise it is larger, as it should be.

    Parameters
    ----------
    x : ndarray
        The samples [output units], evenly spaced.
    rate : float
        Their sampling rate [Hz].

    Returns
    -------
    float
        The standard error of their mean [output units].

    References
    ----------
    IEEE Std 952 (Allan variance); allantools' oadev.
    """
    import allantools

    n = len(x)
    T = n / rate
    m = octave(n)
    taus, adev, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus=np.array([m / rate]))
    if len(adev) == 0 or not np.isfinite(adev[0]):
        return float(np.std(x, ddof=1) / math.sqrt(n))
    return float(adev[0] * math.sqrt(taus[0] / T))


#: IEEE Std 952's factor between the flicker floor of the Allan deviation and the bias
#: instability B: σ_min = √(2 ln 2 / π) B ≈ 0.664 B.
FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)


def pooled_adev(series: list[np.ndarray], rate: float) -> tuple[np.ndarray, np.ndarray]:
    """The overlapping Allan deviation of one accelerometer pooled over a
    unit's positions (each position's samples with their mean removed; the Allan variances
    averaged with the number of overlapping estimates of each as weights), at octave averaging
    times from one sample up to an eighth of the shortest position.

    Parameters
    ----------
    series : list of ndarray
        Each position's samples [output units].
    rate : float
        The sampling rate [Hz].

    Returns
    -------
    taus : ndarray
        Averaging times [s].
    adev : ndarray
        Allan deviation at each [output units].

    References
    ----------
    IEEE Std 952; allantools' oadev.
    """
    import allantools

    n_min = min(len(x) for x in series)
    m = 1
    ms = []
    while m <= max(n_min // 8, 1):
        ms.append(m)
        m *= 2
    taus = np.array(ms, dtype=float) / rate
    var = np.zeros(len(ms))
    weight = np.zeros(len(ms))
    for x in series:
        t, ad, err, ns = allantools.oadev(x - x.mean(), rate=rate, data_type="freq", taus=taus)
        for k, tau in enumerate(taus):
            j = np.flatnonzero(np.isclose(t, tau))
            if j.size:
                var[k] += ns[j[0]] * ad[j[0]] ** 2
                weight[k] += ns[j[0]]
    ok = weight > 0
    return taus[ok], np.sqrt(var[ok] / weight[ok])


def noise_terms(taus: np.ndarray, adev: np.ndarray) -> dict:
    """The noise read from an Allan deviation curve (IEEE Std 952
    conventions for an accelerometer's output): white noise N (σ = N/√τ, from the first
    averaging time), the bias instability B = σ_min / 0.664 at the curve's minimum, whose
    averaging time is the recommended dwell per position (averaging longer no longer lowers the
    noise), and the rate random walk K (σ = K √(τ/3), from the last point) where the curve rises
    again (None while it still falls: the record is too short to show it).

    Parameters
    ----------
    taus : ndarray
        Averaging times [s] (:func:`pooled_adev`).
    adev : ndarray
        Allan deviation [output units].

    Returns
    -------
    dict
        ``taus_s``, ``adev``, ``white`` [output units·√s], ``tau_min_s``, ``adev_min``,
        ``bias_instability`` [output units], ``rate_random_walk`` [output units/√s] and
        ``minimum_reached``.

    References
    ----------
    IEEE Std 952 (Allan variance analysis).
    """
    k = int(np.argmin(adev))
    rising = k < len(adev) - 1
    return {
        "taus_s": taus.tolist(),
        "adev": adev.tolist(),
        "white": float(adev[0] * math.sqrt(taus[0])),
        "tau_min_s": float(taus[k]),
        "adev_min": float(adev[k]),
        "bias_instability": float(adev[k] / FLICKER_FACTOR) if rising else None,
        "rate_random_walk": float(adev[-1] * math.sqrt(3.0 / taus[-1])) if rising else None,
        "minimum_reached": bool(rising),
    }


__all__ = ["FLICKER_FACTOR", "allan_standard_error", "noise_terms", "octave", "pooled_adev"]
