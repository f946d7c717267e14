"""The Dask backend: the same numbers as a local run (bit-identical), fleets of units, a
scheduler that cannot be reached, the missing extra. One LocalCluster (two worker processes,
one thread each, loopback only) serves the module.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import mcal
from mcal.cli import main
from mcal.config import resolve
from mcal.workflow.pilot import inference_problem

from .conftest import base_config, dask_processes

VALIDATION_LEVEL = Path(__file__).parents[1] / "configs" / "validation-level.yaml"

distributed = pytest.importorskip("distributed")


def local_cluster():
    """Two worker processes, one thread each, loopback only (the dashboard on a free loopback
    port: ":0" alone would listen on 0.0.0.0)."""
    import logging

    return distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",
        host="127.0.0.1",
        silence_logs=logging.CRITICAL,
    )


@pytest.fixture(scope="module")
def cluster():
    c = local_cluster()
    yield c
    c.close()


def _results(summary: dict) -> list:
    return summary["results"]


def test_campaign_on_dask_equals_the_local_run(cluster):
    """Summary (every statistic, rate, budget line) and samples identical to the bit."""
    cfg = base_config(monte_carlo={"samples": 20 * 16384, "budget_samples": 20 * 16384})
    local = mcal.run(cfg)
    remote = mcal.run(cfg, scheduler=cluster.scheduler_address)
    assert _results(local.summary) == _results(remote.summary)
    assert local.samples.equals(remote.samples)


def test_sweep_on_dask_equals_the_local_run(cluster):
    cfg = base_config(
        sweep={"tilt": [1, 100]},
        tilt={"convention": "body", "equal": 0},
        monte_carlo={"samples": 18 * 16384, "budget": False},
        output={"samples": False},
    )
    assert _results(mcal.run(cfg).summary) == _results(
        mcal.run(cfg, scheduler=cluster.scheduler_address).summary
    )


def test_fleet_on_dask_equals_the_local_run(cluster):
    with open("configs/xu2019-attribution.yaml") as fh:
        cfg = yaml.safe_load(fh)
    import pandas as pd

    measured = pd.read_csv("configs/xu2019-measured.csv", comment="#").iloc[:2]
    local = mcal.infer(cfg, measured).summary
    remote = mcal.infer(cfg, measured, scheduler=cluster.scheduler_address).summary
    for d in (local, remote):
        d.pop("run_info")
    assert local == remote


def test_pooled_sessions_on_dask_equal_the_local_run(cluster):
    """Two pools (table, session) of the worked example's units: each pool one task on the
    cluster, verdict.json equal to the local run's."""
    import pandas as pd

    with open("configs/xu2019-attribution.yaml") as fh:
        cfg = yaml.safe_load(fh)
    measured = pd.read_csv("configs/xu2019-measured.csv", comment="#")
    measured = pd.concat([measured, measured.assign(unit=measured.unit + "-2")])
    measured = measured.assign(table="T-01", session=["S1"] * 3 + ["S2"] * 3)
    local = mcal.infer(cfg, measured).summary
    remote = mcal.infer(cfg, measured, scheduler=cluster.scheduler_address).summary
    for d in (local, remote):
        d.pop("run_info")
    assert local == remote
    assert [p["label"] for p in local["pools"]] == [
        "table T-01, session S1",
        "table T-01, session S2",
    ]


def _local_and_dask(tmp_path: Path, argv: list[str], address: str, result: str) -> tuple:
    """The CLI's ``result`` file, without when and how long it ran, from ``argv`` run locally
    and with ``--scheduler address``, both into the same folder (``-o``: the output folder is
    part of the config and of its SHA-256)."""
    import json

    out, got = tmp_path / "out", []
    for extra in ([], ["--scheduler", address]):
        assert main([*argv, "-o", str(out), *extra]) == 0
        d = json.loads((out / result).read_text())
        d.pop("run_info", None)
        d.pop("elapsed_s", None)
        got.append(d)
        out.rename(tmp_path / f"run{len(got)}")
    return tuple(got)


def test_design_grid_on_dask_equals_the_local_run(cluster, tmp_path):
    """mcal design (schemes × levelling specs): design.json equal with --scheduler."""
    argv = ["design", "configs/xu2019-attribution.yaml", "--schemes", "xu2019,twelve-90"]
    argv += ["--samples", "20000", "--specs", "0,2000,4000"]
    local, dask = _local_and_dask(tmp_path, argv, cluster.scheduler_address, "design.json")
    assert local == dask
    assert set(local["schemes"]) == {"xu2019", "twelve-90"}


def test_calibration_on_dask_equals_the_local_run(cluster, tmp_path):
    """mcal calibrate from the demo station's raw outputs, with the failing units attributed
    on the cluster: calibration.json equal with --scheduler."""
    argv = ["calibrate", "configs/demo.yaml", "--raw", "configs/demo-station.csv", "--no-report"]
    local, dask = _local_and_dask(tmp_path, argv, cluster.scheduler_address, "calibration.json")
    assert local == dask
    assert len(local["units"]) == 5


def test_the_documented_cluster_recipe_runs_a_campaign_with_the_local_numbers(tmp_path):
    """docs/scale.md's recipe, as processes: `dask scheduler`, `dask worker ADDRESS --nworkers
    2 --nthreads 1`, then `mcal run --scheduler ADDRESS` (loopback only). summary.json equals
    the local run's, and the run used the cluster's workers."""
    with dask_processes(tmp_path) as (address, client):
        cfg = base_config(
            monte_carlo={"samples": 20 * 16384, "budget": False}, output={"samples": False}
        )
        (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
        argv = ["run", str(tmp_path / "c.yaml"), "--no-report"]
        local, dask = _local_and_dask(tmp_path, argv, address, "summary.json")
        assert _results(local) == _results(dask)
        ran = client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes))
        assert "worker_task" in ran  # the engine's blocks (simulate._worker_task) ran there


def test_validation_studies_on_dask_equal_the_local_run(cluster):
    """The validation fleets (prior-predictive units, units near every limit, each with its
    own problem) on the cluster: every record equal to the local run's."""
    from mcal.analysis.attribution.validation import fleet, prior_predictive_study
    from mcal.compute import executor

    problem = inference_problem(mcal.load_config(VALIDATION_LEVEL))
    # 10 000 importance samples keep the ESS above its floor (200): no unit is refitted
    problem = problem.with_sampler(importance_samples=10000, coefficient_draws=2000)
    local = (prior_predictive_study(problem, 3, 21), fleet(problem, 1, 22))
    with executor("dask", 2, cluster.scheduler_address) as ex:
        remote = (
            prior_predictive_study(problem, 3, 21, executor=ex),
            fleet(problem, 1, 22, executor=ex),
        )
    assert local[0]["records"] == remote[0]["records"]
    assert local[1]["records"] == remote[1]["records"]
    assert len(local[1]["records"]) >= 4  # one unit of each family


def test_bench_scale_reports_every_ratio_from_its_timings():
    """``mcal bench --scale`` at toy sizes: every timing measured (positive), and the
    ratios are the quotients of the reported timings."""
    from mcal.bench_scale import bench_scale

    r = bench_scale(samples=40000, values=2, units=2, repeats=1)
    for key in (
        "sweep_local_s",
        "sweep_dask1_s",
        "sweep_dask2_s",
        "fleet_local_s",
        "fleet_dask1_s",
        "fleet_dask2_s",
        "dask2_startup_s",
        "dask2_worker_import_s",
    ):
        assert r[key] > 0, key
    assert r["sweep_dask2_over_local"] == r["sweep_dask2_s"] / r["sweep_local_s"]
    assert r["fleet_dask2_over_local"] == r["fleet_dask2_s"] / r["fleet_local_s"]
    cold = (r["fleet_dask2_s"] + r["dask2_worker_import_s"]) / r["fleet_local_s"]
    assert r["fleet_dask2_cold_over_local"] == cold


def _worker_settings() -> dict:
    import os

    import dask

    from mcal.compute import WORKER_CONFIG

    out = {k: dask.config.get(k) for k in WORKER_CONFIG if "pre-spawn-environ" not in k}
    out["MALLOC_TRIM_THRESHOLD_"] = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    return out


def test_the_cluster_mcal_starts_runs_its_workers_with_the_worker_config(monkeypatch):
    """The LocalCluster of ``backend: dask`` without an address: its worker processes see
    mcal.compute.WORKER_CONFIG (no profiler, slow ticks and monitors, glibc's adaptive mmap
    threshold left on), not Dask's defaults."""
    import dask

    from mcal.compute import WORKER_CONFIG, executor

    assert dask.config.get("distributed.worker.profile.enabled") is True  # Dask's default
    # A nanny copies its pre-spawn variables into its parent's environment (the module's
    # default cluster has): removed here, as in a fresh `mcal` process.
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with executor("dask", 1) as ex:
        (seen,) = ex.client.run(_worker_settings).values()
    want = {k: v for k, v in WORKER_CONFIG.items() if "pre-spawn-environ" not in k}
    assert {k: seen[k] for k in want} == want
    assert seen["MALLOC_TRIM_THRESHOLD_"] is None


def test_unreachable_scheduler_is_one_line_before_any_work(tmp_path, capsys):
    cfg = base_config(output={"dir": str(tmp_path / "out")})
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    t0 = time.perf_counter()
    rc = main(["run", str(tmp_path / "c.yaml"), "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1, err
    assert "no Dask scheduler answered" in err and "tcp://127.0.0.1:9" in err
    assert time.perf_counter() - t0 < 30
    assert not (tmp_path / "out").exists()


def test_dask_backend_without_the_extra_names_it():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('dask', 'distributed'):\n"
        "            raise ImportError(name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import mcal\n"
        "from tests.conftest import base_config\n"
        "try:\n"
        "    mcal.run(base_config(compute={'backend': 'dask'}))\n"
        "except mcal.McalError as e:\n"
        "    print(e)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "pip install 'mcal[dask]'" in r.stdout, r.stdout + r.stderr


def test_engine_tasks_carry_their_own_streams(cluster):
    """The engine's numbers come from (seed, stream, block) spawn keys: the same on the
    cluster whatever the worker that ran each task (checked twice, with the cluster's own
    scheduling), and with the compiled kernel on the workers.
    """
    from mcal.compute import executor
    from mcal.config import load_config
    from mcal.engine.simulate import simulate

    m = resolve.engine_model(load_config(base_config()))
    n = 20 * 16384
    a = simulate(m, n, 5, kernel="numpy")
    with executor("dask", 2, cluster.scheduler_address) as ex:
        b = simulate(m, n, 5, executor=ex)
        c = simulate(m, n, 5, executor=ex)
        # the compiled kernel (mcal[fast], in the test extras) loaded on the workers themselves
        d = simulate(m, n, 5, executor=ex, kernel="numba")
    for r in (b, c, d):
        assert np.array_equal(a.errors.std, r.errors.std)
        assert np.array_equal(a.errors.hist_counts, r.errors.hist_counts)
        assert np.array_equal(a.conformity.good_pass, r.conformity.good_pass)


def test_a_worker_killed_mid_fleet_changes_no_number():
    """A worker process of a LocalCluster is killed (SIGKILL) while the fleet runs: Dask
    reruns its task elsewhere and the verdicts equal the local run's (the unit's stream is its
    spawn key, not the worker).
    """
    import os
    import signal

    import pandas as pd

    from mcal.analysis.attribution.attribute import attribute
    from mcal.compute import DaskExecutor
    from mcal.config import load_config
    from mcal.workflow import read_units

    with open("configs/xu2019-attribution.yaml") as fh:
        cfg = yaml.safe_load(fh)
    problem = inference_problem(load_config(cfg))
    measured = pd.read_csv("configs/xu2019-measured.csv", comment="#")
    units = read_units(problem, measured)
    local = [u.verdict for u in attribute(problem, units)]
    cluster = local_cluster()  # its own: one of its workers is killed
    client = distributed.Client(cluster)
    killed = []

    def progress(done, total):
        if not killed:
            pids = list(client.run(os.getpid).values())
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    try:
        remote = [u.verdict for u in attribute(problem, units, progress, DaskExecutor(client, 2))]
    finally:
        client.close()
        cluster.close()
    assert killed
    assert [v.model_dump() for v in remote] == [v.model_dump() for v in local]


def test_ctrl_c_on_the_dask_backend_exits_130_and_writes_nothing(cluster, tmp_path):
    """SIGINT while a fleet runs on the cluster: the futures are cancelled, one line, exit
    130, no output folder.
    """
    import os
    import signal

    with open("configs/xu2019-attribution.yaml") as fh:
        cfg = yaml.safe_load(fh)
    cfg["output"] = {"dir": str(tmp_path / "out")}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    # 80 copies of the measured file's three units (~2 minutes on two workers): still
    # running when the signal comes, however fast the fits get.
    lines = [ln for ln in Path("configs/xu2019-measured.csv").read_text().splitlines()]
    lines = [ln for ln in lines if not ln.startswith("#")]
    rows = [f"{k}-{ln}" for k in range(80) for ln in lines[1:]]
    (tmp_path / "m.csv").write_text("\n".join([lines[0], *rows]) + "\n")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mcal",
            "infer",
            str(tmp_path / "c.yaml"),
            "--measured",
            str(tmp_path / "m.csv"),
            "--scheduler",
            cluster.scheduler_address,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # a child of a non-interactive shell may inherit SIGINT ignored; a terminal's is default
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(6.0)  # connected and the fits running
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert not (tmp_path / "out").exists()


def _process_tree(pid: int) -> list[int]:
    out = [pid]
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid:
            out += _process_tree(int(stat.parent.name))
    return out


def _listening(pids: list[int]) -> list[tuple[str, int]]:
    """(address, port) of every listening TCP socket the processes hold (/proc/net)."""
    import ipaddress
    import os

    inodes = set()
    for pid in pids:
        for fd in Path(f"/proc/{pid}/fd").glob("*"):
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    found = []
    for table, width in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] != "0A" or cols[9] not in inodes:  # 0A: LISTEN
                continue
            hex_ip, hex_port = cols[1].split(":")
            raw = bytes.fromhex(hex_ip)
            # /proc prints each 32-bit word in host (little-endian) order
            raw = b"".join(raw[k : k + 4][::-1] for k in range(0, len(raw), 4))
            found.append((str(ipaddress.ip_address(raw[:width])), int(hex_port, 16)))
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("dashboard", [False, True])
def test_every_socket_of_mcals_local_cluster_listens_on_loopback(dashboard):
    """Scheduler, nannies, workers and their HTTP servers: every listening socket of the
    processes of mcal's own LocalCluster is on 127.0.0.1; the dashboard is served only when
    asked for (compute.dashboard)."""
    import os
    from urllib.parse import urlparse

    from mcal.compute import executor

    with executor("dask", 2, dashboard=dashboard) as ex:
        ex.client.run(os.getpid)  # every worker up
        sockets = _listening(_process_tree(os.getpid()))
        link = urlparse(ex.client.dashboard_link).port
    assert len(sockets) >= 5  # the scheduler's comm and HTTP, two workers and two nannies
    assert {addr for addr, _ in sockets} == {"127.0.0.1"}, sockets
    # The scheduler's HTTP server is one of those sockets: on 8787 (Dask's dashboard port)
    # when the dashboard is asked for, on a free port otherwise.
    assert link in {p for _, p in sockets}
    assert (link == 8787) is dashboard
