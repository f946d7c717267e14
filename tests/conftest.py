"""Shared helpers for the test suite."""

from __future__ import annotations

import contextlib
import copy
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest


def base_config(**overrides) -> dict:
    """A small valid campaign mapping; keyword arguments replace top-level sections."""
    cfg = {
        "name": "test",
        "seed": 7,
        "unit": {
            "serial": "SN-TEST",
            "form": "output",
            "k0": [1e-3, -2e-3, 5e-4],
            "k1": [1.0, 1.01, 0.99],
            "E": {"xy": 2e-5, "xz": -1e-5, "yx": 1.5e-5, "yz": 5e-6, "zx": -2e-5, "zy": 1e-5},
        },
        "scheme": "xu2019",
        "tilt": {
            "convention": "body",
            "alpha": {"dist": "normal", "sigma": 10},
            "beta": {"dist": "normal", "sigma": 10},
            "gamma": 0,
        },
        "noise": {"white": 1e-5},
        "tolerances": {"k0": {"abs": 1e-4}, "k1": {"rel": 5e-5}, "E": {"abs": 8e-5}},
        "monte_carlo": {"samples": 2000},
        "output": {"samples": True},
    }
    cfg.update(copy.deepcopy(overrides))
    return cfg


def normal_tilt(convention: str, sigma: float, gamma=0) -> dict:
    """A tilt section with α, β drawn N(0, sigma²) [arcsec] and γ as given."""
    return {
        "convention": convention,
        "alpha": {"dist": "normal", "sigma": sigma},
        "beta": {"dist": "normal", "sigma": sigma},
        "gamma": gamma,
    }


@pytest.fixture
def config_dict():
    return base_config()


def limit_edge_case(drawn_true: bool, seed: int = 7):
    """(model, true [12, n] or [12, 1], est [12, n]) of the bench campaign under a guarded rule
    (acceptance T ∓ w, outer T ± w, w a tenth of the tolerance interval), with estimates — and,
    ``drawn_true``, true values — exactly on every limit, one ulp beyond and in the middle;
    half the samples in the middle of every interval, so the joint counts are not all zero.
    """
    from dataclasses import replace

    from mcal.bench import bench_model

    base = bench_model()
    lo, hi = base.lower, base.upper
    w = 0.1 * (hi - lo)
    m = replace(
        base, accept_lower=lo + w, accept_upper=hi - w, outer_lower=lo - w, outer_upper=hi + w
    )

    def edges(a, b):  # every limit, one ulp either side, and the middle
        pts = [a, b, (a + b) / 2]
        return pts + [np.nextafter(a, -np.inf), np.nextafter(b, np.inf)]

    cand = [
        edges(lo[c] + w[c], hi[c] - w[c]) + edges(lo[c], hi[c]) + edges(lo[c] - w[c], hi[c] + w[c])
        for c in range(12)
    ]
    k = len(cand[0])
    n = 4 * k
    rng = np.random.default_rng(seed)
    est = np.array([[cand[c][(j + 3 * c) % k] for j in range(n)] for c in range(12)])
    est[:, rng.random(n) < 0.5] = ((lo + hi) / 2)[:, None]
    if drawn_true:
        true = np.array([[cand[c][int(rng.integers(k))] for _ in range(n)] for c in range(12)])
        true[:, rng.random(n) < 0.5] = ((lo + hi) / 2)[:, None]
    else:
        true = base.nominal[:, None].copy()
    return m, true, est


@contextlib.contextmanager
def dask_processes(folder: Path, workers: int = 2):
    """docs/scale.md's recipe as processes on loopback: ``dask scheduler`` and ``dask worker
    ADDRESS --nworkers N --nthreads 1``; yields the scheduler's address once the workers are
    up, stops both after.
    """
    import distributed

    dask_cli = str(Path(sys.executable).parent / "dask")
    info = Path(folder) / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [dask_cli, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)],
            **quiet,
        )
    ]  # fmt: skip
    client = None
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [dask_cli, "worker", address, "--nworkers", str(workers), "--nthreads", "1",
                 "--host", "127.0.0.1", "--no-dashboard"],
                **quiet,
            )
        )  # fmt: skip
        client = distributed.Client(address, timeout=30)
        client.wait_for_workers(workers, timeout=60)
        yield address, client
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
