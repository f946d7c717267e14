"""Runtime options (mcal.runtime): set once at the API's entry, a context manager as well;
the environment read only at the command line's entry."""

from __future__ import annotations

import pytest
import yaml

import mcal
from mcal import runtime
from mcal.cli import main
from mcal.errors import ConfigError
from mcal.parallel import resolve_workers

from .conftest import base_config


def test_options_set_for_the_process_or_for_a_block_and_refuse_bad_values():
    assert runtime.get("workers") is None
    with mcal.options(workers=3, kernel="numpy") as opts:
        assert runtime.get("workers") == 3 and runtime.get("kernel") == "numpy"
        assert resolve_workers("auto") == 3 and resolve_workers(1) == 3
        assert "workers=3" in repr(opts)
        with mcal.options(workers=1):
            assert resolve_workers(4) == 1
        assert runtime.get("workers") == 3
    assert runtime.get("workers") is None and runtime.get("kernel") is None
    assert resolve_workers(2) == 2
    opts = mcal.options(workers=2)  # without a block: from here on
    try:
        assert runtime.get("workers") == 2
    finally:
        opts.__exit__(None, None, None)
    assert runtime.get("workers") is None
    for bad, match in (
        ({"workers": 0}, r"^mcal.options\(workers\) = 0: allowed: a whole number >= 1"),
        ({"workers": True}, r"mcal.options\(workers\) = True"),
        ({"malloc_tuning": "yes"}, r"mcal.options\(malloc_tuning\) = 'yes': allowed: True"),
        ({"speed": 11}, r"no option 'speed'; allowed: kernel, malloc_tuning, workers"),
    ):
        with pytest.raises(ConfigError, match=match):
            mcal.options(**bad)
    assert runtime.get("workers") is None and runtime.get("malloc_tuning") is None


def test_the_environment_is_read_at_the_command_line_only(tmp_path, capsys, monkeypatch):
    """MCAL_WORKERS / MCAL_KERNEL / MCAL_MALLOC_TUNING: the API ignores them; the command line
    takes them, and a bad value is one line naming the variable, exit 1, nothing written."""
    monkeypatch.setenv("MCAL_WORKERS", "0")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(base_config(monte_carlo={"samples": 500})))
    assert mcal.run(str(cfg)).summary["samples"] == 500  # the API: not read
    out = tmp_path / "out"
    assert main(["run", str(cfg), "-o", str(out), "--no-report"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["mcal: error: MCAL_WORKERS = '0': allowed: a whole number >= 1"]
    assert not out.exists()
    monkeypatch.setenv("MCAL_WORKERS", "1")
    monkeypatch.setenv("MCAL_MALLOC_TUNING", "maybe")
    assert main(["run", str(cfg), "-o", str(out), "--no-report"]) == 1
    assert "MCAL_MALLOC_TUNING = 'maybe': allowed: 0 or 1" in capsys.readouterr().err
    monkeypatch.setenv("MCAL_MALLOC_TUNING", "0")
    assert main(["run", str(cfg), "-o", str(out), "--no-report"]) == 0
    assert runtime.get("workers") is None and not runtime.owned()  # given back after main()
