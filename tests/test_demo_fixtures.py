"""The demo's numbers against committed fixtures: a refactor that leaves the model alone must
leave summary.json, verdict.json and calibration.json (with calibration.parquet's per-unit
covariances and residuals) as they were.

The fixtures (tests/fixtures/demo/) are the outputs of the README's demo commands without
PDFs, with the fields that name the run rather than its numbers removed (time, elapsed,
version, output folder, the config hash that includes it). Regenerate them, after a change
that is meant to move the numbers and says so in CHANGELOG, with::

    .venv/bin/python -m tests.test_demo_fixtures

Floats are compared to a relative 1e-6 (``REL``). On one machine the outputs are
bit-identical run to run, but not across machines: on a 2-core AMD EPYC whose numpy has
AVX-512 loops (2026-12-24), the fixtures made on the previous machine differed in five of
calibrate's numbers, ST-03's tilt quantiles, by up to 2.3e-8 relative, with the same
OpenBLAS kernel (Haswell) and identically run to run: the last bits of exp and log feed the
attribution's mode search and importance sampler. 1e-6 covers that 40 times over and is
still far below any change of the model (a Type B term moves u at the per-cent level; the
comparison catches 1e-5, test below).
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import pytest

from mcal.cli import main
from mcal.io.calibration import read_calibration

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).with_name("fixtures") / "demo"
#: command line (relative to the repository root), result file, fixture name
COMMANDS = {
    "run": (
        ["run", "configs/demo.yaml", "--no-report", "--no-samples"],
        "summary.json",
    ),
    "infer": (
        [
            "infer",
            "configs/xu2019-attribution.yaml",
            "--measured",
            "configs/xu2019-measured.csv",
            "--no-report",
        ],
        "verdict.json",
    ),
    "calibrate": (
        ["calibrate", "configs/demo.yaml", "--raw", "configs/demo-station.csv", "--no-report"],
        "calibration.json",
    ),
}
#: fields that identify the run (when, where, which build), not its numbers
VOLATILE_TOP = {"mcal_version", "config_sha256", "source", "overrides", "software"}
VOLATILE_RUN_INFO = {"created_utc", "elapsed_s", "date"}


#: The issue date inside a certificate number (``CAL-20261223-ST-01-f9b35e``): the day the
#: demo ran, not a number of it.
CERTIFICATE_DATE = re.compile(r"-\d{8}-")


def normalised(doc: dict) -> dict:
    """The result document without the fields that name the run rather than its numbers
    (and with the issue date in each certificate number replaced by ``YYYYMMDD``).
    """
    out = {k: v for k, v in doc.items() if k not in VOLATILE_TOP}
    if isinstance(out.get("run_info"), dict):
        out["run_info"] = {k: v for k, v in out["run_info"].items() if k not in VOLATILE_RUN_INFO}
    for u in (out.get("units") or {}).values():
        if isinstance(u, dict) and isinstance(u.get("certificate_id"), str):
            u["certificate_id"] = CERTIFICATE_DATE.sub("-YYYYMMDD-", u["certificate_id"], count=1)
    return out


def produce(command: str, out: Path) -> dict:
    """Run one demo command into ``out`` (from the repository root) and read its result."""
    argv, result = COMMANDS[command]
    assert main([*argv, "-o", str(out)]) == 0
    if command == "calibrate":  # calibration.json with calibration.parquet's per-unit arrays
        return normalised(read_calibration(out).model_dump(mode="json"))
    return normalised(json.loads((out / result).read_text()))


#: the relative tolerance of a float (module docstring: machines, not models, below it)
REL = 1e-6


def differences(a, b, path="", rel=REL) -> list[str]:
    """Where two JSON documents differ (floats to ``rel``), as 'path: a != b' lines."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}/{k}: only in one" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += differences(a[k], b[k], f"{path}/{k}", rel)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in differences(x, y, f"{path}[{i}]", rel)
        ]
    if isinstance(a, float) and isinstance(b, float):
        if (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=rel, abs_tol=0.0):
            return []
        return [f"{path}: {a!r} != {b!r}"]
    return [] if (a == b and type(a) is type(b)) else [f"{path}: {a!r} != {b!r}"]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_the_demos_numbers_are_the_committed_fixtures(command, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    got = produce(command, tmp_path / command)
    want = json.loads((FIXTURES / COMMANDS[command][1]).read_text())
    diff = differences(got, want)
    assert not diff, f"{len(diff)} difference(s), first: " + "; ".join(diff[:5])


def test_the_comparison_catches_a_one_per_cent_change():
    doc = {"a": [1.0, {"u": 0.0044}], "b": "accept"}
    assert differences(doc, doc) == []
    assert differences(doc, {"a": [1.0, {"u": 0.0044 * 1.01}], "b": "accept"})
    assert differences(doc, {"a": [1.0, {"u": 0.0044 * (1 + 1e-5)}], "b": "accept"})
    assert differences(doc, {"a": [1.0, {"u": 0.0044 * (1 + 2.3e-8)}], "b": "accept"}) == []
    assert differences(doc, {"a": [1.0, {"u": 0.0044}], "b": "reject"})
    assert differences(doc, {"a": [1.0], "b": "accept"})


if __name__ == "__main__":  # regenerate the fixtures
    import os
    import tempfile

    os.chdir(ROOT)
    FIXTURES.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, (_, result) in COMMANDS.items():
            doc = produce(name, Path(tmp) / name)
            (FIXTURES / result).write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")
            print(f"wrote {FIXTURES / result}", file=sys.stderr)
