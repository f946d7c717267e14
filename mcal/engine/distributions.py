"""Distributions of the sampled inputs (tilt angles, coefficient spreads): one registry.

:data:`DISTRIBUTIONS` maps the config's ``dist`` names to frozen classes. Each class is the
whole concept — adding a distribution is adding one class here:

- ``moments()``: expectation and standard deviation (the budget's GUM inputs);
  ``true_value(nominal)``: the true value of a coefficient whose spread about ``nominal`` it is,
  as a frozen :mod:`scipy.stats` distribution (a float where it has no width) — conformity's
  prior;
- the sampler ``sample(rng, n)`` (a :class:`numpy.random.Generator`; a :class:`Fixed` value
  draws nothing, so the draw order of a block depends only on the config), ``logpdf``,
  ``scaled`` (unit conversion), ``std``/``bounds`` where defined;
- ``Spec``: the pydantic model of its config mapping (``{dist: name, ...}``) with its checks
  and messages — the config schema builds its union from the registry;
- ``words(mapping, unit)``: how the reports describe a config mapping of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from pydantic import model_validator
from pydantic_core import PydanticCustomError
from scipy import special

from ..model.registry import Registry
from ..specbase import Finite, NonNegative, Positive, StrictModel


def _g(x) -> str:
    return f"{float(x):.6g}"


def _ordered(low, high, strict: bool, what: str):
    if (low >= high) if strict else (low > high):
        raise PydanticCustomError(
            "low_above_high",
            "low = {low} is " + ("not below" if strict else "above") + " high = {high}; " + what,
            {"low": low, "high": high},
        )


@dataclass(frozen=True)
class Fixed:
    """A fixed value (a plain number in the config).

    Attributes
    ----------
    value : float
        The value, in the quantity's own unit (an angle: rad, from the config's arcsec).
    """

    value: float

    class Spec(StrictModel):
        dist: Literal["fixed"]
        value: Finite

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.full(n, self.value)

    is_fixed = True

    def scaled(self, k: float) -> Fixed:
        return replace(self, value=self.value * k)

    def describe(self) -> str:
        return f"{self.value:g}"

    def moments(self) -> tuple[float, float]:
        return float(self.value), 0.0

    def true_value(self, nominal: float):
        return float(nominal + self.value)

    @staticmethod
    def words(v: dict, unit: str) -> str:
        return f"{_g(v['value'])} {unit} (fixed)"


@dataclass(frozen=True)
class Normal:
    """Normal with ``mean`` and standard deviation ``sigma``.

    Attributes
    ----------
    mean : float
        The mean, in the quantity's own unit (an angle: rad, from the config's arcsec).
    sigma : float
        The standard deviation, in the same unit.
    """

    mean: float
    sigma: float

    class Spec(StrictModel):
        dist: Literal["normal"]
        mean: Finite = 0.0
        sigma: NonNegative

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.normal(self.mean, self.sigma, n)

    is_fixed = False

    def scaled(self, k: float) -> Normal:
        return replace(self, mean=self.mean * k, sigma=self.sigma * abs(k))

    def describe(self) -> str:
        return f"normal(mean {self.mean:g}, sigma {self.sigma:g})"

    def moments(self) -> tuple[float, float]:
        return float(self.mean), float(self.sigma)

    def true_value(self, nominal: float):
        if self.sigma == 0:
            return float(nominal + self.mean)
        from scipy import stats  # not at import: a run without conformity needs none of it

        return stats.norm(nominal + self.mean, self.sigma)

    @staticmethod
    def words(v: dict, unit: str) -> str:
        return f"normal, mean {_g(v.get('mean', 0.0))}, σ {_g(v['sigma'])} {unit}"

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
    """Uniform on [low, high].

    Attributes
    ----------
    low : float
        The lower bound, in the quantity's own unit (an angle: rad, from the config's
        arcsec).
    high : float
        The upper bound.
    """

    low: float
    high: float

    class Spec(StrictModel):
        dist: Literal["uniform"]
        low: Finite
        high: Finite

        @model_validator(mode="after")
        def _check(self):
            _ordered(self.low, self.high, False, "low must be <= high")
            return self

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.low, self.high, n)

    is_fixed = False

    def scaled(self, k: float) -> Uniform:
        lo, hi = sorted((self.low * k, self.high * k))
        return replace(self, low=lo, high=hi)

    def describe(self) -> str:
        return f"uniform({self.low:g}, {self.high:g})"

    def moments(self) -> tuple[float, float]:
        return 0.5 * (self.low + self.high), (self.high - self.low) / math.sqrt(12.0)

    def true_value(self, nominal: float):
        if self.high == self.low:
            return float(nominal + self.low)
        from scipy import stats  # not at import (as Normal's)

        return stats.uniform(nominal + self.low, self.high - self.low)

    @staticmethod
    def words(v: dict, unit: str) -> str:
        return f"uniform on [{_g(v['low'])}, {_g(v['high'])}] {unit}"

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
    """Normal(mean, sigma) truncated to [low, high], drawn by inverting the CDF.

    Attributes
    ----------
    mean : float
        The untruncated mean, in the quantity's own unit (an angle: rad, from the config's
        arcsec).
    sigma : float
        The untruncated standard deviation.
    low : float
        The lower truncation point.
    high : float
        The upper truncation point.
    """

    mean: float
    sigma: float
    low: float
    high: float

    class Spec(StrictModel):
        dist: Literal["truncnormal"]
        mean: Finite = 0.0
        sigma: Positive
        low: Finite
        high: Finite

        @model_validator(mode="after")
        def _check(self):
            _ordered(self.low, self.high, True, "a truncated normal needs low < high")
            return self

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

    def _frozen(self, loc: float):
        from scipy import stats  # not at import (as Normal's)

        a, b = (self.low - self.mean) / self.sigma, (self.high - self.mean) / self.sigma
        return stats.truncnorm(a, b, loc=loc, scale=self.sigma)

    def moments(self) -> tuple[float, float]:
        m, v = self._frozen(self.mean).stats(moments="mv")
        return float(m), float(math.sqrt(v))

    def true_value(self, nominal: float):
        return self._frozen(nominal + self.mean)

    @staticmethod
    def words(v: dict, unit: str) -> str:
        return (
            f"truncated normal, mean {_g(v.get('mean', 0.0))}, σ {_g(v['sigma'])}, "
            f"on [{_g(v['low'])}, {_g(v['high'])}] {unit}"
        )


Distribution = Fixed | Normal | Uniform | TruncNormal

#: The registry: config name -> class (sampler, log-density, moments, true value, Spec, words).
#: A name registered twice is a :class:`~mcal.errors.RegistryError`.
DISTRIBUTIONS: Registry[type[Distribution]] = Registry(
    "distribution",
    [("fixed", Fixed), ("normal", Normal), ("uniform", Uniform), ("truncnormal", TruncNormal)],
)


def describe_config(v, unit: str) -> str:
    """A config value in words, from the
    distribution registry.

    Parameters
    ----------
    v : float or dict
        A number, or a distribution mapping (``{dist: normal, sigma: 5}``).
    unit : str
        Its unit.

    Returns
    -------
    str
        The distribution's words ('3 arcsec (fixed)' for a number, '0' for None).
    """
    if v is None:
        return "0"
    if isinstance(v, int | float):
        return f"{_g(v)} {unit} (fixed)"
    return DISTRIBUTIONS[v["dist"]].words(v, unit)


__all__ = ["DISTRIBUTIONS", "Distribution", "describe_config"]
