"""The pilot simulations a command runs before its own work (issue 23, item 3): the decision
rule needs each coefficient's measurement uncertainty, and that u is the standard deviation
of the estimation error in the campaign's own simulation. The config layer only resolves
(:mod:`mcal.config.resolve`, :mod:`mcal.config.inference`, :mod:`mcal.config.calibration`);
these functions simulate.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..analysis.acceptance import Acceptance, apply_rule
from ..analysis.attribution.problem import InferenceProblem
from ..config import resolve
from ..config.campaign import Campaign
from ..config.inference import inference_problem as resolve_inference
from ..engine.simulate import simulate
from ..seeds import UNCERTAINTY_STREAM


def measurement_uncertainty(
    campaign: Campaign, sweep_value: float | None = None, index: int = 0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Each coefficient's measurement uncertainty from a pilot simulation.

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    sweep_value : float, optional
        The value of the swept tilt parameter for this run (``sweep:``), in the tilt
        section's unit; None without a sweep.
    index : int
        The run's index in the sweep: the pilot's random stream is
        ``UNCERTAINTY_STREAM + index``, apart from the campaign's own samples.

    Returns
    -------
    u : ndarray [12]
        Standard deviation of each coefficient's estimation error, in the coefficients'
        units (the config's ``form``), over ``decision.uncertainty_samples`` pilot
        calibrations (noise, tilt and every configured source, with the scheme).
    u_se : ndarray [12]
        Its Monte Carlo standard error, u / sqrt(2 (n - 1)) (normal errors).
    n : int
        The pilot's sample count.
    """
    n = campaign.spec.decision.uncertainty_samples
    res = simulate(
        resolve.engine_model(campaign, sweep_value),
        n,
        campaign.spec.seed,
        UNCERTAINTY_STREAM + index,
    )
    u = res.errors.std
    return u, u / np.sqrt(2.0 * max(n - 1, 1)), n


def acceptance(campaign: Campaign, sweep_value: float | None = None, index: int = 0) -> Acceptance:
    """The campaign's decision rule applied with the pilot's u
    (:func:`measurement_uncertainty`): acceptance limits, guard bands and what the rule
    costs, per coefficient.

    Parameters
    ----------
    campaign, sweep_value, index
        As for :func:`measurement_uncertainty`.

    Returns
    -------
    Acceptance
        :class:`~mcal.analysis.acceptance.Acceptance`.

    Raises
    ------
    ConfigError
        A decision section the pilot's u cannot satisfy (a guard band wider than the
        tolerance, for example), naming ``decision``.

    References
    ----------
    ILAC-G8:09/2019 §4; JCGM 106:2012 §8.
    """
    u, u_se, n = measurement_uncertainty(campaign, sweep_value, index)
    setup = resolve.campaign_setup(campaign)
    lower, upper = setup.limits
    return apply_rule(
        setup.decision_rule,
        u,
        u_se,
        n,
        lower,
        upper,
        setup.priors(),
        where=f"config error in {campaign.source}: decision",
    )


def inference_problem(campaign: Campaign, table: tuple | None = None) -> InferenceProblem:
    """The attribution's problem: the ``inference`` section resolved
    (:func:`mcal.config.inference.inference_problem`, no simulation) with the decision rule
    applied (:func:`acceptance`, a pilot simulation).

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    table : tuple of ForceSource, optional
        The table sources' moments where the caller has them (``mcal calibrate``: its
        set-up's), as :func:`mcal.config.inference.inference_problem` takes them.

    Returns
    -------
    InferenceProblem
        :class:`~mcal.analysis.attribution.problem.InferenceProblem`, its ``acceptance``
        set.
    """
    problem = resolve_inference(campaign, table)
    return dataclasses.replace(problem, acceptance=acceptance(campaign))


__all__ = ["acceptance", "inference_problem", "measurement_uncertainty"]
