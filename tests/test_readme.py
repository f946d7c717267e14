"""The README's "Using it" block, line by line, on a fresh checkout (issue 21, item 1): every
line succeeds, and no line removes or changes what an earlier line of another command wrote.

A fresh checkout is a copy of the files git tracks. The block's Dask line names a placeholder
scheduler (``tcp://host:8786``); the test starts a real one on loopback (docs/scale.md's
recipe) and puts its address there. Nothing else of a line is changed.
"""

from __future__ import annotations

import hashlib
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from .conftest import dask_processes

ROOT = Path(__file__).resolve().parents[1]
PLACEHOLDER = "tcp://host:8786"


def readme_block(title: str = "## Using it") -> list[str]:
    """The shell lines of the first ```sh block after ``title`` (comments removed)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index(title) :]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "no ```sh block in the README's 'Using it' section"
    lines = []
    for line in block.group(1).splitlines():
        command = line.split("#", 1)[0].strip()
        if command:
            lines.append(command)
    return lines


def _fresh_checkout(target: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    for name in filter(None, files):
        src = ROOT / name.decode()
        dst = target / name.decode()
        if src.is_file():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)


def _outputs(checkout: Path) -> dict[str, str]:
    """SHA-256 of every file under reports/ (the README's own file aside)."""
    reports = checkout / "reports"
    return {
        str(p.relative_to(reports)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(reports.rglob("*"))
        if p.is_file() and p.name != "README.md"
    }


def test_readme_block_names_every_command_it_documents():
    lines = readme_block()
    assert all(line.startswith("mcal ") for line in lines), lines
    commands = {shlex.split(line)[1] for line in lines}
    assert {"run", "infer", "calibrate", "design", "reproduce", "bench"} <= commands


def test_every_line_of_using_it_keeps_every_earlier_lines_outputs(tmp_path):
    checkout = tmp_path / "checkout"
    _fresh_checkout(checkout)
    lines = readme_block()
    history: list[tuple[str, dict[str, str]]] = []
    with dask_processes(tmp_path) as (address, _client):
        for line in lines:
            args = shlex.split(line.replace(PLACEHOLDER, address))
            r = subprocess.run(
                [sys.executable, "-m", "mcal", "--quiet", *args[1:]],
                cwd=checkout,
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert r.returncode == 0, f"{line}: {r.stderr}"
            now = _outputs(checkout)
            rewritten = {
                str(Path(name).parent)
                for name, digest in now.items()
                if name.endswith("manifest.json") and history and history[-1][1].get(name) != digest
            }
            for earlier, files in history:
                for name, digest in files.items():
                    assert name in now, f"{line!r} removed {name}, written by {earlier!r}"
                    if str(Path(name).parent) not in rewritten:
                        assert now[name] == digest, f"{line!r} changed {name} of {earlier!r}"
            history.append((line, now))
    # Each writing command wrote a folder of its own, which its manifest names.
    owners = {
        str(Path(name).parent): json.loads((checkout / "reports" / name).read_text())["run"]
        for name in history[-1][1]
        if name.endswith("manifest.json")
    }
    commands = sorted(run["command"] for run in owners.values())
    assert {"run", "infer", "calibrate", "design"} <= set(commands), owners
    assert commands.count("infer") == commands.count("calibrate") == 1, owners
