"""What the commands' workflows share: loading a config, and refusing a source a command
cannot honour before any work.
"""

from __future__ import annotations

from ..config import load_config
from ..config.campaign import Campaign
from ..model.sources import require_honoured


def honoured(command: str, campaign: Campaign) -> None:
    """A one-line error before any work when the config holds a source ``command`` cannot
    honour (:func:`mcal.model.sources.require_honoured`).
    """
    require_honoured(command, campaign.simulation_model())


def as_campaign(config) -> Campaign:
    """A :class:`~mcal.config.campaign.Campaign` from itself, a mapping or a YAML path."""
    return config if isinstance(config, Campaign) else load_config(config)


__all__ = ["as_campaign", "honoured"]
