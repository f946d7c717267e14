"""Shared helpers for the test suite."""

from __future__ import annotations

import copy

import pytest


def base_config(**overrides) -> dict:
    """A small valid campaign mapping; keyword arguments replace top-level sections."""
    cfg = {
        "name": "test",
        "seed": 7,
        "unit": {
            "serial": "SN-TEST",
            "form": "output",
            "k0": [1e-3, -2e-3, 5e-4],
            "k1": [1.0, 1.01, 0.99],
            "E": {"xy": 2e-5, "xz": -1e-5, "yx": 1.5e-5, "yz": 5e-6, "zx": -2e-5, "zy": 1e-5},
        },
        "scheme": "xu2019",
        "tilt": {
            "convention": "body",
            "alpha": {"dist": "normal", "sigma": 10},
            "beta": {"dist": "normal", "sigma": 10},
            "gamma": 0,
        },
        "noise": {"white": 1e-5},
        "tolerances": {"k0": {"abs": 1e-4}, "k1": {"rel": 5e-5}, "E": {"abs": 8e-5}},
        "monte_carlo": {"samples": 2000},
        "output": {"samples": True},
    }
    cfg.update(copy.deepcopy(overrides))
    return cfg


def normal_tilt(convention: str, sigma: float, gamma=0) -> dict:
    """A tilt section with α, β drawn N(0, sigma²) [arcsec] and γ as given."""
    return {
        "convention": convention,
        "alpha": {"dist": "normal", "sigma": sigma},
        "beta": {"dist": "normal", "sigma": sigma},
        "gamma": gamma,
    }


@pytest.fixture
def config_dict():
    return base_config()
