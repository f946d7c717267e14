"""The registry of the measurement (mcal.model): a source registered once reaches all five
commands, a command that cannot honour a source says so in one line, a name registered twice
is refused, and the distributions' consumers hold no class-name branches.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
import yaml
from scipy import stats

from mcal.cli import main
from mcal.config import load_config, resolve
from mcal.conformity import prior_of
from mcal.engine.distributions import DISTRIBUTIONS
from mcal.errors import RegistryError
from mcal.model import sources as model_sources
from mcal.model.registry import Registry
from mcal.physics.turntable import TableDraws
from mcal.workflow.pilot import inference_problem

#: The toy source's relative standard uncertainty of the specific force (a "lift" that scales
#: every position's gravity by 1 + U_TOY·z per calibration, on its own stream).
U_TOY = 3e-4


def _toy(**treatment) -> model_sources.Source:
    words = {c: "toy treatment" for c in model_sources.COMMANDS}
    words.update(treatment)
    return model_sources.force_source(
        "toy_lift",
        "toy lift",
        "test.toy_lift",
        model_sources.TAG_BASE + 0x40,
        lambda table: True,
        lambda errors, rng, P, n: TableDraws(gravity_scale=1 + U_TOY * rng.standard_normal(n)),
        "toy",
        "a toy lift (tests/test_registry.py)",
        9,
        lambda table, P: [(1.0, U_TOY)],
        lambda X, P, n: TableDraws(gravity_scale=X[0]),
        lambda refs: "a toy reference (tests/test_registry.py)",
        words,
    )


@pytest.fixture
def toy():
    src = model_sources.register(_toy())
    yield src
    model_sources.SOURCES.unregister(src.name)


def _demo(**extra) -> dict:
    cfg = yaml.safe_load(open("configs/demo.yaml"))
    cfg["monte_carlo"] = {"samples": 20000, "budget_samples": 20000}
    cfg["output"] = {"samples": False}
    cfg.update(extra)
    return cfg


def test_a_toy_source_registered_once_reaches_all_five_commands(toy):
    """One registration (tests/test_registry.py's toy lift) and the source is drawn by the
    engine (run), has a budget line (budget), moves the design's risks (design), is a Type B
    term of the certificate (calibrate) and a marginalised covariance of attribution (infer).
    Its closed form: a relative scale error of the specific force moves k1 by k1·U_TOY, so
    its u(k1)/k1 is U_TOY (the certificate's first order; the budget's Monte Carlo to its
    relative standard error 1/√(2·20 000) = 0.5 %, here 3 %).
    """
    import mcal
    from mcal.analysis.design import design
    from mcal.engine.simulate import simulate

    campaign = load_config(_demo())
    model = resolve.engine_model(campaign)
    assert "toy_lift" in [s.name for s in model_sources.present(model)]
    # run: the engine draws it; alone (crn) it gives u(k1)/k1 = U_TOY
    alone = simulate(replace(model, crn=frozenset({"toy_lift"})), 20000, 5, 0)
    k1 = resolve.nominal(campaign)[3]
    assert alone.errors.std[3] / k1 == pytest.approx(U_TOY, rel=0.03)
    without = simulate(replace(model, crn=frozenset({"white"})), 20000, 5, 0)
    assert without.errors.std[3] < 0.1 * alone.errors.std[3]
    # budget: its own line, named by the registry's label, the same closed form
    res = mcal.run(campaign)
    entry = res.summary["results"][0]
    labels = {s["name"]: s["label"] for s in entry["budget_sources"]}
    assert labels["toy_lift"] == "toy lift"
    line = entry["coefficients"]["k1_x"]["budget"]["toy_lift"]
    assert line["u_mc"] / k1 == pytest.approx(U_TOY, rel=0.03)  # the Monte Carlo's
    # the GUM's: central differences of a map linear in the scale are exact to rounding
    # (measured 9e-13 relative), so 1e-9 leaves only floating-point room
    assert line["u_first"] / k1 == pytest.approx(U_TOY, rel=1e-9)
    # design: a 3e-4 scale error against a 50 ppm k1 tolerance fails most units
    with_toy = design(resolve.campaign_setup(campaign), ["twelve-180"], specs=(0.0,), samples=4000)
    model_sources.SOURCES.unregister("toy_lift")
    try:
        level = design(
            resolve.campaign_setup(load_config(_demo())), ["twelve-180"], specs=(0.0,), samples=4000
        )
    finally:
        model_sources.register(toy)
    rate = with_toy.schemes["twelve-180"].risks[0].pass_.rate
    assert rate < 0.5 * level.schemes["twelve-180"].risks[0].pass_.rate
    # calibrate: a Type B line with the closed form
    cal = mcal.calibrate(_demo(), "configs/demo-station.csv", attribution=False)
    unit = cal.units[0]
    line = {b.short: b for b in unit.budget}["toy"]
    assert line.type == "B"
    for axis in "xyz":
        k1 = unit.coefficients[f"k1_{axis}"].value
        assert line.u[f"k1_{axis}"] == pytest.approx(abs(k1) * U_TOY, rel=0.03)
    # infer: its second moment in the covariance attribution marginalises
    problem = inference_problem(load_config(_demo()))
    assert "toy" in [t.short for t in problem.table]


def test_a_source_a_command_cannot_honour_is_one_line_and_writes_nothing(tmp_path, capsys):
    src = model_sources.register(_toy(calibrate=None))
    try:
        cfg = tmp_path / "c.yaml"
        cfg.write_text(yaml.safe_dump(_demo()))
        out = tmp_path / "out"
        code = main(["calibrate", str(cfg), "--raw", "configs/demo-station.csv", "-o", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
    finally:
        model_sources.SOURCES.unregister(src.name)
    assert code == 1
    assert len(err) == 1 and "cannot honour" in err[0] and "'toy_lift'" in err[0], err
    assert "test.toy_lift" in err[0] and "calibrate" in err[0]
    assert not out.exists() or not any(out.iterdir())


def test_a_name_registered_twice_is_refused_and_the_registry_is_unchanged(capsys):
    before = dict(model_sources.SOURCES)
    with pytest.raises(RegistryError, match="'wobble' is registered twice"):
        model_sources.register(replace(_toy(), name="wobble", tag=model_sources.TAG_BASE + 0x41))
    with pytest.raises(RegistryError, match="stream tag"):
        model_sources.register(replace(_toy(), tag=model_sources.SOURCES["gravity"].tag))
    with pytest.raises(RegistryError, match="'normal' is registered twice"):
        DISTRIBUTIONS.register("normal", DISTRIBUTIONS["uniform"])
    with pytest.raises(RegistryError, match="registered twice"):
        DISTRIBUTIONS["fixed"] = DISTRIBUTIONS["normal"]
    with pytest.raises(RegistryError, match="'uniform' is registered twice"):
        DISTRIBUTIONS.update({"uniform": DISTRIBUTIONS["normal"]})  # no silent replacement
    assert DISTRIBUTIONS.setdefault("normal", DISTRIBUTIONS["fixed"]).__name__ == "Normal"
    assert dict(model_sources.SOURCES) == before
    assert DISTRIBUTIONS["normal"].__name__ == "Normal"
    with pytest.raises(
        RegistryError, match="declares no treatment for budget, design, calibrate, infer"
    ):
        model_sources.Source("x", "x", "x", 1, "noise", lambda m: False, {"run": "a"})


def test_every_source_declares_every_command_and_the_engine_streams_are_distinct():
    tags = [s.tag for s in model_sources.SOURCES.values()]
    assert len(set(tags)) == len(tags)
    for s in model_sources.SOURCES.values():
        assert set(s.treatment) == set(model_sources.COMMANDS)
        # every source is honoured by every command, except the IEEE 1293 terms, which
        # mcal infer does not model yet (it refuses a config with one)
        refused = {c for c in model_sources.COMMANDS if not s.treatment[c]}
        assert refused == ({"infer"} if s.kind == "term" else set()), s.name
    streams = [s.calibration_stream for s in model_sources.force_sources()]
    assert streams == sorted(set(streams))
    assert Registry("thing", [("a", 1)]) == {"a": 1}


@dataclass(frozen=True)
class Laplace:
    """A distribution written as one class, outside mcal (the consumers take it unchanged)."""

    mean: float
    b: float
    is_fixed = False

    def sample(self, rng, n):
        return rng.laplace(self.mean, self.b, n)

    def moments(self):
        return self.mean, math.sqrt(2.0) * self.b

    def true_value(self, nominal):
        return stats.laplace(nominal + self.mean, self.b)


def test_a_new_distribution_is_one_class_with_no_branches_in_its_consumers():
    """budget.moments and conformity.prior_of read the distribution's own methods (they
    branched on class names): a class defined here, unknown to mcal, goes through both, and
    the built-ins give their closed forms.
    """
    from mcal.analysis.budget import moments
    from mcal.engine.distributions import Fixed, Normal, TruncNormal, Uniform

    lap = Laplace(0.5, 2.0)
    assert moments(lap) == (0.5, math.sqrt(8.0))
    p = prior_of(10.0, lap)
    assert p.mean() == pytest.approx(10.5) and p.std() == pytest.approx(math.sqrt(8.0))
    assert moments(None) == (0.0, 0.0) and prior_of(3.0, None) == 3.0
    assert moments(Fixed(2.0)) == (2.0, 0.0) and prior_of(1.0, Fixed(2.0)) == 3.0
    assert moments(Normal(1.0, 2.0)) == (1.0, 2.0)
    assert moments(Uniform(-1.0, 3.0)) == pytest.approx((1.0, 4.0 / math.sqrt(12.0)))
    assert prior_of(0.0, Uniform(1.0, 1.0)) == 1.0 and prior_of(0.0, Normal(1.0, 0.0)) == 1.0
    # truncated normal on [0, ∞) in effect: the half-normal's closed forms
    m, s = moments(TruncNormal(0.0, 1.0, 0.0, 50.0))
    assert m == pytest.approx(math.sqrt(2 / math.pi), rel=1e-9)
    assert s == pytest.approx(math.sqrt(1 - 2 / math.pi), rel=1e-9)
    rng = np.random.default_rng(0)
    x = prior_of(5.0, TruncNormal(0.0, 1.0, 0.0, 50.0)).rvs(size=200_000, random_state=rng)
    assert x.min() >= 5.0 and x.mean() == pytest.approx(5 + math.sqrt(2 / math.pi), abs=0.01)


def test_the_budget_labels_come_from_the_registry(tmp_path):
    """Each budget source in summary.json carries the registry's label."""
    cfg = yaml.safe_load(open("configs/budget-navgrade.yaml"))
    cfg["monte_carlo"] = {"samples": 20000, "budget_samples": 20000}
    cfg["output"] = {"samples": False, "dir": str(tmp_path / "b")}
    import mcal

    summary = mcal.run(cfg).summary
    sources = summary["results"][0]["budget_sources"]
    assert [s["name"] for s in sources] == [
        "alpha", "beta", "gamma", "white", "quantization",
        "position_error", "wobble", "orthogonality", "gravity",
    ]  # fmt: skip
    for s in sources:
        assert s["label"] == model_sources.SOURCES[s["name"]].label
    json.dumps(summary)
