"""The measurement's model, declared once: the registry of sources (:mod:`.sources`) that
the engine, the budget, the design, ``mcal calibrate`` and ``mcal infer`` all read, and the
:class:`.registry.Registry` it and the distributions are made of.
"""

from .registry import Registry
from .sources import SOURCES, Source, present, register, require_honoured

__all__ = ["SOURCES", "Registry", "Source", "present", "register", "require_honoured"]
