"""What the analysis of a campaign needs from its config, resolved once: a frozen record.

:func:`mcal.config.resolve.campaign_setup` builds it from a validated
:class:`~mcal.config.Campaign`; the design study (:mod:`.design`) and the certificates
(:mod:`.calibration.certify`) read it, and never the config. It holds values only: building it
simulates nothing and draws no random numbers (the pilot simulations run in the workflow,
:mod:`mcal.workflow.pilot`). This is the analysis layer's share of pvlib's split between a
system's description and the functions that use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conformity import DecisionRule, prior_of
from ..engine.simulate import SimulationModel
from ..physics.schemes import Scheme
from .acceptance import Tolerance


@dataclass(frozen=True)
class CampaignSetup:
    """A campaign's config resolved for the analysis (build it with
    :func:`mcal.config.resolve.campaign_setup`).

    Attributes
    ----------
    name : str
        The campaign's name (config ``name``).
    config_sha256 : str
        SHA-256 of the resolved config (:attr:`mcal.config.Campaign.sha256`).
    seed : int
        The campaign's seed (config ``seed``).
    scheme : Scheme
        The position scheme (config ``scheme``).
    form : str
        The coefficient form, ``'output'`` or ``'normalised'`` (config ``unit.form``).
    nominal : ndarray[12]
        The unit's nominal coefficients in ``form``.
    tolerances : dict of str to Tolerance
        Tolerance per coefficient, groups expanded (config ``tolerances``).
    tolerance_source : str or None
        The specification the tolerances come from (``tolerances.source``), if stated.
    limits : tuple of ndarray[12]
        Lower and upper tolerance limits (±inf where unchecked), in ``form``.
    spread : tuple of Distribution or None
        The lot's spread distribution about the nominal per coefficient (config
        ``unit.spread``), [12]; None where it is fixed.
    decision_rule : DecisionRule
        The ILAC-G8 decision rule (config ``decision``).
    min_tur : float
        The test uncertainty ratio below which simple acceptance is stated to share the risk
        (config ``decision.min_tur``).
    model : SimulationModel
        The engine model of the config's own tilt (no sweep value, no acceptance limits).
    levelling_spec : float or None
        The turntable's levelling spec [arcsec] (config ``lab.levelling_spec``), if stated.
    terms : tuple of str
        The IEEE 1293 terms of the unit's model (config ``model.terms``).
    term_values : dict of str to float
        Their configured values (config ``model.values``), in ``form``.
    cmc : dict of str to float
        The lab's CMC floor of U per coefficient group or name (config ``lab.cmc``).
    output_unit : str
        The unit of the instrument's output (config ``unit.output_unit``; ``'output'`` when
        unnamed).
    temperature_span : float or None
        The largest temperature span of a calibration [°C] (config
        ``checks.temperature_span``), or None where unchecked.
    """

    name: str
    config_sha256: str
    seed: int
    scheme: Scheme
    form: str
    nominal: np.ndarray
    tolerances: dict[str, Tolerance]
    tolerance_source: str | None
    limits: tuple[np.ndarray, np.ndarray]
    spread: tuple
    decision_rule: DecisionRule
    min_tur: float
    model: SimulationModel
    levelling_spec: float | None
    terms: tuple[str, ...]
    term_values: dict[str, float]
    cmc: dict[str, float]
    output_unit: str
    temperature_span: float | None

    @property
    def convention(self) -> str:
        """The tilt convention, ``'level'`` or ``'body'`` (config ``tilt.convention``)."""
        return self.model.tilt.convention

    def priors(self) -> list:
        """The true-value distribution of each coefficient (:func:`mcal.conformity.prior_of`)
        for a risk-based guard band; None each otherwise (nothing else uses them, and
        scipy.stats need not be imported for a run).

        Returns
        -------
        list of scipy.stats distribution or None
            [12].
        """
        if self.decision_rule.consumer_risk is None:
            return [None] * 12
        return [prior_of(self.nominal[i], self.spread[i]) for i in range(12)]


__all__ = ["CampaignSetup"]
