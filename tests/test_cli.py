"""The command line against the Python API: same numbers, the files DESIGN §3 names."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

import mcal
from mcal.cli import main
from mcal.physics.schemes import SCHEMES

from .conftest import base_config


def strip_run_info(summary: dict) -> dict:
    s = dict(summary)
    s.pop("run_info")
    s.pop("source")
    s.pop("overrides")
    return s


@pytest.fixture
def config_file(tmp_path):
    cfg = base_config(sweep={"tilt": [5, 50]}, tilt={"convention": "level", "equal": 0})
    cfg["scheme"] = "twelve-180"
    cfg["output"]["dir"] = str(tmp_path / "out")
    p = tmp_path / "campaign.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def test_cli_run_writes_summary_and_samples_matching_the_api(config_file, tmp_path, capsys):
    assert main(["run", str(config_file), "--no-report"]) == 0
    out = capsys.readouterr().out
    assert "pass rate" in out and "summary.json" in out
    folder = tmp_path / "out"
    summary = json.loads((folder / "summary.json").read_text())
    samples = pd.read_parquet(folder / "samples.parquet")
    api = mcal.run(mcal.load_config(config_file))
    assert strip_run_info(summary) == strip_run_info(json.loads(json.dumps(api.summary)))
    pd.testing.assert_frame_equal(samples, api.samples)
    assert summary["sweep"] == {"angle": "equal", "values": [5.0, 50.0], "unit": "arcsec"}
    # No temporary files are left behind; the manifest lists what the run wrote.
    assert sorted(p.name for p in folder.iterdir()) == [
        "config.yaml",
        "manifest.json",
        "preview.parquet",
        "samples.parquet",
        "summary.json",
    ]


def test_cli_overrides_samples_seed_and_output(config_file, tmp_path):
    other = tmp_path / "other"
    assert (
        main(
            [
                "run",
                str(config_file),
                "-o",
                str(other),
                "--samples",
                "300",
                "--seed",
                "5",
                "--no-report",
            ]
        )
        == 0
    )
    summary = json.loads((other / "summary.json").read_text())
    assert summary["samples"] == 300 and summary["seed"] == 5
    assert summary["overrides"] == {"samples": 300, "seed": 5, "output_dir": str(other)}
    api = mcal.run(mcal.load_config(config_file).with_overrides(samples=300, seed=5))
    assert summary["results"] == json.loads(json.dumps(api.summary["results"]))
    assert not (tmp_path / "out").exists()


def test_cli_bad_override_is_a_one_line_error(config_file, capsys):
    assert main(["run", str(config_file), "--samples", "0", "--no-report"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("mcal: error:") and "monte_carlo.samples = 0" in err
    assert "\n" not in err


def test_cli_schemes_lists_every_named_scheme_with_positions(capsys):
    assert main(["schemes"]) == 0
    out = capsys.readouterr().out
    for name, info in SCHEMES.items():
        assert f"{name}: {len(info.codes)} positions" in out
    assert "UNW  u = [+1  0  0] g" in out


def test_cli_reproduce_prints_six_columns_and_deviations(capsys):
    assert main(["reproduce", "xu2019"]) == 0
    out = capsys.readouterr().out
    for col in ("Δk0_x", "Δk1_x", "Δk0_y", "Δk1_y", "Δk0_z", "Δk1_z"):
        assert col in out
    assert "max|dev|" in out and "E_xz relative error 32 %" in out


def test_cli_bench_json_has_the_contract_keys():
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mcal",
            "bench",
            "--json",
            "--no-inference",
            "--samples",
            "20000",
            "--naive-samples",
            "200",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    data = json.loads(r.stdout)
    for key in (
        "engine_per_s",
        "naive_per_s",
        "rng_bound_per_s",
        "ratio_naive",
        "ratio_rng_bound",
        "peak_rss_mb",
        "full_engine_per_s",
        "full_rng_bound_per_s",
        "full_naive_per_s",
        "parallel_engine_per_s",
        "full_parallel_engine_per_s",
        "parallel_cold_engine_per_s",
        "parallel_pool_start_s",
        "parallel_workers",
        "startup_over_bare_s",
        "numpy_engine_per_s",
        "full_numpy_engine_per_s",
    ):
        assert key in data
    # numba is in the test extras: the engine rows are the compiled kernel's, the numpy rows
    # the same engine without it
    assert data["engine_kernel"] == "numba"
    # What the numbers must mean, loose enough for a loaded CI machine: the vectorised engine
    # is far faster than the per-calibration loop (≈80× at this size here, ≈200× at the full
    # bench size; a per-sample engine would be ≈1×) and cannot beat the bare generation of
    # its own random numbers (a bound that is not a bound would show a ratio above 1).
    assert data["ratio_naive"] > 10
    assert 0.02 < data["ratio_rng_bound"] < 1.2
    assert data["full_ratio_naive"] > 5  # the full path forms 36 outputs per calibration
    assert 0.02 < data["full_ratio_rng_bound"] < 1.2
    assert 20 < data["peak_rss_mb"] < 4000  # the interpreter with numpy, not a leak


class _Counting:
    """A generator that counts the variates it hands out, by kind."""

    def __init__(self, rng, counts):
        self.rng, self.counts = rng, counts

    def __getattr__(self, name):
        method = getattr(self.rng, name)

        def counted(*args, **kw):
            out = method(*args, **kw)
            kind = "uniform" if name in ("random", "uniform") else "normal"
            self.counts[kind] = self.counts.get(kind, 0) + np.size(out)
            return out

        return counted


@pytest.mark.parametrize("path", ["fast", "full"])
def test_the_random_number_bound_draws_exactly_the_engines_variates(monkeypatch, path):
    """The bench's ratio_rng_bound means "the engine against the bare generation of its own
    random numbers" only if rng_bound draws what the engine draws: the same number of normal
    and uniform variates, block by block, on both paths (counted through the generators)."""
    from dataclasses import replace

    import mcal.bench as bench
    import mcal.engine.simulate as engine

    real = engine.block_rng
    n = 3 * engine.BLOCK + 100
    model = bench.bench_model()
    if path == "full":
        model = replace(model, path="full")
    counts: dict[str, dict] = {"engine": {}, "bound": {}}
    monkeypatch.setattr(engine, "block_rng", lambda *a: _Counting(real(*a), counts["engine"]))
    engine.simulate(model, n, seed=0, kernel="numpy")
    monkeypatch.setattr(bench, "block_rng", lambda *a: _Counting(real(*a), counts["bound"]))
    positions = model.scheme.n_positions if path == "full" else 0
    bench.rng_bound(n, positions=positions)
    per = 3 * positions if path == "full" else 12
    assert counts["engine"] == counts["bound"] == {"normal": (2 + per) * n, "uniform": n}


def test_bench_fleet_entry_times_the_fleet_with_and_without_pdfs():
    """``fleet_units_per_s`` (attribution alone) and ``fleet_pdf_units_per_s`` (with the words
    and a PDF per unit) for the same units: both measured, the second the slower (it does the
    first's work and more), and the bench's line states them against the targets."""
    from mcal.bench import bench_fleet, fleet_line

    r = bench_fleet(2)
    assert r["fleet_units"] == 2
    assert 0 < r["fleet_pdf_units_per_s"] < r["fleet_units_per_s"]
    line = fleet_line({**r, "unit_s": 1.0})
    assert "units/s without reports (target >= 10 on 2 workers)" in line
    assert "with their PDFs (target >= 3)" in line and "(target <= 0.5)" in line


def test_bench_inference_entry():
    """The bench's inference entry: one unit converged, its verdict the worked example's."""
    from mcal.bench import bench_inference

    r = bench_inference()
    assert r["inference_converged"] and r["inference_verdict"] == "suspect-turntable"
    assert r["unit_s"] == r["inference_serial_s"] > 0
    assert r["inference_min_ess"] >= 1000
    # Serial and configured runs of the same unit: both timed, their ratio a speed-up
    # (workers > 1) or ≈1 (one CPU); never a slowdown beyond process start-up.
    assert r["inference_workers"] >= 1
    assert r["inference_s"] < 3 * r["inference_serial_s"] + 2.0


def test_naive_loop_and_engine_agree_statistically():
    """The bench's naive reference computes the same physics: error std per coefficient
    within 4 standard errors (normal data: s/√(2n))."""
    from mcal.bench import bench_model, naive_loop
    from mcal.engine.simulate import simulate
    from mcal.physics.model import M_ROW

    m = bench_model()
    n = 3000
    naive = naive_loop(m, n, seed=1).reshape(n, 12)[:, M_ROW].std(axis=0, ddof=1)
    engine = simulate(m, 200000, seed=2).errors.std
    assert all(abs(naive - engine) < 4 * engine / (2 * n) ** 0.5)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_only_on_a_terminal():
    from mcal.commands.common import Progress

    tty, log = _Terminal(), io.StringIO()
    for stream in (tty, log):
        bar = Progress("mcal run x", delay=0.0, stream=stream)
        for done in (0, 5, 10):
            bar(done, 10)
    assert "mcal run x" in tty.getvalue() and "10/10" in tty.getvalue()
    assert log.getvalue() == ""  # a log file or CI gets no control characters


def test_a_run_imports_no_sampler_stats_or_pdf_engine():
    """Start-up: loading a config and running it (no report) imports neither emcee nor
    scipy.stats, matplotlib or WeasyPrint (a fresh interpreter).
    """
    code = (
        "import sys, mcal\n"
        "from tests.conftest import base_config\n"
        "cfg = base_config(monte_carlo={'samples': 1000})\n"
        "mcal.run(cfg)\n"
        "print([m for m in ('emcee', 'scipy.stats', 'matplotlib', 'weasyprint') "
        "if m in sys.modules])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout


def test_a_job_that_ends_within_the_delay_draws_no_bar():
    """The bar shows only once ``commands.common.DELAY`` (1 s) has passed since the command
    began: a job that finishes sooner leaves the terminal clean, one reported after the delay
    draws its bar (the clock moved back, not waited for)."""
    import mcal.commands.common as common

    assert common.DELAY == 1.0
    quick, slow = _Terminal(), _Terminal()
    bar = common.Progress("mcal run x", stream=quick)
    for done in (0, 5, 10):
        bar(done, 10)
    assert quick.getvalue() == ""
    bar = common.Progress("mcal run x", stream=slow)
    bar.started -= 2 * common.DELAY  # the command began two delays ago
    for done in (0, 5, 10):
        bar(done, 10)
    assert "mcal run x" in slow.getvalue() and "10/10" in slow.getvalue()


def test_quiet_turns_the_bar_off(monkeypatch):
    import mcal.commands.common

    tty = _Terminal()
    monkeypatch.setattr(mcal.commands.common, "QUIET", True)
    bar = mcal.commands.common.Progress("mcal run x", delay=0.0, stream=tty)
    for done in (0, 5, 10):
        bar(done, 10)
    assert tty.getvalue() == ""


def test_the_command_line_loads_only_its_parser_until_a_command_runs():
    """`mcal --help` (issue 21: within 0.5 s of a bare interpreter): importing the CLI and
    building its parser imports none of numpy, pandas, scipy, pydantic or yaml."""
    code = (
        "import sys, mcal.cli\n"
        "mcal.cli.build_parser()\n"
        "print([m for m in ('numpy', 'pandas', 'scipy', 'pydantic', 'yaml') if m in sys.modules])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout


def test_every_help_is_within_half_a_second_of_a_bare_interpreter():
    """Best of 3 fresh processes each; the bound is the issue's 0.5 s, generous for what the
    parser costs (0.09 s more than `python -c pass` in mcal bench)."""
    import time

    def best(cmd):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
        return min(times)

    bare = best([sys.executable, "-c", "pass"])
    commands = ["", "run", "infer", "calibrate", "design", "bench", "reproduce", "validate"]
    for name in commands:
        cmd = [sys.executable, "-m", "mcal", *([name] if name else []), "--help"]
        assert best(cmd) - bare < 0.5, name


def _on_a_terminal(args: list[str], cwd, bar_delay: float | None = None) -> str:
    """What a command prints on a real pseudo-terminal of 30 × 100 characters; with
    ``bar_delay``, its progress bars show after that many seconds instead of 1 s."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    pid, fd = pty.fork()
    if pid == 0:  # the child: the command, its stdout and stderr on the terminal
        os.chdir(cwd)
        if bar_delay is None:
            os.execv(sys.executable, [sys.executable, "-m", "mcal", *args])
        code = (
            f"import mcal.commands.common as c; c.DELAY = {bar_delay!r}; "
            "from mcal.cli import entry; entry()"
        )
        os.execv(sys.executable, [sys.executable, "-c", code, *args])
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    out = b""
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:
            break
        if not data:
            break
        out += data
    os.waitpid(pid, 0)
    return out.decode(errors="replace")


def test_a_long_command_draws_its_bar_on_a_terminal_and_quiet_silences_it(tmp_path):
    """mcal design over three schemes: its bar on a terminal, none with --quiet (the bar's
    label and tqdm's percentage are the evidence). The bar shows at once here
    (``commands.common.DELAY`` set to 0 in the command's process), so the test does not
    depend on how fast the machine runs the design (the 1 s default has a test of its own)."""
    root = Path(__file__).resolve().parents[1]
    args = ["design", str(root / "configs/demo.yaml"), "--schemes", "xu2019,twelve-180,six"]
    args += ["--samples", "20000", "--no-report"]
    shown = _on_a_terminal([*args, "-o", str(tmp_path / "a")], tmp_path, bar_delay=0.0)
    assert "mcal design demo" in shown and "100%" in shown, shown[-500:]
    quiet = _on_a_terminal(["--quiet", *args, "-o", str(tmp_path / "b")], tmp_path, 0.0)
    assert "mcal design demo" not in quiet and "recommended" in quiet
