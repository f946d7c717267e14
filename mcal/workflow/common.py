"""What the commands' workflows share: loading a config, and refusing a source a command
cannot honour before any work.
"""

from __future__ import annotations

from ..config import load_config, resolve
from ..config.campaign import Campaign
from ..model.sources import require_honoured


def honoured(command: str, campaign: Campaign) -> None:
    """Refuse, before any work, a config holding a source
    a command cannot honour (:func:`mcal.model.sources.require_honoured`).

    Parameters
    ----------
    command : str
        ``'run'``, ``'budget'``, ``'design'``, ``'calibrate'`` or ``'infer'``.
    campaign : Campaign
        The validated config.

    Raises
    ------
    RegistryError
        One line naming the source, its config key and that the command cannot honour it.
    """
    require_honoured(command, resolve.engine_model(campaign))


def as_campaign(config) -> Campaign:
    """A Campaign from itself, a mapping or a YAML path.

    Parameters
    ----------
    config : Campaign, dict, str or Path
        The config.

    Returns
    -------
    Campaign
        :class:`~mcal.config.campaign.Campaign`, validated.

    Raises
    ------
    ConfigError
        An invalid config (one line naming the key).
    """
    return config if isinstance(config, Campaign) else load_config(config)


__all__ = ["as_campaign", "honoured"]
