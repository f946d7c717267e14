"""Campaign configuration: YAML loading, the pydantic schema, and resolution to a model."""

from .campaign import Campaign, load_config

__all__ = ["Campaign", "load_config"]
