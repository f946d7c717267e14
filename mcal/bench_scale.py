"""``mcal bench --scale``: the local backend against a Dask LocalCluster of one and two
workers, on a tilt sweep and on a fleet attributed (docs/scale.md). Needs ``mcal[dask]``.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from .analysis.attribution.attribute import attribute
from .bench import worked_example_fleet
from .compute import executor
from .config import load_config
from .engine.simulate import BLOCK, task_sizes
from .parallel import available_cpus
from .workflow.campaign import _run

SCALE_QUICK = {"samples": 500_000, "values": 4, "units": 4, "repeats": 1}
SCALE_FULL = {"samples": 1_000_000, "values": 25, "units": 40, "repeats": 2}


def bench_scale(
    samples: int = SCALE_FULL["samples"],
    values: int = SCALE_FULL["values"],
    units: int = SCALE_FULL["units"],
    repeats: int = SCALE_FULL["repeats"],
) -> dict:
    """``mcal bench --scale``: a tilt sweep and a fleet attributed, on the
    local backend (the available CPUs) and on a Dask LocalCluster of 1 and 2 workers, in one
    run. The local and 2-worker runs alternate, best of each kept (this machine's speed drifts
    by ~10 % over minutes). Cluster start-up and the workers' first import of mcal are measured
    apart (``dask{w}_startup_s``, ``dask{w}_worker_import_s``; the ``*_cold_over_local`` ratios
    add the import back); ``overhead_per_task_s`` is (Dask 2 workers − local) / tasks.

    Parameters
    ----------
    samples : int
        Calibrations per sweep value.
    values : int
        Sweep values.
    units : int
        The fleet's size.
    repeats : int
        Alternating repeats.

    Returns
    -------
    dict
        The times [s] and their ratios.
    """
    workers = available_cpus()
    cfg = {
        "name": "scale",
        "noise": {"white": 1e-5},
        "tilt": {"convention": "body", "alpha": 0, "beta": {"dist": "normal", "sigma": 5}},
        "sweep": {"tilt": {"angle": "alpha", "values": [10.0 * k for k in range(values)]}},
        "monte_carlo": {"samples": samples, "budget": False},
        "output": {"samples": False},
        "decision": {"uncertainty_samples": 1000},
    }
    campaign = load_config(cfg)
    problem, data = worked_example_fleet(units, 5, "S")
    out: dict = {"sweep_values": values, "sweep_samples": samples, "fleet_units": units}
    out["local_workers"] = workers
    out["repeats"] = repeats

    def timed(fn) -> float:
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    def local_sweep() -> None:
        with executor("local", workers) as local:  # as mcal run: one pool for the run
            _run(campaign, None, local)

    def best(key: str, fn) -> None:
        out[key] = min(out.get(key, np.inf), timed(fn))

    for w in (1, 2):
        t0 = time.perf_counter()
        with executor("dask", w) as ex:
            out[f"dask{w}_startup_s"] = time.perf_counter() - t0
            # Spawned Dask workers import mcal on their first task (local workers are forked
            # from a process that has): timed apart, as a cold cluster's one-off cost.
            out[f"dask{w}_worker_import_s"] = timed(lambda ex=ex: ex.client.run(_import_mcal))
            for _ in range(repeats if w == 2 else 1):
                if w == 2:
                    best("sweep_local_s", local_sweep)
                best(f"sweep_dask{w}_s", lambda ex=ex: _run(campaign, None, ex))
                if w == 2:
                    best("fleet_local_s", lambda: attribute(problem, data))
                best(f"fleet_dask{w}_s", lambda ex=ex: attribute(problem, data, executor=ex))
    blocks = -(-samples // BLOCK) - 1  # the first chunk (one block) runs in the parent
    out["sweep_tasks"] = values * len(task_sizes(blocks, 2, 1, False))
    out["overhead_per_task_s"] = (out["sweep_dask2_s"] - out["sweep_local_s"]) / out["sweep_tasks"]
    out["sweep_dask2_over_local"] = out["sweep_dask2_s"] / out["sweep_local_s"]
    out["fleet_dask2_over_local"] = out["fleet_dask2_s"] / out["fleet_local_s"]
    for job in ("sweep", "fleet"):  # the first job of a fresh cluster pays the imports
        cold = out[f"{job}_dask2_s"] + out["dask2_worker_import_s"]
        out[f"{job}_dask2_cold_over_local"] = cold / out[f"{job}_local_s"]
    return out


def _import_mcal() -> None:
    """What a Dask worker imports for mcal's tasks (engine and attribution), by name: the
    worker's import time is what this measures.
    """
    for name in ("mcal.analysis.attribution.attribute", "mcal.engine.simulate"):
        importlib.import_module(name)


__all__ = ["SCALE_FULL", "SCALE_QUICK", "bench_scale"]
