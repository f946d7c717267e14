"""Distributions of the sampled inputs (tilt angles, coefficient spreads).

A registry (:data:`DISTRIBUTIONS`) maps the config's ``dist`` names to frozen classes. Every
``sample`` takes a :class:`numpy.random.Generator`; a :class:`Fixed` value draws nothing, so
it does not consume random numbers (the draw order of a block depends only on the config).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import special


@dataclass(frozen=True)
class Fixed:
    """A fixed value (a plain number in the config)."""

    value: float

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.full(n, self.value)

    is_fixed = True

    def scaled(self, k: float) -> Fixed:
        return replace(self, value=self.value * k)

    def describe(self) -> str:
        return f"{self.value:g}"


@dataclass(frozen=True)
class Normal:
    """Normal with ``mean`` and standard deviation ``sigma``."""

    mean: float
    sigma: float

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.normal(self.mean, self.sigma, n)

    is_fixed = False

    def scaled(self, k: float) -> Normal:
        return replace(self, mean=self.mean * k, sigma=self.sigma * abs(k))

    def describe(self) -> str:
        return f"normal(mean {self.mean:g}, sigma {self.sigma:g})"

    def logpdf(self, x):
        return -0.5 * ((x - self.mean) / self.sigma) ** 2 - np.log(self.sigma * np.sqrt(2 * np.pi))

    @property
    def std(self) -> float:
        return self.sigma

    @property
    def bounds(self) -> tuple[float, float]:
        return (-np.inf, np.inf)


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high]."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.low, self.high, n)

    is_fixed = False

    def scaled(self, k: float) -> Uniform:
        lo, hi = sorted((self.low * k, self.high * k))
        return replace(self, low=lo, high=hi)

    def describe(self) -> str:
        return f"uniform({self.low:g}, {self.high:g})"

    def logpdf(self, x):
        inside = (x >= self.low) & (x <= self.high)
        return np.where(inside, -np.log(self.high - self.low), -np.inf)

    @property
    def std(self) -> float:
        return (self.high - self.low) / np.sqrt(12.0)

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.low, self.high)


@dataclass(frozen=True)
class TruncNormal:
    """Normal(mean, sigma) truncated to [low, high], drawn by inverting the CDF."""

    mean: float
    sigma: float
    low: float
    high: float

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        a = special.ndtr((self.low - self.mean) / self.sigma)
        b = special.ndtr((self.high - self.mean) / self.sigma)
        u = a + (b - a) * rng.random(n)
        x = self.mean + self.sigma * special.ndtri(u)
        return np.clip(x, self.low, self.high)

    is_fixed = False

    def scaled(self, k: float) -> TruncNormal:
        lo, hi = sorted((self.low * k, self.high * k))
        return replace(self, mean=self.mean * k, sigma=self.sigma * abs(k), low=lo, high=hi)

    def describe(self) -> str:
        return (
            f"truncated normal(mean {self.mean:g}, sigma {self.sigma:g}, "
            f"[{self.low:g}, {self.high:g}])"
        )


Distribution = Fixed | Normal | Uniform | TruncNormal

DISTRIBUTIONS: dict[str, type] = {
    "fixed": Fixed,
    "normal": Normal,
    "uniform": Uniform,
    "truncnormal": TruncNormal,
}
