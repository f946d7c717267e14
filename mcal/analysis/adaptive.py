"""Adaptive Monte Carlo (JCGM 101:2008 §7.9), generic and for campaigns.

The procedure (§7.9.4): run batches h = 1, 2, … of M model values; from each batch take the
estimate y (mean), the standard uncertainty u (standard deviation) and the endpoints of the
probabilistically symmetric coverage interval for p; after at least two batches compute the
standard deviation of the average of each of the four, ``s = sd(batch values)/√h``, and the
numerical tolerance δ of u from all h·M values written with ``n_dig`` significant digits
(:func:`mcal.analysis.budget.numerical_tolerance`); stop when 2s ≤ δ for all four and every
quantity, or when the cap of samples is reached (then said: ``decided_by = 'max_samples'``).

The final estimate and u are those of all h·M values (pooled moments, exact); the final
endpoints are the averages of the batch endpoints (their bias is O(1/M)).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..engine.simulate import BLOCK, simulate_arrays
from .budget import numerical_tolerance


def batch_size(p: float) -> int:
    """The batch size M of JCGM 101's adaptive procedure.

    Parameters
    ----------
    p : float
        The coverage probability, in (0, 1).

    Returns
    -------
    int
        M = max(⌈100/(1 − p)⌉, 10⁴).

    References
    ----------
    JCGM 101:2008 §7.9.4.
    """
    return max(math.ceil(100.0 / (1.0 - p)), 10_000)


@dataclass(frozen=True)
class AdaptiveResult:
    """The outcome of :func:`adaptive_monte_carlo` (arrays per quantity).

    Attributes
    ----------
    batches : int
        h, the batches run.
    batch_size : int
        M, samples per batch.
    y : ndarray[q]
        Each quantity's estimate (the mean of all samples).
    u : ndarray[q]
        Its standard uncertainty.
    low : ndarray[q]
        The probabilistically symmetric interval's lower ends.
    high : ndarray[q]
        Its upper ends.
    criteria : dict
        's_y', 's_u', 's_low', 's_high' (2s), 'delta'.
    decided_by : str
        'tolerance' or 'max_samples'.
    """

    batches: int
    batch_size: int
    y: np.ndarray
    u: np.ndarray
    low: np.ndarray
    high: np.ndarray
    criteria: dict = field(repr=False)  # 's_y', 's_u', 's_low', 's_high' (2s), 'delta'
    decided_by: str  # 'tolerance' or 'max_samples'

    @property
    def samples(self) -> int:
        """h·M."""
        return self.batches * self.batch_size


def adaptive_monte_carlo(
    batch: Callable[[int], np.ndarray],
    p: float = 0.95,
    n_dig: int = 2,
    max_samples: int = 10_000_000,
    m: int | None = None,
) -> AdaptiveResult:
    """JCGM 101 §7.9's adaptive Monte Carlo: batches until twice
    the standard deviation of the batch means of y, u and both interval endpoints is at most
    the numerical tolerance δ of u at ``n_dig`` significant digits.

    Parameters
    ----------
    batch : callable
        ``batch(h)`` returns the h-th batch of model values, ndarray[q, M] (q quantities;
        h = 0, 1, …, each from its own random stream).
    p : float
        Coverage probability of the probabilistically symmetric interval.
    n_dig : int
        Significant digits of u to be stable (JCGM 101 §7.9.2).
    max_samples : int
        Stop (``decided_by = 'max_samples'``) when h·M reaches it.
    m : int, optional
        Batch size; default :func:`batch_size`.

    Returns
    -------
    AdaptiveResult
        Per quantity: the estimate y, u, the interval endpoints, the stopping criteria and
        what decided the stop.

    References
    ----------
    JCGM 101:2008 §7.9.
    """
    m = batch_size(p) if m is None else int(m)
    lo_q, hi_q = 0.5 * (1.0 - p), 0.5 * (1.0 + p)
    ys, us, lows, highs = [], [], [], []
    count, mean, m2 = 0, None, None
    h = 0
    while True:
        x = np.atleast_2d(np.asarray(batch(h), dtype=float))
        k = x.shape[1]
        ys.append(x.mean(axis=1))
        us.append(x.std(axis=1, ddof=1))
        q = np.quantile(x, [lo_q, hi_q], axis=1)
        lows.append(q[0])
        highs.append(q[1])
        # pooled moments (Chan et al.): exact mean and variance of all values so far
        bm, bv = x.mean(axis=1), x.var(axis=1)
        if mean is None:
            count, mean, m2 = k, bm, bv * k
        else:
            n_new = count + k
            d = bm - mean
            mean = mean + d * k / n_new
            m2 = m2 + bv * k + d**2 * count * k / n_new
            count = n_new
        h += 1
        assert mean is not None and m2 is not None
        u_all = np.sqrt(m2 / (count - 1))
        if h < 2:
            if count >= max_samples:
                break
            continue
        delta = np.array([numerical_tolerance(float(v), n_dig) for v in u_all])
        s = {
            name: 2.0 * np.std(np.array(v), axis=0, ddof=1) / math.sqrt(h)
            for name, v in (("y", ys), ("u", us), ("low", lows), ("high", highs))
        }
        done = all(np.all(v <= delta) for v in s.values())
        if done or count + k > max_samples:
            criteria = {**{f"s_{key}": v for key, v in s.items()}, "delta": delta}
            return AdaptiveResult(
                batches=h,
                batch_size=m if k == m else k,
                y=mean,
                u=u_all,
                low=np.mean(lows, axis=0),
                high=np.mean(highs, axis=0),
                criteria=criteria,
                decided_by="tolerance" if done else "max_samples",
            )
    # one batch reached the cap: no criterion can be computed
    assert mean is not None and m2 is not None
    return AdaptiveResult(
        batches=h,
        batch_size=k,
        y=mean,
        u=np.sqrt(m2 / (count - 1)),
        low=np.mean(lows, axis=0),
        high=np.mean(highs, axis=0),
        criteria={},
        decided_by="max_samples",
    )


def campaign_samples(model, seed: int, stream: int, p: float, n_dig: int, max_samples: int):
    """``monte_carlo.samples: auto`` for one engine run: batches of one
    engine block (16384 ≥ M = 10⁴ samples) of the run's own stream, so that the h batches are
    exactly the first h·16384 samples of the run that follows. The quantities are each
    coefficient's estimation error.

    Parameters
    ----------
    model : SimulationModel
        The run's engine model.
    seed : int
        The campaign's seed.
    stream : int
        The run's stream (its index in the sweep).
    p : float
        Coverage probability.
    n_dig : int
        Significant digits (``monte_carlo.n_dig``).
    max_samples : int
        The largest sample count (``monte_carlo.max_samples``).

    Returns
    -------
    AdaptiveResult
        As :func:`adaptive_monte_carlo`; ``samples`` is the run's sample count.
    """

    def batch(h: int) -> np.ndarray:
        true, est = simulate_arrays(model, BLOCK, seed, stream, first_block=h)
        return est - true

    return adaptive_monte_carlo(batch, p=p, n_dig=n_dig, max_samples=max_samples, m=BLOCK)


__all__ = ["AdaptiveResult", "adaptive_monte_carlo", "batch_size", "campaign_samples"]
