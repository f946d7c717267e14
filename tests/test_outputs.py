"""Output folders (issue 'Foundations', item 3): a run owns its folder — every file it wrote
is in manifest.json with its SHA-256 and size; files of the previous run that this one does
not write are removed (only those its manifest names), anything else is left and reported;
a folder that cannot be written is a one-line error before any computation."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import time

import yaml

from mcal.cli import main

from .conftest import base_config


def _config(tmp_path, **changes):
    cfg = base_config(**changes)
    cfg["output"]["dir"] = str(tmp_path / "out")
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def test_manifest_lists_every_file_with_its_hash(tmp_path):
    cfg = _config(tmp_path)
    assert main(["run", str(cfg), "--no-report"]) == 0
    out = tmp_path / "out"
    m = json.loads((out / "manifest.json").read_text())
    names = {p.name for p in out.iterdir()} - {"manifest.json"}
    expected = {"summary.json", "config.yaml", "preview.parquet", "samples.parquet"}
    assert set(m["files"]) == names == expected
    for name, e in m["files"].items():
        data = (out / name).read_bytes()
        assert e["sha256"] == hashlib.sha256(data).hexdigest() and e["bytes"] == len(data)
    assert m["run"]["command"] == "run" and m["run"]["name"] == "test"


def test_a_rerun_removes_the_previous_runs_files_it_does_not_write(tmp_path, capsys):
    cfg = _config(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(cfg)]) == 0
    assert (out / "samples.parquet").exists() and (out / "report.pdf").exists()
    (out / "notes.txt").write_text("an engineer's own file")
    capsys.readouterr()
    assert main(["run", str(cfg), "--no-samples", "--no-report"]) == 0
    text = capsys.readouterr().out
    assert not (out / "samples.parquet").exists() and not (out / "report.pdf").exists()
    assert "removed" in text and "samples.parquet" in text and "report.pdf" in text
    assert (out / "notes.txt").exists() and "left alone" in text and "notes.txt" in text
    m = json.loads((out / "manifest.json").read_text())
    assert "samples.parquet" not in m["files"] and "notes.txt" not in m["files"]


def test_infer_removes_the_previous_units_pdfs(tmp_path):
    """A stale acceptance PDF of a unit the new verdict.json does not list must not remain."""
    rows = open("configs/xu2019-measured.csv").read().splitlines()
    both = tmp_path / "both.csv"
    both.write_text("\n".join(r for r in rows if not r.startswith("SN-B")) + "\n")
    only_a = tmp_path / "a.csv"
    only_a.write_text("\n".join(r for r in rows if not r.startswith(("SN-B", "SN-C"))) + "\n")
    out = tmp_path / "inf"
    cfg = "configs/xu2019-attribution.yaml"
    assert main(["infer", cfg, "--measured", str(both), "-o", str(out)]) == 0
    assert (out / "acceptance_SN-C.pdf").exists()
    assert main(["infer", cfg, "--measured", str(only_a), "-o", str(out), "--no-report"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "manifest.json",
        "posterior_SN-A.parquet",
        "verdict.json",
    ]


def test_an_unwritable_output_folder_is_one_line_before_any_computation(tmp_path):
    cfg = _config(tmp_path, monte_carlo={"samples": 10_000_000})  # seconds of work if it ran
    a_file = tmp_path / "afile"
    a_file.write_text("x")
    for bad in (str(a_file), str(a_file / "sub"), "/dev/null/x", "/proc/mcal-out"):
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "mcal", "run", str(cfg), "-o", bad, "--no-samples"],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 1, (bad, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and bad in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
        assert time.perf_counter() - t0 < 5.0  # refused before the 10⁷ calibrations
    assert not (tmp_path / "out").exists()


def test_a_full_or_read_only_folder_names_the_path_and_the_systems_reason(
    tmp_path, capsys, monkeypatch
):
    """The claim's probe write fails as on a full disk (ENOSPC) or a read-only mount
    (EROFS): one line with the -o path and the system's text, never blamed on
    monte_carlo.samples; nothing is left behind."""
    import errno
    import os

    import mcal.io.folder as folder_module

    cfg = _config(tmp_path)
    out = tmp_path / "full"
    for code in (errno.ENOSPC, errno.EROFS, errno.EACCES):

        def refuse(fd, code=code):
            raise OSError(code, os.strerror(code))

        monkeypatch.setattr(folder_module.os, "fsync", refuse)
        assert main(["run", str(cfg), "-o", str(out)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"-o {out}: cannot write there ({os.strerror(code)})" in err
        assert "monte_carlo" not in err
        assert not out.exists()


def test_the_disk_check_is_mcal_runs_alone(tmp_path, capsys, monkeypatch):
    """Only `mcal run` keeps samples, so only it is refused for their disk space — after
    the folder's claim, naming monte_carlo.samples; `mcal calibrate` of the same config
    (samples: 100000 kept by its runs) is not refused."""
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**12, 0, 10**6))
    demo = "configs/demo.yaml"
    out = tmp_path / "cal"
    args = ["--raw", "configs/demo-station.csv", "-o", str(out), "--no-report"]
    assert main(["calibrate", demo, *args, "--no-attribution"]) == 0
    assert (out / "calibration.json").exists()
    capsys.readouterr()
    assert main(["run", demo, "-o", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "monte_carlo.samples = 100000" in err and "--no-samples" in err
    assert not (tmp_path / "run").exists()


def test_another_commands_folder_is_refused_before_any_work_and_replace_takes_it(tmp_path, capsys):
    """A folder that `mcal run` wrote is refused to `mcal calibrate` (one line naming the
    command, -o and --replace), and nothing of it changes; with --replace the run's files
    are removed once the calibration's are in place."""
    cfg = _config(tmp_path, monte_carlo={"samples": 2000})
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--no-report"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    demo = ["calibrate", "configs/demo.yaml", "--raw", "configs/demo-station.csv"]
    demo += ["-o", str(out), "--no-report", "--no-attribution"]
    t0 = time.perf_counter()
    assert main(demo) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds the results of 'mcal run'" in err
    assert "-o DIR" in err and "--replace" in err
    assert time.perf_counter() - t0 < 5
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main([*demo, "--replace"]) == 0
    names = {p.name for p in out.iterdir()}
    assert "calibration.json" in names and "summary.json" not in names
    m = json.loads((out / "manifest.json").read_text())
    assert m["run"]["command"] == "calibrate"


def test_report_may_rebuild_a_runs_report_but_reproduce_may_not_take_its_folder(tmp_path, capsys):
    cfg = _config(tmp_path, monte_carlo={"samples": 2000})
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--no-report"]) == 0
    assert main(["report", str(out)]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["run"]["command"] == "run" and "report.pdf" in m["files"]
    assert m["rebuilt"]["command"] == "report"
    capsys.readouterr()
    assert main(["reproduce", "xu2019", "-o", str(out)]) == 1
    assert "holds the results of 'mcal run'" in capsys.readouterr().err
