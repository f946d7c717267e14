"""The priors of attribution (DESIGN §2.8): the table's tilt and what changed in the unit.

Tilt — a mixture of *within spec* and *beyond spec*
    Over the free angles (α, β, γ in the body convention; α, β in the level convention, where
    γ only turns the tilt direction and is fixed at 0), with the levelling spec s and the
    prior's bounds [lo, hi] per angle::

        π(θ) = (1 − p_b) · W(θ) + p_b · B(θ)

    W: every free angle uniform on ±s. B: at least one angle beyond ±s; each of the 2^d − 1
    non-empty sets of out-of-spec angles equally likely; an out-of-spec angle has its
    magnitude log-uniform between s and the bound (``beyond_spec_prior: log-uniform``, the
    default: a table slightly out of level is as plausible per octave as one far out) or
    uniform (``uniform``), on either side; the others uniform on ±s.

    Computation uses the per-angle density ``f`` = ½ uniform on ±s + ½ "beyond" (the same
    shape on both sides, each side weighted by its length — in log|θ| for log-uniform). Under
    ∏ f the 2^d in/out patterns are equally likely, so ``π = ∏ f · g`` with the piecewise
    constant ``g = 2^d (1 − p_b)`` inside the box and ``2^d p_b / (2^d − 1)`` outside it. The
    sampler works in unbounded coordinates u: θ_k = F_k⁻¹(expit(u_k)) with F_k the CDF of f_k,
    so the density of u is ∏ expit'(u_k) · g(θ(u)) — no boundary for the walkers to hit.

Unit — spike and slab per coefficient
    Each of the 12 coefficients independently *unchanged*, c ~ N(reference, reference_sigma²),
    or *changed* with prior probability ``p_change`` (config form): by default the change is
    scale-free, |c − reference| log-uniform between ``change_low`` and ``change_range``
    (``change_prior: log-uniform``, :mod:`.slab`), or c ~ N(reference, changed_sigma²)
    (``normal``). Per accelerometer the 2⁴ = 16 change patterns of its four coefficients
    (bias, the three responses) are summed exactly (:mod:`.likelihood`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.special import expit, logit

from ...physics.coefficients import AXES, E_POSITIONS, INDEX, convert
from . import slab

ANGLES = ("alpha", "beta", "gamma")
BEYOND_SHAPES = ("log-uniform", "uniform")
#: The shapes of a changed coefficient's prior (:mod:`.slab`).
SLABS = ("log-uniform", "normal")

#: Index into the 12 coefficients of x_i = (k0_i, K_i0, K_i1, K_i2) for each accelerometer.
X_INDEX = np.array(
    [
        [
            INDEX[f"k0_{a}"],
            *(INDEX[f"k1_{a}"] if j == i else INDEX[f"E_{a}{AXES[j]}"] for j in range(3)),
        ]
        for i, a in enumerate(AXES)
    ]
)
#: The 16 change patterns of one accelerometer's four coefficients, [16, 4] bool.
PATTERNS = np.array(list(itertools.product((False, True), repeat=4)))


def to_blocks(c: np.ndarray) -> np.ndarray:
    """Coefficients as per-accelerometer blocks (k0_i, K row i).

    Parameters
    ----------
    c : ndarray[12, ...]
        Coefficients.

    Returns
    -------
    ndarray[3, 4, ...]
        See :data:`X_INDEX`.
    """
    return np.asarray(c)[X_INDEX]


def from_blocks(x: np.ndarray) -> np.ndarray:
    """The inverse of :func:`to_blocks`.

    Parameters
    ----------
    x : ndarray[3, 4, ...]
        Per-accelerometer blocks.

    Returns
    -------
    ndarray[12, ...]
    """
    x = np.asarray(x)
    c = np.empty((12,) + x.shape[2:])
    c[X_INDEX.ravel()] = x.reshape((12,) + x.shape[2:])
    return c


def output_jacobian(c: np.ndarray, form: str) -> np.ndarray:
    """d(output-form coefficients)/d(config-form coefficients).

    Parameters
    ----------
    c : ndarray[12]
        Coefficients in the config's form.
    form : {'output', 'normalised'}
        The config's form.

    Returns
    -------
    ndarray[12, 12]
    """
    if form == "output":
        return np.eye(12)
    J = np.zeros((12, 12))
    k1 = c[3:6]
    for i in range(3):
        J[i, i] = k1[i]  # k0 = K0 k1
        J[i, 3 + i] = c[i]
        J[3 + i, 3 + i] = 1.0
    for name, (acc, _) in E_POSITIONS.items():
        r = INDEX[name]
        J[r, r] = k1[acc]  # E = e k1
        J[r, 3 + acc] = c[r]
    return J


# --- tilt ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AngleDensity:
    """A per-angle density of one free angle [arcsec]: mass ``inside_mass`` uniform on ±spec,
    the rest beyond it on [low, −spec) ∪ (spec, high], log-uniform or uniform in |θ|, the
    two sides weighted by their length (in log|θ| for log-uniform).

    With ``inside_mass = ½`` this is the prior's f (module docstring); :meth:`continuous`
    gives the same shape with the inside mass that makes the density continuous at ±spec —
    what the sampler explores (no cliff for the walkers to cross).

    Attributes
    ----------
    spec : float
        The levelling spec [arcsec].
    low : float
        The support's lower end [arcsec].
    high : float
        Its upper end [arcsec].
    shape : str
        'log-uniform' or 'uniform' in |θ| beyond the spec.
    inside_mass : float
        The mass uniform on ±spec.
    """

    spec: float
    low: float
    high: float
    shape: str = "log-uniform"
    inside_mass: float = 0.5

    def __post_init__(self):
        """Check the bounds and normalise the within/beyond-spec masses."""
        if not (self.low < -self.spec < self.spec < self.high):
            raise ValueError(
                f"the tilt prior [{self.low:g}, {self.high:g}] must extend beyond the levelling "
                f"spec ±{self.spec:g}"
            )
        if self.shape not in BEYOND_SHAPES:
            raise ValueError(f"unknown beyond-spec shape {self.shape!r}")

    @cached_property
    def _sizes(self) -> tuple[float, float]:
        if self.shape == "log-uniform":
            return np.log(-self.low / self.spec), np.log(self.high / self.spec)
        return -self.low - self.spec, self.high - self.spec

    @cached_property
    def _sides(self) -> tuple[float, float]:
        """Masses of the negative and positive out-of-spec sides (sum 1 − inside_mass)."""
        neg, pos = self._sizes
        out = 1.0 - self.inside_mass
        return out * neg / (neg + pos), out * pos / (neg + pos)

    def continuous(self) -> AngleDensity:
        """The same shape with the inside mass that makes the density continuous at ±spec."""
        neg, pos = self._sizes
        # Density just outside the spec: (side mass / size) / s (log-uniform) or / 1.
        inside = 2.0 if self.shape == "log-uniform" else 2.0 * self.spec
        return replace(self, inside_mass=inside / (inside + neg + pos))

    def ppf(self, v: np.ndarray) -> np.ndarray:
        """θ = F⁻¹(v) for v in (0, 1)."""
        v = np.asarray(v, dtype=float)
        wn, wp = self._sides
        m, s = self.inside_mass, self.spec
        x_in = -s + 2.0 * s * (v - wn) / m
        # 0 at the spec, 1 at the bound (minimum/maximum: np.clip's overhead is most of the
        # cost on the sampler's 16-walker calls)
        tn = np.minimum(np.maximum((wn - v) / wn, 0.0), 1.0)
        tp = np.minimum(np.maximum((v - wn - m) / wp, 0.0), 1.0)
        if self.shape == "log-uniform":
            x_neg = -s * (-self.low / s) ** tn
            x_pos = s * (self.high / s) ** tp
        else:
            x_neg = -s + (self.low + s) * tn
            x_pos = s + (self.high - s) * tp
        return np.where(v < wn, x_neg, np.where(v > wn + m, x_pos, x_in))

    def cdf(self, x: np.ndarray) -> np.ndarray:
        """F(θ)."""
        x = np.asarray(x, dtype=float)
        wn, wp = self._sides
        m, s = self.inside_mass, self.spec
        inside = wn + m * (np.clip(x, -s, s) + s) / (2.0 * s)
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.shape == "log-uniform":
                tn = np.log(np.clip(-x, s, -self.low) / s) / np.log(-self.low / s)
                tp = np.log(np.clip(x, s, self.high) / s) / np.log(self.high / s)
            else:
                tn = (np.clip(-x, s, -self.low) - s) / (-self.low - s)
                tp = (np.clip(x, s, self.high) - s) / (self.high - s)
        return np.where(x < -s, wn * (1.0 - tn), np.where(x > s, wn + m + wp * tp, inside))

    def beyond_moments(self) -> tuple[float, float]:
        """E[θ] and E[θ²] of the beyond-spec part (normalised to mass 1)."""
        wn, wp = self._sides
        s, a, b = self.spec, -self.low, self.high
        if self.shape == "log-uniform":
            m1 = [(x - s) / np.log(x / s) for x in (a, b)]
            m2 = [(x**2 - s**2) / (2 * np.log(x / s)) for x in (a, b)]
        else:
            m1 = [(x + s) / 2 for x in (a, b)]
            m2 = [(x**3 - s**3) / (3 * (x - s)) for x in (a, b)]
        out = 1.0 - self.inside_mass
        return ((wp * m1[1] - wn * m1[0]) / out, (wn * m2[0] + wp * m2[1]) / out)

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """Log f(θ) (−inf outside [low, high])."""
        x = np.asarray(x, dtype=float)
        wn, wp = self._sides
        s = self.spec
        with np.errstate(divide="ignore"):
            if self.shape == "log-uniform":
                neg = np.log(wn / np.log(-self.low / s)) - np.log(np.abs(x))
                pos = np.log(wp / np.log(self.high / s)) - np.log(np.abs(x))
            else:
                neg = np.full(x.shape, np.log(wn / (-self.low - s)))
                pos = np.full(x.shape, np.log(wp / (self.high - s)))
        out = np.where(x < -s, neg, np.where(x > s, pos, np.log(self.inside_mass / (2 * s))))
        return np.where((x < self.low) | (x > self.high), -np.inf, out)


@dataclass(frozen=True)
class TiltPrior:
    """π(θ) = (1 − p_b) W + p_b B over the free angles (module docstring), θ in arcsec.

    Attributes
    ----------
    angles : tuple of 3 (AngleDensity or None)
        None for an angle that is not sampled (fixed at 0: γ in the level convention).
    prior_beyond_spec : float
        p_b, the prior probability that the table is beyond its levelling spec.
    """

    angles: tuple
    prior_beyond_spec: float = 0.5

    @property
    def spec(self) -> float:
        """The levelling spec of the free angles [arcsec]."""
        return next(a.spec for a in self.angles if a is not None)

    @cached_property
    def free(self) -> list[int]:
        """Indices (0 = α, 1 = β, 2 = γ) of the angles with a prior (not fixed at 0)."""
        return [k for k, a in enumerate(self.angles) if a is not None]

    @property
    def d(self) -> int:
        """Number of free angles."""
        return len(self.free)

    @property
    def shape(self) -> str:
        """Shape of the beyond-spec component ('log-uniform' or 'uniform')."""
        return next(a.shape for a in self.angles if a is not None)

    def with_beyond(self, p: float) -> TiltPrior:
        """A copy with prior probability ``p`` that the table is beyond its spec."""
        return replace(self, prior_beyond_spec=float(p))

    def log_g(self, theta: np.ndarray) -> np.ndarray:
        """Log g(θ): the piecewise constant factor turning ∏ f into π, [n]."""
        theta = np.atleast_2d(theta)
        inside = self.inside(theta)
        d, p = self.d, self.prior_beyond_spec
        log_in = d * np.log(2.0) + np.log1p(-p)
        log_out = d * np.log(2.0) + np.log(p) - np.log(2.0**d - 1.0)
        return np.where(inside, log_in, log_out)

    def inside(self, theta: np.ndarray, angles=None) -> np.ndarray:
        """True where every free angle (or every angle of ``angles``) is within ±spec, [n]."""
        theta = np.atleast_2d(theta)
        which = self.free if angles is None else list(angles)
        if not which:
            return np.ones(len(theta), dtype=bool)
        return np.all(np.abs(theta[:, which]) <= self.spec, axis=1)

    @cached_property
    def sampling(self) -> tuple:
        """The continuous per-angle densities h the sampler explores (None where fixed)."""
        return tuple(None if a is None else a.continuous() for a in self.angles)

    def to_theta(self, u: np.ndarray) -> np.ndarray:
        """U [n, d] -> θ [n, 3] (fixed angles 0): θ_k = H_k⁻¹(expit(u_k))."""
        u = np.atleast_2d(u)
        th = np.zeros((len(u), 3))
        h = [self.sampling[k] for k in self.free]
        if all(x == h[0] for x in h):  # one call for all angles (elementwise: same values)
            th[:, self.free] = h[0].ppf(expit(u))
            return th
        for col, k in enumerate(self.free):
            th[:, k] = self.sampling[k].ppf(expit(u[:, col]))
        return th

    def to_u(self, theta: np.ndarray) -> np.ndarray:
        """θ [n, 3] -> u [n, d] (θ clipped a hair inside the bounds)."""
        theta = np.atleast_2d(theta)
        cols = []
        for k in self.free:
            v = np.clip(self.sampling[k].cdf(theta[:, k]), 1e-12, 1 - 1e-12)
            cols.append(logit(v))
        return np.column_stack(cols)

    def log_sampling_u(self, u: np.ndarray) -> np.ndarray:
        """Log density of u under the continuous sampling prior ∏ h: ∏ expit'(u_k), [n]."""
        u = np.atleast_2d(u)
        return -(np.logaddexp(0.0, u) + np.logaddexp(0.0, -u)).sum(axis=1)

    def log_ratio(self, theta: np.ndarray) -> np.ndarray:
        """Log π(θ)/∏ h_k(θ_k): piecewise constant (in/out of spec per angle), [n]."""
        theta = np.atleast_2d(theta)
        out = self.log_g(theta)
        for k in self.free:
            f, h = self.angles[k], self.sampling[k]
            inside = np.abs(theta[:, k]) <= self.spec
            r_in = np.log(f.inside_mass / h.inside_mass)
            r_out = np.log((1 - f.inside_mass) / (1 - h.inside_mass))
            out = out + np.where(inside, r_in, r_out)
        return out

    def log_density_u(self, u: np.ndarray) -> np.ndarray:
        """Log of the prior density of u (normalised), [n]."""
        u = np.atleast_2d(u)
        return self.log_sampling_u(u) + self.log_ratio(self.to_theta(u))

    def logpdf(self, theta: np.ndarray) -> np.ndarray:
        """Log π(θ) over the free angles [arcsec⁻ᵈ], [n]."""
        theta = np.atleast_2d(theta)
        out = self.log_g(theta)
        for k in self.free:
            out = out + self.angles[k].logpdf(theta[:, k])
        return out

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """θ [n, 3] drawn from π: the component, then the angles (rejection from ∏ f for B)."""
        th = np.zeros((n, 3))
        beyond = rng.random(n) < self.prior_beyond_spec
        d = self.d
        s = self.spec
        inside_draw = rng.uniform(-s, s, (n, d))
        out = np.zeros((n, d))
        todo = np.flatnonzero(beyond)
        while len(todo):
            v = rng.random((len(todo), d))
            x = np.column_stack([self.angles[k].ppf(v[:, c]) for c, k in enumerate(self.free)])
            ok = np.any(np.abs(x) > s, axis=1)
            out[todo[ok]] = x[ok]
            todo = todo[~ok]
        th[:, self.free] = np.where(beyond[:, None], out, inside_draw)
        return th

    def sample_u(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws [n, 12] of the standardised slab variable u of every coefficient."""
        return self.to_u(self.sample(rng, n))

    def u_scale(self) -> np.ndarray:
        """Prior standard deviation of each u (logistic: π/√3), [d]."""
        return np.full(self.d, np.pi / np.sqrt(3.0))

    @property
    def std(self) -> np.ndarray:
        """Prior standard deviation of each angle (0 for a fixed one), [3] arcsec."""
        d, p = self.d, self.prior_beyond_spec
        p_out = p * 2.0 ** (d - 1) / (2.0**d - 1.0)  # P(a given angle beyond spec)
        out = np.zeros(3)
        for k in self.free:
            m1, m2 = self.angles[k].beyond_moments()
            mean = p_out * m1
            second = (1 - p_out) * self.spec**2 / 3.0 + p_out * m2
            out[k] = np.sqrt(second - mean**2)
        return out


# --- unit ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class UnitPrior:
    """Spike and slab per coefficient, config form, linearised to the output form around the
    reference (the widths are small against the coefficients: the second-order term is below
    1e-9 of the width for the defaults).

    Attributes
    ----------
    form : {'output', 'normalised'}
    reference, reference_sigma, changed_sigma, p_change : ndarray[12]
        ``changed_sigma``: the σ of a changed coefficient under the normal slab, and the scale
        of the input plausibility checks under either.
    slab : {'normal', 'log-uniform'}
        The changed coefficient's prior (module docstring).
    change_low, change_range : ndarray[12] or None
        The log-uniform slab's lower scale and physical range (``slab='log-uniform'``).
    """

    form: str
    reference: np.ndarray
    reference_sigma: np.ndarray
    changed_sigma: np.ndarray
    p_change: np.ndarray
    slab: str = "normal"
    change_low: np.ndarray | None = None
    change_range: np.ndarray | None = None
    x_ref: np.ndarray = field(init=False, repr=False)  # [3, 4] output form
    J: np.ndarray = field(init=False, repr=False)  # [3, 4, 4]: dx_i / dc_i

    def __post_init__(self):
        """Convert the arrays and precompute the output-form reference and Jacobian."""
        for name in ("reference", "reference_sigma", "changed_sigma", "p_change"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        if self.slab not in SLABS:
            raise ValueError(f"unknown change prior {self.slab!r}; allowed: {', '.join(SLABS)}")
        if self.slab == "log-uniform":
            if self.change_low is None or self.change_range is None:
                raise ValueError("the log-uniform change prior needs change_low and change_range")
            low = np.broadcast_to(np.asarray(self.change_low, dtype=float), (12,)).copy()
            high = np.broadcast_to(np.asarray(self.change_range, dtype=float), (12,)).copy()
            if not (np.all(low > 0) and np.all(high > low)):
                raise ValueError("the change prior needs 0 < change_low < change_range")
            object.__setattr__(self, "change_low", low)
            object.__setattr__(self, "change_range", high)
        object.__setattr__(self, "x_ref", to_blocks(convert(self.reference, self.form, "output")))
        J12 = output_jacobian(self.reference, self.form)
        J = np.stack([J12[np.ix_(X_INDEX[i], X_INDEX[i])] for i in range(3)])
        object.__setattr__(self, "J", J)

    def with_p_change(self, p) -> UnitPrior:
        """A copy with prior probability ``p`` that a coefficient changed."""
        return replace(self, p_change=np.broadcast_to(np.asarray(p, dtype=float), (12,)).copy())

    def with_reference(self, reference: np.ndarray) -> UnitPrior:
        """A copy about another reference."""
        return replace(self, reference=np.asarray(reference, dtype=float))

    @property
    def working_sigma(self) -> np.ndarray:
        """A Gaussian stand-in for the slab's width, [12]: changed_sigma (normal), the
        geometric mean of the log-uniform slab's scales (its median scale) — for the search
        of the tilt's modes, which only needs a changed coefficient to be free to move.
        """
        if self.slab == "normal":
            return self.changed_sigma
        assert self.change_low is not None and self.change_range is not None
        return np.sqrt(self.change_low * self.change_range)

    @cached_property
    def pattern_variance(self) -> np.ndarray:
        """σ² of each coefficient under each pattern, [3, 16, 4] (config form); for the
        log-uniform slab, the changed entries hold :attr:`working_sigma`².
        """
        s2 = to_blocks(self.reference_sigma**2)  # [3, 4]
        t2 = to_blocks(self.working_sigma**2)
        return np.where(PATTERNS[None], t2[:, None], s2[:, None])

    def log_slab(self, delta: np.ndarray) -> np.ndarray:
        """Log density of a change δ = c − reference under the slab, [..., 12] (config form)."""
        if self.slab == "normal":
            s = self.changed_sigma
            return -0.5 * (delta / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi)
        return slab.log_density(delta, self.change_low, self.change_range)

    def sample_changes(self, rng: np.random.Generator, changed: np.ndarray) -> np.ndarray:
        """Offsets c − reference [..., 12]: slab draws where ``changed``, spike draws elsewhere."""
        spike = self.reference_sigma * rng.standard_normal(changed.shape)
        if self.slab == "normal":
            big = self.changed_sigma * rng.standard_normal(changed.shape)
        else:
            big = slab.sample(rng, self.change_low, self.change_range, changed.shape)
        return np.where(changed, big, spike)

    @cached_property
    def log_pattern_prior(self) -> np.ndarray:
        """Log prior probability of each pattern per accelerometer, [3, 16]."""
        return pattern_log_prior(to_blocks(self.p_change))


def pattern_log_prior(p_blocks: np.ndarray) -> np.ndarray:
    """The log prior of each change pattern,
    log ∏_j p_j^{z_j} (1 − p_j)^{1 − z_j}.

    Parameters
    ----------
    p_blocks : ndarray[3, 4]
        P(changed) a priori of each accelerometer's four coefficients.

    Returns
    -------
    ndarray[3, 16]
    """
    lp, lq = np.log(p_blocks), np.log1p(-p_blocks)
    return np.where(PATTERNS[None], lp[:, None], lq[:, None]).sum(axis=-1)


__all__ = [
    "ANGLES",
    "BEYOND_SHAPES",
    "PATTERNS",
    "SLABS",
    "X_INDEX",
    "AngleDensity",
    "TiltPrior",
    "UnitPrior",
    "from_blocks",
    "output_jacobian",
    "pattern_log_prior",
    "to_blocks",
]
