"""Issue 23 item 3: a Campaign is the validated spec and its identity, nothing else; the engine
model and the analysis set-up are pure resolvers of it (mcal.config.resolve), and the analysis
layer reads the resolved record, never a Campaign."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import mcal
from mcal.analysis.setup import CampaignSetup
from mcal.config import resolve
from mcal.config.campaign import MOVED, Campaign

#: What a Campaign may have: its fields, its identity and its checks.
IDENTITY = {
    "spec", "source", "source_sha256", "overrides",  # the fields
    "name", "sha256", "resolved", "resolved_yaml", "output_dir", "folder",  # its identity
    "with_overrides", "check",  # a copy validated again; the meaning checks
}  # fmt: skip


def test_a_campaign_holds_the_spec_and_its_identity_and_nothing_else():
    """Its dataclass fields are the spec and its identity, its public names are IDENTITY, and
    every view it once had is an AttributeError in one line naming the resolver to call."""
    assert {f.name for f in dataclasses.fields(Campaign)} == {
        "spec", "source", "source_sha256", "overrides"
    }  # fmt: skip
    assert {n for n in dir(Campaign) if not n.startswith("_")} | {
        f.name for f in dataclasses.fields(Campaign)
    } == IDENTITY
    c = mcal.load_config("configs/demo.yaml")
    for name, where in MOVED.items():
        with pytest.raises(AttributeError) as e:
            getattr(c, name)
        message = str(e.value)
        assert "\n" not in message and f"Campaign.{name}" in message and where in message
        # the resolver the message names exists
        m = re.match(r"mcal\.config\.resolve\.(\w+)\(", where)
        if m:
            assert callable(getattr(resolve, m.group(1)))
    with pytest.raises(AttributeError, match="no attribute 'not_a_view'"):
        c.not_a_view  # noqa: B018 - the attribute access is the test


def test_the_resolvers_are_pure_and_agree_with_the_spec(monkeypatch):
    """engine_model and campaign_setup simulate nothing and draw no random numbers (the
    engine's simulate and numpy's generators are replaced by ones that fail), give equal
    values on every call, and their numbers are the config's own, read here from the YAML
    by hand (nominal, limits of the demo's tolerances, the decision rule's k)."""
    import yaml

    import mcal.engine.simulate as engine_simulate

    c = mcal.load_config("configs/demo.yaml")

    def fail(*args, **kwargs):
        raise AssertionError("a resolver simulated or drew random numbers")

    monkeypatch.setattr(engine_simulate, "simulate", fail)
    monkeypatch.setattr(np.random, "default_rng", fail)
    monkeypatch.setattr(np.random, "Generator", fail)
    setup = resolve.campaign_setup(c)
    again = resolve.campaign_setup(c)
    monkeypatch.undo()
    assert isinstance(setup, CampaignSetup)
    for a, b in ((setup.nominal, again.nominal), (setup.limits, again.limits)):
        np.testing.assert_array_equal(a, b)
    assert setup.decision_rule == again.decision_rule and setup.scheme.codes == again.scheme.codes

    raw = yaml.safe_load(open("configs/demo.yaml"))
    unit = raw["unit"]
    nominal = [*unit["k0"], *unit["k1"], *unit["E"].values()]
    np.testing.assert_array_equal(setup.nominal, nominal)
    assert setup.name == raw["name"] and setup.config_sha256 == c.sha256
    assert setup.seed == raw["seed"] and setup.form == unit.get("form", "output")
    assert setup.decision_rule.k == pytest.approx(raw["decision"]["coverage_factor"])
    lower, upper = setup.limits
    half = raw["tolerances"]["k1"]["rel"] * np.abs(nominal[3:6])  # the demo's: relative
    np.testing.assert_allclose(upper[3:6] - setup.nominal[3:6], half, rtol=1e-12)
    np.testing.assert_allclose(setup.nominal[3:6] - lower[3:6], half, rtol=1e-12)
    # the setup's engine model is engine_model's, and its limits are the setup's
    model = resolve.engine_model(c)
    np.testing.assert_array_equal(model.lower, lower)
    np.testing.assert_array_equal(setup.model.upper, upper)
    assert setup.model.tilt == model.tilt and setup.convention == raw["tilt"]["convention"]


def test_the_analysis_layer_never_names_a_campaign_or_the_config():
    """No module of mcal/analysis imports mcal.config, not even for type checking (the layer
    rule lets TYPE_CHECKING imports through; this test does not)."""
    root = Path(mcal.__file__).parent / "analysis"
    offenders = [
        str(p.relative_to(root.parent))
        for p in root.rglob("*.py")
        if re.search(
            r"^\s*(from\s+(\.\.+|mcal\.)config\b|import\s+mcal\.config)", p.read_text(), re.M
        )
    ]
    assert offenders == []
