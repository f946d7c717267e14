"""mcal — uncertainty of accelerometer multi-position calibration on tilted turntables.

Python API::

    import mcal
    campaign = mcal.load_config("configs/demo.yaml")
    result = mcal.run(campaign)
    result.samples      # pandas DataFrame (DESIGN §3 columns), None if output.samples is false
    result.summary      # dict, the content of summary.json
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mcal")  # one place: pyproject.toml
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"

from .config import Campaign, load_config  # noqa: E402
from .errors import ConfigError, InputError, McalError  # noqa: E402
from .workflow import CalibrationResult, CampaignResult, attribute, calibrate, infer, run  # noqa: E402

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
    "run",
]
