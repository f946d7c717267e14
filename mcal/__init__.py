"""mcal — uncertainty of accelerometer multi-position calibration on tilted turntables.

Python API::

    import mcal
    campaign = mcal.load_config("configs/demo.yaml")
    result = mcal.run(campaign)
    result.samples      # pandas DataFrame (DESIGN §3 columns), None if output.samples is false
    result.summary      # dict, the content of summary.json

The names below are loaded on first use (PEP 562), so that ``import mcal.cli`` — and with
it ``mcal --help`` — does not pay for numpy, pandas, scipy and pydantic.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from ._version import __version__

#: Public name -> the module that defines it.
_LAZY = {
    "Campaign": "mcal.config",
    "load_config": "mcal.config",
    "ConfigError": "mcal.errors",
    "InputError": "mcal.errors",
    "McalError": "mcal.errors",
    "CalibrationResult": "mcal.workflow",
    "CampaignResult": "mcal.workflow",
    "attribute": "mcal.workflow",
    "calibrate": "mcal.workflow",
    "infer": "mcal.workflow",
    "run": "mcal.workflow",
    "options": "mcal.runtime",
}

if TYPE_CHECKING:
    from .config import Campaign, load_config
    from .errors import ConfigError, InputError, McalError
    from .runtime import options
    from .workflow import CalibrationResult, CampaignResult, attribute, calibrate, infer, run


def __getattr__(name: str):
    """Load a public name of the API on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mcal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups do not come back here
    return value


def __dir__() -> list[str]:
    """The module's names, the lazy ones included."""
    return sorted({*globals(), *_LAZY})


__all__ = [
    "CalibrationResult",
    "Campaign",
    "CampaignResult",
    "ConfigError",
    "InputError",
    "McalError",
    "__version__",
    "attribute",
    "calibrate",
    "infer",
    "load_config",
    "options",
    "run",
]
