"""Interrupts and concurrent runs (issue 21, items 2 and 7), with real processes.

Each command runs as the console script does, in a process group of its own; the signal goes
to the whole group, as a terminal's Ctrl-C does. Then, within 2 s: exit status 130 (SIGINT)
or 143 (SIGTERM), no process of the group left, the output folder exactly as it was, and no
temporary file anywhere (TMPDIR is a fresh folder that must stay empty).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def _default_sigint() -> None:
    # A child of a non-interactive shell may inherit SIGINT ignored; a terminal's is default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], cwd: Path, tmpdir: Path) -> subprocess.Popen:
    env = {**os.environ, "TMPDIR": str(tmpdir)}
    return subprocess.Popen(
        [sys.executable, "-m", "mcal", "--quiet", *args],
        cwd=cwd,
        env=env,
        start_new_session=True,
        preexec_fn=_default_sigint,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _tree(folder: Path) -> dict[str, int]:
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): p.stat().st_size for p in folder.rglob("*")}


def _alive_in_group(pgid: int) -> list[int]:
    """Processes of the group that still run (a zombie waiting for init to reap it has
    ended: it runs nothing and holds no file).
    """
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state, group = fields[0], int(fields[3])
        if group == pgid and state != "Z":
            alive.append(int(stat.parent.name))
    return alive


def _group_gone(pgid: int, within: float = 2.0) -> bool:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        if not _alive_in_group(pgid):
            return True
        time.sleep(0.05)
    return False


def _wait_until(predicate, timeout: float, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended before the signal (status {proc.returncode}): {err}")
        time.sleep(0.05)
    pytest.fail("the command never started its work")


def _staging(out: Path):
    return lambda: any((out / ".mcal").glob("staging-*"))


def _run_config(tmp_path: Path, backend: str = "local") -> Path:
    cfg = yaml.safe_load((CONFIGS / "demo.yaml").read_text())
    cfg["compute"] = {"workers": 2, "backend": backend}
    cfg["output"] = {"dir": str(tmp_path / "out"), "samples": backend == "local"}
    path = tmp_path / f"run-{backend}.yaml"
    path.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    return path


def _command(name: str, tmp_path: Path) -> tuple[list[str], float]:
    """The command line of ``name`` writing into tmp_path/out, and how long after it has
    claimed its folder to send the signal (well inside its work).
    """
    out = str(tmp_path / "out")
    demo, xu = str(CONFIGS / "demo.yaml"), str(CONFIGS / "xu2019-attribution.yaml")
    return {
        "run": (["run", str(_run_config(tmp_path)), "--samples", "4000000"], 2.0),
        "infer": (
            ["infer", xu, "--measured", str(CONFIGS / "xu2019-measured.csv"), "-o", out],
            1.0,
        ),
        "calibrate": (
            ["calibrate", demo, "--raw", str(CONFIGS / "demo-station.csv"), "-o", out],
            1.5,
        ),
        "design": (["design", demo, "-o", out], 2.0),
        "reproduce": (["reproduce", "xu2019", "-o", out], 0.5),
        "bench": (["bench", "--json"], 4.0),
        "dask": (["run", str(_run_config(tmp_path, backend="dask")), "--samples", "30000000"], 2.0),
    }[name]


CASES = [
    ("run", signal.SIGINT),
    ("run", signal.SIGTERM),
    ("infer", signal.SIGINT),
    ("infer", signal.SIGTERM),
    ("calibrate", signal.SIGINT),
    ("calibrate", signal.SIGTERM),
    ("design", signal.SIGINT),
    ("reproduce", signal.SIGINT),
    ("bench", signal.SIGINT),
    ("bench", signal.SIGTERM),
    ("dask", signal.SIGINT),  # a LocalCluster's worker processes: no traceback from each
    ("dask", signal.SIGTERM),
]


@pytest.mark.parametrize(("command", "sig"), CASES, ids=[f"{c}-{s.name}" for c, s in CASES])
def test_a_signal_stops_the_command_within_2_s_leaving_nothing(command, sig, tmp_path):
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    out = tmp_path / "out"
    if command == "run":  # an earlier run's results, which must stay exactly as they are
        out.mkdir()
        (out / "notes.txt").write_text("an engineer's own file\n")
    before = _tree(out)
    args, delay = _command(command, tmp_path)
    proc = _start(args, tmp_path, tmpdir)
    if command == "bench":
        time.sleep(delay)
    elif command == "dask":  # the workers' scratch folders: the cluster has started
        pattern = ".mcal/staging-*/dask-scratch-space/worker-*"
        _wait_until(lambda: len([p for p in out.glob(pattern) if p.is_dir()]) >= 2, 60, proc)
        time.sleep(delay)
    else:
        _wait_until(_staging(out), 60, proc)
        time.sleep(delay)
    assert proc.poll() is None, "the command ended before the signal"
    t0 = time.monotonic()
    os.killpg(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"mcal {command} did not stop within 10 s of {sig.name}")
    elapsed = time.monotonic() - t0
    assert proc.returncode == 128 + sig, err
    assert elapsed < 2.0, f"{elapsed:.2f} s"
    assert _group_gone(proc.pid), "a process of the command's group survived"
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and ("interrupted" in lines[0] or "terminated" in lines[0]), err
    assert _tree(out) == before  # nothing new in the output folder, no staging, no lock
    assert list(tmpdir.iterdir()) == []  # no temporary file anywhere


def test_after_a_sigkill_the_next_run_cleans_up_and_says_so(tmp_path):
    """SIGKILL leaves the staging area (the per-sample table being streamed) and the lock
    file; the next run into the folder takes the dead run's lock over, removes what it left
    and says both, one line each; its own results are then complete.
    """
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    out = tmp_path / "out"
    args, delay = _command("run", tmp_path)
    proc = _start(args, tmp_path, tmpdir)
    _wait_until(_staging(out), 60, proc)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert _group_gone(proc.pid)
    left = list((out / ".mcal").iterdir())
    assert any(p.name.startswith("staging-run-") for p in left) and (out / ".mcal/lock").exists()
    r = subprocess.run(
        [sys.executable, "-m", "mcal", "run", args[1], "--samples", "20000", "--no-report"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "TMPDIR": str(tmpdir)},
    )
    assert r.returncode == 0, r.stderr
    notes = [ln for ln in r.stderr.splitlines() if ln.startswith("mcal: ")]
    assert len(notes) == 2, r.stderr
    assert "took over the lock" in notes[0] and f"pid {proc.pid}" in notes[0]
    assert "removed" in notes[1] and "MB" in notes[1] and f"mcal run, pid {proc.pid}" in notes[1]
    assert not (out / ".mcal").exists()
    assert (out / "summary.json").exists() and (out / "samples.parquet").exists()
    assert list(tmpdir.iterdir()) == []


def test_a_second_run_into_a_busy_folder_is_refused_in_one_line(tmp_path):
    """Two runs into one folder at once: the second is refused before any work, naming the
    first (its pid and command); the first is not disturbed and ends normally.
    """
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    out = tmp_path / "out"
    args, _ = _command("run", tmp_path)
    first = _start([*args[:2], "--samples", "1500000", "--no-report"], tmp_path, tmpdir)
    _wait_until(_staging(out), 60, first)
    t0 = time.monotonic()
    second = subprocess.run(
        [sys.executable, "-m", "mcal", "run", args[1], "--samples", "1000"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert second.returncode == 1
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "another mcal is writing into this folder" in lines[0]
    assert f"pid {first.pid}" in lines[0] and "mcal run" in lines[0]
    assert time.monotonic() - t0 < 10
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert (out / "summary.json").exists() and not (out / ".mcal").exists()


def test_an_interrupt_python_swallowed_still_stops_the_command_and_writes_nothing(
    tmp_path, monkeypatch, capsys
):
    """A KeyboardInterrupt raised inside a weakref callback is only printed by Python
    ("Exception ignored in … _get_module_lock.<locals>.cb": seen when Ctrl-C came during an
    import), and the command went on to write its results. The handlers record the signal
    (mcal.interrupts) and the commit checks the record: simulated here by recording a SIGINT
    mid-run whose exception never propagates."""
    import mcal.workflow.campaign
    from mcal import interrupts
    from mcal.cli import main

    real = mcal.workflow.campaign.summarise_run

    def swallowed(*args, **kwargs):
        interrupts.record(signal.SIGINT)  # the handler ran; its exception was swallowed
        return real(*args, **kwargs)

    monkeypatch.setattr(mcal.workflow.campaign, "summarise_run", swallowed)
    cfg = yaml.safe_load((CONFIGS / "demo.yaml").read_text())
    cfg["monte_carlo"] = {"samples": 20000}
    cfg["output"] = {"dir": str(tmp_path / "out")}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg, allow_unicode=True))
    assert main(["run", str(path), "--no-report"]) == 130
    err = capsys.readouterr().err
    assert "interrupted; nothing was written" in err
    assert not (tmp_path / "out").exists()
    assert interrupts.pending() is None  # cleared for the next command
    # A signal recorded once a command has written nothing left to write: still 130.
    monkeypatch.setattr(mcal.workflow.campaign, "summarise_run", real)
    import mcal.commands.schemes

    monkeypatch.setattr(mcal.commands.schemes, "main", lambda args: interrupts.record(2) or 0)
    assert main(["schemes"]) == 130
    assert "interrupted after the command had finished" in capsys.readouterr().err


def test_a_swallowed_interrupt_prints_no_exception_ignored_line(tmp_path, monkeypatch, capsys):
    """The rest of that case: Python printed the swallowed KeyboardInterrupt as "Exception
    ignored in …" with a traceback above mcal's one line (seen in CI: 7 lines of stderr). During
    a command an interrupt our handler recorded is not printed; any other unraisable is, as
    before. A real unraisable is made here: a finaliser that raises."""
    import gc

    from mcal import interrupts
    from mcal.cli import _signal_handlers

    # pytest collects unraisables itself: the hook before the command is Python's own here
    monkeypatch.setattr(sys, "unraisablehook", sys.__unraisablehook__)

    class Raises:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    def unraise(exc) -> str:
        obj = Raises(exc)
        del obj
        gc.collect()
        return capsys.readouterr().err

    try:
        with _signal_handlers():
            interrupts.record(signal.SIGINT)  # as _on_sigint does before it raises
            quiet = unraise(KeyboardInterrupt())
            interrupts.clear()
            unrecorded = unraise(KeyboardInterrupt())
            other = unraise(ValueError("a finaliser's own error"))
    finally:
        interrupts.clear()
    assert quiet == ""
    assert "Exception ignored" in unrecorded and "KeyboardInterrupt" in unrecorded
    assert "Exception ignored" in other and "ValueError" in other
    after = unraise(KeyboardInterrupt())  # the hook is the previous one again
    assert "Exception ignored" in after


def test_an_interrupt_as_a_worker_is_forked_leaves_no_worker_alive(monkeypatch):
    """The signals are held back over each worker's fork and delivered as they are let through
    again (mcal.parallel.WorkerPool). An interrupt raised right there, after the second
    worker's fork, must still find both workers to stop: one left out of the pool lived on
    with SIGINT ignored and the terminal's stderr open, so ``mcal infer`` printed its line
    but its caller waited forever (seen once in a full run of the Ctrl-C test)."""
    import contextlib
    import multiprocessing

    from mcal import parallel

    real = parallel._interrupts_blocked
    forks = []

    @contextlib.contextmanager
    def delivered_on_second_unblock():
        with real():
            yield
        forks.append(1)
        if len(forks) == 2:
            raise KeyboardInterrupt  # what the pending SIGINT does as it is unblocked

    before = set(multiprocessing.active_children())
    monkeypatch.setattr(parallel, "_interrupts_blocked", delivered_on_second_unblock)
    with pytest.raises(KeyboardInterrupt):
        parallel.WorkerPool(3)
    left = [p for p in multiprocessing.active_children() if p not in before]
    for p in left:  # not to leak them into the rest of the session when this fails
        p.kill()
        p.join()
    assert len(forks) == 2
    assert left == [], f"{len(left)} worker(s) still running after the interrupt"
