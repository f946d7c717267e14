"""Config validation: every error is one line naming the key path, the bad value and what is
allowed; the CLI exits 1 without a traceback and writes nothing."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest
import yaml

import mcal
from mcal.config import resolve
from mcal.config.campaign import load_config
from mcal.errors import ConfigError

from .conftest import base_config


def mutate(path: str, value, cfg=None):
    """The base config with ``path`` set to ``value`` (a dict of several paths: all)."""
    cfg = base_config() if cfg is None else cfg
    if isinstance(value, Several):
        for p, v in value.items():
            mutate(p, v, cfg)
        return cfg
    keys = path.split(".")
    node = cfg
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    if value is DELETE:
        node.pop(keys[-1])
    else:
        node[keys[-1]] = copy.deepcopy(value)
    return cfg


class Several(dict):
    """Several mutations applied together."""


DELETE = object()

CASES = [
    # (key path, bad value, substrings the message must contain)
    ("tilt.alphaa", 5, ["tilt.alphaa", "unknown key", "alpha, beta, gamma"]),
    ("noize", {"white": 1}, ["noize", "unknown key", "noise"]),
    ("noise.white", "0.1", ["noise.white", "'0.1'", "expected a number"]),
    ("noise.white", True, ["noise.white", "True", "expected a number"]),
    ("noise.white", float("nan"), ["noise.white", "nan", "finite"]),
    ("noise.quantization", float("inf"), ["noise.quantization", "finite"]),
    ("noise.white", -1e-5, ["noise.white", "-1e-05", ">= 0"]),
    ("tilt.alpha", {"dist": "normal", "sigma": -5}, ["tilt.alpha.sigma", "-5", ">= 0"]),
    (
        "tilt.alpha",
        {"dist": "uniform", "low": 10, "high": -10},
        ["tilt.alpha", "low = 10", "high = -10", "low must be <= high"],
    ),
    (
        "tilt.alpha",
        {"dist": "truncnormal", "sigma": 1, "low": 3, "high": 3},
        ["tilt.alpha", "low < high"],
    ),
    ("tilt.alpha", {"dist": "gauss", "sigma": 1}, ["tilt.alpha", "'gauss'", "normal, uniform"]),
    ("tilt.alpha", "big", ["tilt.alpha", "'big'", "number or a distribution"]),
    (
        "tilt.alpha",
        {"dist": "normal", "sigma": 1, "mu": 0},
        ["tilt.alpha.mu", "unknown key", "mean, sigma"],
    ),
    ("tilt.convention", "table", ["tilt.convention", "'table'", "'body' or 'level'"]),
    ("tilt.unit", "mrad", ["tilt.unit", "'mrad'", "arcsec"]),
    ("tilt.equal", 5, ["either equal", "not both"]),
    ("scheme", [], ["scheme", "at least 1"]),
    ("scheme", ["UNW", "UNE", "DNE"], ["scheme", "UNE", "left-handed", "UNW", "USE"]),
    ("scheme", ["UNW", "DNE", "NUE", "NDW"], ["scheme", "rank 3", "k1_z", "E_xz"]),
    ("scheme", "twelve", ["scheme", "unknown scheme 'twelve'", "xu2019", "twelve-180"]),
    ("scheme", 12, ["scheme", "12", "scheme name or a list"]),
    ("monte_carlo.samples", 0, ["monte_carlo.samples", "0", ">= 1"]),
    ("monte_carlo.samples", -5, ["monte_carlo.samples", ">= 1"]),
    ("monte_carlo.samples", 2.5, ["monte_carlo.samples", "2.5", "integer"]),
    (
        "monte_carlo.chunk",
        Several(
            {"monte_carlo.chunk": 10**12, "monte_carlo.samples": 10**12, "output.samples": False}
        ),
        ["monte_carlo.chunk", "use a chunk of at most"],
    ),
    ("unit.k0", [0, 0], ["unit.k0", "3 entries"]),
    ("unit.k1", [1, 0, 1], ["unit.k1", "scale factor of 0"]),
    ("unit.form", "si", ["unit.form", "'output' or 'normalised'"]),
    ("unit.E", {"xx": 1e-3}, ["unit.E.xx", "unknown key", "xy, xz"]),
    ("unit.spread", {"k2": {"dist": "normal", "sigma": 1}}, ["unit.spread", "'k2'"]),
    (
        "tolerances",
        Several({"tolerances": {"E": {"rel": 0.1}}, "unit.E": {"xz": 1e-5}}),
        ["E_xy", "relative tolerance", "nominal is 0", "abs"],
    ),
    ("tolerances", {"k1": {"abs": 1, "rel": 1}}, ["tolerances.k1", "exactly one"]),
    ("tolerances", {"k1": {"abs": 0}}, ["tolerances.k1.abs", "> 0"]),
    ("tolerances", {"bias": {"abs": 1}}, ["tolerances", "'bias'"]),
    ("name", "my demo", ["name", "'my demo'", "letters, digits"]),
    ("name", DELETE, ["name", "missing required key"]),
    ("seed", -1, ["seed", ">= 0"]),
    ("sweep", {"tilt": []}, ["sweep.tilt", "at least 1"]),
    ("sweep", {"tilt": [1, 2]}, ["sweep.tilt", "alpha", "name the swept angle"]),
    ("output.samples", "yes", ["output.samples", "true or false"]),
]


@pytest.mark.parametrize(("path", "value", "expected"), CASES, ids=[c[0] for c in CASES])
def test_config_errors_name_key_value_and_what_is_allowed(path, value, expected):
    with pytest.raises(ConfigError) as e:
        load_config(mutate(path, value))
    msg = str(e.value)
    assert "\n" not in msg
    for part in expected:
        assert part in msg, (part, msg)


def test_valid_config_loads_with_defaults():
    c = load_config(base_config())
    assert c.spec.monte_carlo.chunk == 16384
    assert c.output_dir.as_posix() == "reports/test"
    assert resolve.scheme(c).n_positions == 12


def test_yaml_reads_exponents_without_a_dot(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("name: t\nnoise: {white: 1e-5}\nmonte_carlo: {samples: 1e3}\n")
    c = load_config(p)
    assert c.spec.noise.white == 1e-5
    assert c.spec.monte_carlo.samples == 1000


def test_yaml_syntax_error_names_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: t\nnoise: {white: [1, 2\n")
    with pytest.raises(ConfigError, match=r"not valid YAML at line \d+"):
        load_config(p)


def test_missing_file_and_non_mapping(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "none.yaml")
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(p)


def test_disk_check_counts_sweep_values_and_only_what_the_run_keeps(monkeypatch, tmp_path):
    """The per-sample table streams to disk: kept samples (× the sweep values) are checked
    against the free disk where the run stages them, when the run starts — not at loading,
    so a command that keeps no samples (calibrate, infer) is never refused for them.
    """
    import shutil
    from collections import namedtuple

    import mcal
    from mcal.config.resolve import SAMPLE_BYTES

    cfg = base_config(sweep={"tilt": [1, 2, 3]}, tilt={"equal": 0}, monte_carlo={"samples": 10**6})
    c = load_config(cfg)  # loading checks no disk
    assert resolve.sample_table_bytes(c) == 3 * 10**6 * SAMPLE_BYTES
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**12, 0, 10**9))
    with pytest.raises(ConfigError, match=r"× 3 sweep values.*of disk.*--no-samples"):
        mcal.run(c, staging=tmp_path)
    assert list(tmp_path.iterdir()) == []
    cfg["output"] = {"samples": False}
    assert resolve.sample_table_bytes(load_config(cfg)) == 0


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "mcal", *args], capture_output=True, text=True, cwd=cwd
    )


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [CASES[2], CASES[7], CASES[17]],
    ids=["type", "sigma", "left-handed"],
)
def test_cli_config_error_is_one_line_exit_1_nothing_written(tmp_path, path, value, expected):
    cfg = mutate(path, value)
    cfg["output"]["dir"] = str(tmp_path / "out")
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    r = _cli("run", str(p), cwd=tmp_path)
    assert r.returncode == 1
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mcal: error: config error in ")
    assert "Traceback" not in r.stderr
    for part in expected:
        assert part in lines[0]
    assert not (tmp_path / "out").exists()
    # --debug shows the traceback.
    r = _cli("--debug", "run", str(p), cwd=tmp_path)
    assert r.returncode != 0 and "Traceback" in r.stderr


def test_api_and_validate_agree(tmp_path):
    cfg = base_config()
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    r = _cli("validate", str(p), cwd=tmp_path)
    assert r.returncode == 0
    printed = yaml.safe_load(r.stdout)
    assert printed == mcal.load_config(p).resolved()
    assert printed["monte_carlo"]["chunk"] == 16384
