"""The Monte Carlo's inputs and result types: the tilt, the output noise, the turntable's
errors, the whole :class:`SimulationModel`, the fast path's estimate noise, the conformity
counts and the :class:`SimulationResult`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .._repr import compact
from ..model.sources import absent
from ..physics.schemes import Scheme
from .distributions import Distribution
from .stats import ColumnStats

BLOCK = 16384
PREVIEW = 5000
TILT_COLUMNS = ("tilt_alpha_arcsec", "tilt_beta_arcsec", "tilt_gamma_arcsec")


@dataclass(frozen=True)
class Tilt:
    """Tilt angle distributions [rad]; with ``equal`` the alpha draw is used for all three.

    Attributes
    ----------
    convention : {'body', 'level'}
        The tilt convention (DESIGN §2.4).
    alpha : Distribution
        α's distribution [rad].
    beta : Distribution
        β's [rad].
    gamma : Distribution
        γ's [rad].
    equal : bool
        One draw for all three angles (the paper's α = β = γ).
    """

    convention: str
    alpha: Distribution
    beta: Distribution
    gamma: Distribution
    equal: bool = False


@dataclass(frozen=True)
class Noise:
    """Output noise per position, in output units.

    Attributes
    ----------
    white : float
        White noise σ per position [output units].
    quantization : float
        The output's resolution q [output units] (its noise q/√12).
    bias_drift : float
        The bias random walk's step σ_d between positions [output units].
    """

    white: float = 0.0
    quantization: float = 0.0
    bias_drift: float = 0.0

    @property
    def is_zero(self) -> bool:
        """Whether the model has no noise at all."""
        return self.white == 0 and self.quantization == 0 and self.bias_drift == 0


@dataclass(frozen=True)
class TableErrors:
    """Turntable errors beyond the base tilt (:mod:`mcal.physics.turntable`), angles [rad].

    ``setting`` and ``wobble`` are drawn per position (and axis) and calibration;
    ``inner_middle`` and ``middle_outer`` per calibration; ``gravity_u`` is the relative
    standard uncertainty u(g)/g of the stated local gravity. None (or 0) where absent.

    Attributes
    ----------
    setting : Distribution or None
        Angle-setting error per position and axis [rad].
    wobble : Distribution or None
        Axis wobble per position, two components [rad].
    inner_middle : Distribution or None
        Non-orthogonality of the inner and middle axes, per calibration [rad].
    middle_outer : Distribution or None
        Of the middle and outer axes [rad].
    gravity_u : float
        u(g)/g of the stated local gravity (relative).
    """

    setting: Distribution | None = None
    wobble: Distribution | None = None
    inner_middle: Distribution | None = None
    middle_outer: Distribution | None = None
    gravity_u: float = 0.0

    @property
    def empty(self) -> bool:
        """Whether no turntable error is modelled."""
        return (
            all(
                absent(d) for d in (self.setting, self.wobble, self.inner_middle, self.middle_outer)
            )
            and self.gravity_u == 0
        )


@dataclass(frozen=True)
class SimulationModel:
    """Everything one Monte Carlo run needs, resolved to numbers.

    Attributes
    ----------
    scheme : Scheme
    tilt : Tilt
    form : {'output', 'normalised'}
        Form of ``nominal``, ``spread``, the limits and every reported coefficient.
    nominal : ndarray[12]
    spread : tuple of 12 (Distribution or None)
        Distribution of true − nominal per coefficient.
    noise : Noise
    lower, upper : ndarray[12]
        Tolerance limits of the true coefficients (±inf where none): a sample is *conforming*
        when its true coefficient lies within them.
    path : {'auto', 'fast', 'full'}
    accept_lower, accept_upper : ndarray[12] or None
        Acceptance limits on the estimates (the decision rule's T ∓ w); default the tolerance
        limits (simple acceptance).
    outer_lower, outer_upper : ndarray[12] or None
        T ± w, for the non-binary statements (conditional fail within them, fail beyond).
    """

    scheme: Scheme
    tilt: Tilt
    form: str
    nominal: np.ndarray
    spread: tuple
    noise: Noise
    lower: np.ndarray
    upper: np.ndarray
    path: str = "auto"
    accept_lower: np.ndarray | None = None
    accept_upper: np.ndarray | None = None
    outer_lower: np.ndarray | None = None
    outer_upper: np.ndarray | None = None
    table: TableErrors = field(default_factory=TableErrors)
    #: Common random numbers (the budget): every source draws from its own stream, and only
    #: the sources named here act (the others are drawn and ignored). None: the standard run.
    crn: frozenset | None = None
    #: The IEEE 1293 terms of the unit (:mod:`mcal.physics.ieee1293`): (term, ((coefficient,
    #: value), ...)) per selected term, values in IEEE 1293's units. The outputs carry them;
    #: the estimator is the linear one, so they show as the bias of leaving them out.
    terms: tuple = ()

    def active(self, source: str) -> bool:
        """Whether a budget source acts in this model."""
        return self.crn is None or source in self.crn

    def limits_for(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """('tolerance' | 'accept' | 'outer') limits, [12] each."""
        if which == "tolerance":
            return self.lower, self.upper
        lo, hi = (
            (self.accept_lower, self.accept_upper)
            if which == "accept"
            else (self.outer_lower, self.outer_upper)
        )
        return (self.lower if lo is None else lo), (self.upper if hi is None else hi)

    @property
    def resolved_path(self) -> str:
        """The engine path the model runs on ('fast' or 'full')."""
        if self.path != "auto":
            return self.path
        return "full" if self.noise.quantization > 0 else "fast"

    def estimate_noise(self) -> EstimateNoise | None:
        """The fast path's Gaussian estimate noise (Scheme.estimate_covariance), or None."""
        white = self.noise.white if self.active("white") else 0.0
        drift = self.noise.bias_drift if self.active("bias_drift") else 0.0
        if self.crn is not None:  # white and drift on their own streams: one draw each
            cov = self.scheme.estimate_covariance(white, 0.0)
        else:
            cov = self.scheme.estimate_covariance(white, drift)
        return EstimateNoise.from_covariance(cov) if np.any(cov) else None


@dataclass(frozen=True)
class EstimateNoise:
    """Draws of M's noise: ``L z`` with ``L Lᵀ = Σ`` (ndarray[4, 4]), z standard normal.

    Attributes
    ----------
    L : ndarray[4, 4]
        A factor of the estimate noise's covariance, L Lᵀ = Σ.
    diagonal : bool
        Σ is diagonal (L scales each row).
    """

    L: np.ndarray
    diagonal: bool

    @classmethod
    def from_covariance(cls, cov: np.ndarray) -> EstimateNoise:
        """The Cholesky factor of the estimate noise covariance ``cov`` [12, 12]."""
        if np.count_nonzero(cov - np.diag(np.diag(cov))) == 0:
            # Orthogonal designs (all the named schemes without drift) have a diagonal
            # covariance: scaling each row is exact and cheaper than the general product.
            return cls(np.diag(np.sqrt(np.diag(cov))), True)
        w, V = np.linalg.eigh(cov)
        return cls(V * np.sqrt(np.clip(w, 0.0, None)), False)

    def add_to(self, M: np.ndarray, z: np.ndarray) -> None:
        """``M += L z`` for M and z of shape [4, 3, n]."""
        if self.diagonal:
            z *= np.diag(self.L)[:, None, None]  # z is this chunk's own draw
            M += z
        else:
            M += np.matmul(self.L, z.reshape(4, -1)).reshape(M.shape)


@dataclass(frozen=True)
class Conformity:
    """Counts of conforming (true within tolerance: good) against accepted (estimate within
    the acceptance limits: pass), per coefficient and for all (index 12), ndarray[13]; and the
    estimates within the tolerance and within T ± w (for the non-binary statements).

    Attributes
    ----------
    good_pass : ndarray[13]
        Conforming and accepted, per coefficient and for all.
    good_fail : ndarray[13]
        Conforming and rejected.
    bad_pass : ndarray[13]
        Non-conforming and accepted.
    bad_fail : ndarray[13]
        Non-conforming and rejected.
    within_tolerance : ndarray[13]
        Estimates within the tolerance.
    within_outer : ndarray[13]
        Estimates within T ± w.
    """

    good_pass: np.ndarray
    good_fail: np.ndarray
    bad_pass: np.ndarray
    bad_fail: np.ndarray
    within_tolerance: np.ndarray
    within_outer: np.ndarray


@dataclass(frozen=True)
class SimulationResult:
    """What one run produces (frozen; consumed by analysis and reports).

    Attributes
    ----------
    n : int
        Calibrations.
    path : str
        The engine path (fast or full).
    errors : ColumnStats
        Statistics of the estimation errors (estimate − true), in COEFFICIENTS order, in the
        model's form.
    pass_count : ndarray[12]
        Accepted calibrations per coefficient.
    pass_all_count : int
        Calibrations with every coefficient accepted.
    conformity : Conformity
        The conformity counts.
    preview : pandas.DataFrame
        The first samples (true, estimated, errors, tilt).
    samples : pandas.DataFrame or None
        Every sample, where kept and not streamed to a file.
    """

    n: int
    path: str
    errors: ColumnStats  # of err_<c>, in COEFFICIENTS order
    pass_count: np.ndarray  # [12]
    pass_all_count: int
    conformity: Conformity
    preview: pd.DataFrame = field(repr=False)
    samples: pd.DataFrame | None = field(repr=False, default=None)

    def __repr__(self) -> str:
        """One line: calibrations, path and the all-coefficient pass count."""
        return compact("SimulationResult", n=self.n, path=self.path, passed_all=self.pass_all_count)
