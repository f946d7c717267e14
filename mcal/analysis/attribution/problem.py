"""The frozen, typed input of attribution: what the analysis layer needs, and nothing of the
config's shape. The config layer builds it (:func:`mcal.config.inference.inference_problem`),
the workflow adds the decision rule's pilot (:func:`mcal.workflow.pilot.inference_problem`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..._repr import compact
from ...physics.coefficients import COEFFICIENTS
from ...physics.schemes import Scheme
from .priors import ANGLES, TiltPrior, UnitPrior

if TYPE_CHECKING:
    from ...engine.simulate import Noise
    from ..acceptance import Acceptance


@dataclass(frozen=True)
class SamplerSettings:
    """emcee and importance-sampling settings of one fit.

    Attributes
    ----------
    walkers : int
        emcee's walkers.
    steps : int
        Minimum chain length; extended until converged ...
    max_steps : int
        ... up to this cap.
    importance_samples : int
        The importance sampler's draws per round.
    coefficient_draws : int
        Posterior draws of the coefficients per unit.
    workers : int
        Processes for the independent fits.
    sampler : str
        'importance': adaptive importance sampling from the modes, emcee only where its
        checks fail; 'emcee': always the chain first (:func:`.posterior.fit_closed_form`).
    kernel : str
        The pattern sums' kernel (config ``compute.kernel``;
        :func:`.likelihood.resolve_kernel`).
    """

    walkers: int = 32
    steps: int = 600  # minimum chain length; extended until converged ...
    max_steps: int = 20000  # ... up to this cap
    importance_samples: int = 20000
    coefficient_draws: int = 8000  # posterior draws of the coefficients per unit
    workers: int = 1  # processes for the independent fits
    #: 'importance': adaptive importance sampling from the modes, emcee only where its checks
    #: fail; 'emcee': always the chain first (:func:`.posterior.fit_closed_form`).
    sampler: str = "importance"
    #: The pattern sums' kernel (config ``compute.kernel``; :func:`.likelihood.resolve_kernel`).
    kernel: str = "auto"


@dataclass(frozen=True)
class InferenceProblem:
    """Everything attribution needs, resolved to numbers (config form; angles in arcsec).

    Attributes
    ----------
    scheme : Scheme
    convention : {'body', 'level'}
    noise : mcal.engine.simulate.Noise
        The measurement's noise model (output units).
    form : {'output', 'normalised'}
    lower, upper : ndarray[12]
        Tolerance limits of the true coefficients (±inf where a coefficient is not checked).
    tolerances : tuple of 12 (str or None)
        The tolerances in words, for reports.
    unit : UnitPrior
        Spike-and-slab prior of the unit's true coefficients.
    tilt : TiltPrior
        Within/beyond-spec mixture prior of the tilt.
    threshold : float
        Decision threshold t: P ≥ t is "yes", P ≤ 1 − t is "no".
    credible : float
        Level of the reported credible intervals.
    method : {'closed-form', 'full'}
        Coefficients integrated out in closed form, or sampled with the tilt.
    shape : {'normal', 'uniform'}
        Shape of the spike and of the slab (uniform: the full path).
    shared_tilt : bool
        All units of a file measured on one table: one tilt.
    pool_by : 'auto' or tuple of str
        The columns (of ``table``, ``session``) whose values group the units that share one
        tilt (:func:`.attribution.attribute`); ``()`` each unit alone, 'auto' by the pooling
        columns the input has.
    seed : int
    """

    scheme: Scheme
    convention: str
    noise: Noise
    form: str
    lower: np.ndarray
    upper: np.ndarray
    tolerances: tuple
    unit: UnitPrior
    tilt: TiltPrior
    threshold: float = 0.95
    credible: float = 0.9
    method: str = "closed-form"
    shape: str = "normal"
    shared_tilt: bool = False
    pool_by: str | tuple[str, ...] = ()
    seed: int = 0
    sampler: SamplerSettings = field(default_factory=SamplerSettings)
    name: str = ""
    description: str = ""
    config_sha256: str = ""
    #: The decision rule applied to the coefficients (u from the campaign's own simulation);
    #: None: simple acceptance with no uncertainty stated.
    acceptance: Acceptance | None = None
    #: The configured turntable and gravity sources
    #: (:class:`~mcal.analysis.calibration.ForceSource`): the likelihood marginalises them as
    #: a covariance of each accelerometer's data (:func:`.likelihood.table_covariance`).
    table: tuple = ()

    def __repr__(self) -> str:
        """One line: name, scheme, convention and the turntable's spec."""
        return compact(
            "InferenceProblem",
            self.name,
            scheme=self.scheme.name,
            convention=self.convention,
            spec_arcsec=self.spec_arcsec,
        )

    @property
    def spec_arcsec(self) -> float:
        """The turntable's levelling spec [arcsec]."""
        return self.tilt.spec

    @property
    def checked(self) -> np.ndarray:
        """Which coefficients have a tolerance, bool [12]."""
        return np.isfinite(self.lower) | np.isfinite(self.upper)

    @property
    def free_angles(self) -> list[str]:
        """Names of the angles the convention leaves free ('alpha', 'beta'[, 'gamma'])."""
        return [ANGLES[k] for k in self.tilt.free]

    def with_sampler(self, **changes) -> InferenceProblem:
        """A copy with sampler settings replaced (``workers=2``, ``walkers=32``, ...)."""
        return replace(self, sampler=replace(self.sampler, **changes))

    def measured_passes(self, measured: np.ndarray) -> np.ndarray:
        """Each measured coefficient accepted under the decision rule (simple acceptance
        without one; True where unchecked), [12].
        """
        if self.acceptance is None:
            return (measured >= self.lower) & (measured <= self.upper)
        a = self.acceptance
        return a.rule.accepted(a.rule.statement(measured, self.lower, self.upper, a.w))

    def statements(self, measured: np.ndarray) -> list[str] | None:
        """The decision rule's statement on each measured coefficient, or None."""
        if self.acceptance is None:
            return None
        a = self.acceptance
        return [str(x) for x in a.rule.statement(measured, self.lower, self.upper, a.w)]

    def failed(self, measured: np.ndarray) -> list[str]:
        """Names of the measured coefficients the decision rule does not accept."""
        ok = self.measured_passes(measured)
        return [n for n, p in zip(COEFFICIENTS, ok, strict=True) if not p]


__all__ = ["InferenceProblem", "SamplerSettings"]
