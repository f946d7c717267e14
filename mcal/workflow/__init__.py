"""The workflows on top, one module per command: :mod:`.campaign` (``mcal run``),
:mod:`.attribution` (``mcal infer``), :mod:`.calibration` (``mcal calibrate``), and what they
share (:mod:`.common`).

The names below load their module on first use (PEP 562), so that ``mcal run`` does not pay
for the attribution's sampler (emcee) or the certificate's statistics, and each command's
module imports what it needs at its top.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: Public name -> the module of this package that defines it.
_LAZY = {
    "CampaignResult": "campaign",
    "run": "campaign",
    "InferenceResult": "attribution",
    "attribute": "attribution",
    "infer": "attribution",
    "read_units": "attribution",
    "verdict_file": "attribution",
    "RAW_AGREEMENT_SIGMAS": "attribution",
    "CalibrationResult": "calibration",
    "calibrate": "calibration",
    "lab_details": "calibration",
}

if TYPE_CHECKING:
    from .attribution import (
        RAW_AGREEMENT_SIGMAS,
        InferenceResult,
        attribute,
        infer,
        read_units,
        verdict_file,
    )
    from .calibration import CalibrationResult, calibrate, lab_details
    from .campaign import CampaignResult, run


def __getattr__(name: str):
    """Load a workflow name's module on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mcal.workflow' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The package's names, the lazy ones included."""
    return sorted({*globals(), *_LAZY})


__all__ = [
    "RAW_AGREEMENT_SIGMAS",
    "CalibrationResult",
    "CampaignResult",
    "InferenceResult",
    "attribute",
    "calibrate",
    "infer",
    "lab_details",
    "read_units",
    "run",
    "verdict_file",
]
