"""The calibration set-up of a campaign (``mcal calibrate``'s resolver): the noise model, the
tilt section's moments for the levelling term, the coverage probability, the estimator, and
the moments of the configured turntable and gravity sources.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..analysis.calibration import (
    CalibrationSetup,
    coverage_probability,
    levelling_moments,
    table_sources,
)
from ..analysis.estimator import build_estimator
from ..model.sources import SOURCES
from ..physics.coefficients import convert
from ..seeds import CALIBRATION, generator, stream
from . import resolve

if TYPE_CHECKING:
    from .campaign import Campaign


def calibration_setup(campaign: Campaign) -> CalibrationSetup:
    """What ``mcal calibrate`` needs from a
    campaign: the noise model, the tilt section's moments for the levelling term (own random
    stream), the coverage probability of the configured k, the estimator with the IEEE 1293
    terms of ``model.terms``, and the configured force sources (:func:`force_sources`).

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    CalibrationSetup
        :class:`~mcal.analysis.calibration.CalibrationSetup`.

    Raises
    ------
    ConfigError
        A term of ``model.terms`` the scheme does not identify (one line naming it, what it
        goes into and a scheme that separates them).
    """
    cal = campaign.spec.calibration
    tilt = resolve.tilt(campaign)
    scheme, form = resolve.scheme(campaign), campaign.spec.unit.form
    rng = generator(stream(campaign.spec.seed, CALIBRATION, 0))
    n = cal.levelling_samples
    a = tilt.alpha.sample(rng, n)
    if tilt.equal:
        angles = np.stack([a, a, a])
    else:
        angles = np.stack([a, tilt.beta.sample(rng, n), tilt.gamma.sample(rng, n)])
    mean, second = levelling_moments(scheme, tilt.convention, angles)
    noise = campaign.spec.noise
    return CalibrationSetup(
        scheme=scheme,
        convention=tilt.convention,
        form=form,
        noise_white=float(np.hypot(noise.white, noise.quantization / np.sqrt(12.0))),
        bias_drift=float(noise.bias_drift),
        noise_choice=cal.noise,
        tilt_choice=cal.tilt,
        tilt_mean=mean,
        tilt_second=second,
        tilt_draws=n,
        nominal_out=convert(resolve.nominal(campaign), form, "output"),
        coverage=coverage_probability(float(campaign.spec.decision.coverage_factor)),
        outlier_limit=float(cal.outlier_limit),
        p_invalid=float(campaign.spec.checks.p_invalid),
        table=force_sources(campaign),
        estimator=build_estimator(scheme, campaign.spec.model.terms, drift=cal.drift == "correct"),
        drift_estimator=build_estimator(scheme, campaign.spec.model.terms, drift=True)
        if cal.drift == "estimate"
        else None,
    )


def force_sources(campaign: Campaign) -> tuple:
    """The configured turntable and gravity sources
    as moments, each from ``calibration.levelling_samples`` draws of it alone on its own stream:
    the Type B terms of ``mcal calibrate`` and the covariance ``mcal infer`` marginalises.

    Parameters
    ----------
    campaign : Campaign
        The validated config.

    Returns
    -------
    tuple of ForceSource
        :class:`~mcal.analysis.calibration.ForceSource`, in ``mcal calibrate``'s order.
    """
    seed = campaign.spec.seed
    return tuple(
        table_sources(
            resolve.scheme(campaign),
            campaign.spec.tilt.convention,
            resolve.table_errors(campaign),
            campaign.spec.calibration.levelling_samples,
            lambda name: generator(
                stream(seed, CALIBRATION, 1, int(SOURCES[name].calibration_stream or 0))
            ),
        )
    )


__all__ = ["calibration_setup", "force_sources"]
