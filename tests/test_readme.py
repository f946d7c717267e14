"""The README's "Using it" block, line by line, on a fresh checkout (issue 21, item 1): every
line succeeds, and no line removes or changes what an earlier line of another command wrote.
The full run takes 4-6 minutes (the block holds both benchmarks), so it is a ``slow`` test
(``make test-slow``); the default suite checks the folders the lines resolve to.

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

import pytest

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


def _folder_of(args: list[str]) -> tuple[str, str] | None:
    """(command, output folder) a README line writes, resolved as the command line does;
    None for a line that writes nothing."""
    import mcal

    command = args[1]
    if "-o" in args:
        return command, str(Path(args[args.index("-o") + 1]))
    if command in ("run", "calibrate", "infer", "design"):
        campaign = mcal.load_config(ROOT / args[2])
        return command, str(campaign.folder(command))
    return None


def test_the_readme_lines_write_one_folder_per_command_and_config():
    """Fast and always run: the folders the block's lines write, resolved from their configs
    as the commands resolve them — two lines share a folder only when they are the same
    command on the same config (a rerun). The full run of the block is the slow test below."""
    owner: dict[str, tuple[str, str]] = {}
    for line in readme_block():
        args = shlex.split(line.replace(PLACEHOLDER, "tcp://127.0.0.1:1"))
        found = _folder_of(args)
        if found is None:
            continue
        command, folder = found
        key = (command, args[2] if len(args) > 2 else "")
        assert owner.setdefault(folder, key) == key, (line, folder, owner[folder])


@pytest.mark.slow
def test_every_line_of_using_it_keeps_every_earlier_lines_outputs(tmp_path):
    """Each line against the state just before it: every file still there, and files in the
    folders the line did not write (their manifest unchanged) byte for byte the same — so by
    induction no line removes or changes another command's results."""
    checkout = tmp_path / "checkout"
    _fresh_checkout(checkout)
    before: dict[str, str] = {}
    writer: dict[str, str] = {}  # file -> the line that last wrote it
    with dask_processes(tmp_path) as (address, _client):
        for line in readme_block():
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
            written = {
                str(Path(name).parent)
                for name, digest in now.items()
                if name.endswith("manifest.json") and before.get(name) != digest
            }
            for name, digest in before.items():
                assert name in now, f"{line!r} removed {name}, written by {writer[name]!r}"
                if str(Path(name).parent) not in written:
                    assert now[name] == digest, f"{line!r} changed {name} of {writer[name]!r}"
            writer.update({n: line for n in now if str(Path(n).parent) in written})
            before = now
    # Each writing command wrote a folder of its own, which its manifest names.
    owners = {
        str(Path(name).parent): json.loads((checkout / "reports" / name).read_text())["run"]
        for name in before
        if name.endswith("manifest.json")
    }
    commands = sorted(run["command"] for run in owners.values())
    assert {"run", "infer", "calibrate", "design"} <= set(commands), owners
    assert commands.count("infer") == commands.count("calibrate") == 1, owners
