"""``mcal bench``: the engine's speed against a lean naive loop and the random-number bound,
on both engine paths, on one core and on every core, in one run.

One configuration: the paper's scheme (xu2019), body convention, white noise, tilt drawn per
angle (normal α, β; uniform γ), nominal unit, summary statistics only, default chunk.

engine (fast path) / full_engine (full path)
    :func:`mcal.engine.simulate.simulate` on one process, calibrations per second; the full
    path forms the 12 outputs of each accelerometer with per-position noise and quantisation.
naive / full_naive
    The lean reference: a Python loop with one calibration at a time — draw the three tilt
    angles and the 36 per-position noise values with numpy, form R and the outputs with
    numpy, call ``numpy.linalg.lstsq`` once (and round to the quantum for the full path) — and
    nothing of mcal's own objects in the loop.
rng_bound / full_rng_bound
    The time to draw, with the engine's generator and blocks, the variates each path needs:
    3 tilt + 12 estimate-noise values per calibration (fast), 3 tilt + 36 output-noise values
    (full). No engine drawing them can beat it.
numpy_engine / full_numpy_engine, engine_kernel
    With numba installed (``mcal[fast]``) the engine rows use the compiled post-estimate
    kernel (:mod:`mcal.engine.kernel`; ``engine_kernel`` says which) and these are the same
    engine in numpy, for ``kernel_speedup`` = numba / numpy (the same numbers either way).
    Without numba both are the numpy engine.
parallel_engine / full_parallel_engine
    Each path on ``parallel_workers`` processes (the available CPUs) of one pool started
    before (as ``mcal run`` keeps one for a run; ``parallel_pool_start_s``); its numbers are
    bit-identical to the single process's. ``parallel_cold_engine``: the fast path in a run
    that starts its own pool (fork and the workers' first pages included).

inference
    One unit attributed end to end (the worked example's unit at 4500″ tilt): seconds with the
    default workers and serially, the smallest ESS; and a fleet of units
    (``fleet_units_per_s``, without reports).

Every figure is the best of ``repeats`` runs, the engines and their bounds interleaved; ratios
are reported because single timings depend on the machine. Peak memory is the process's peak
resident set size.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.util
import platform
import resource
import time
from collections.abc import Callable

import numpy as np
import yaml

from . import runtime
from .analysis.attribution.attribute import UnitData, attribute, attribute_task
from .analysis.attribution.validation import simulate_measurement
from .analysis.attribution.wording import with_words
from .compute import LocalExecutor
from .config import load_config
from .engine import allocator
from .engine import kernel as engine_kernel
from .engine.distributions import Normal, Uniform
from .engine.simulate import (
    BLOCK,
    Noise,
    SimulationModel,
    Tilt,
    block_rng,
    simulate,
)
from .errors import EXTRAS
from .paper.xu2019 import data_path
from .parallel import available_cpus, pmap
from .physics.coefficients import to_matrices
from .physics.schemes import build_scheme
from .workflow import verdict_file
from .workflow.pilot import inference_problem

ARCSEC = np.pi / 648000.0

#: ``mcal bench``: a quick pass (under a minute on a 2-core machine) and ``--full``, the
#: complete set behind the figures in docs/performance.md.
QUICK = {
    "samples": 500_000,
    "naive_samples": 5_000,
    "repeats": 3,
    "fleet_units": 2,
    "startup_repeats": 2,
    "serial_inference_only": True,
}
FULL = {
    "samples": 2_000_000,
    "naive_samples": 20_000,
    "repeats": 5,
    "fleet_units": 100,
    "startup_repeats": 3,
    "serial_inference_only": False,
}
#: ``mcal bench --scale``: quick, and ``--full`` (the figures of docs/scale.md).


def bench_model() -> SimulationModel:
    """The benchmark's campaign as an engine model."""
    nominal = np.array([1e-3, -2e-3, 5e-4, 1.0, 1.0, 1.0, 2e-5, -1e-5, 1.5e-5, 5e-6, -2e-5, 1e-5])
    tol = np.array([1e-4] * 3 + [5e-5] * 3 + [4e-5] * 6)
    return SimulationModel(
        scheme=build_scheme("xu2019"),
        tilt=Tilt(
            "body",
            Normal(0.0, 5 * ARCSEC),
            Normal(0.0, 5 * ARCSEC),
            Uniform(-30 * ARCSEC, 30 * ARCSEC),
        ),
        form="output",
        nominal=nominal,
        spread=(None,) * 12,
        noise=Noise(white=1e-5),
        lower=np.r_[nominal[:6] - tol[:6], -tol[6:]],
        upper=np.r_[nominal[:6] + tol[:6], tol[6:]],
    )


def _best(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def naive_loop(model: SimulationModel, n: int, seed: int = 0, quantum: float = 0.0):
    """The lean reference (module docstring): one ``numpy.linalg.lstsq`` per
    calibration, no mcal object in the loop.

    Parameters
    ----------
    model : SimulationModel
        The bench's model (:func:`bench_model`).
    n : int
        Calibrations.
    seed : int
        The random seed.
    quantum : float
        The output resolution of the full path (0: the fast path's noise).

    Returns
    -------
    ndarray[n, 4, 3]
        The estimates M minus the noise-free ones.
    """
    rng = np.random.default_rng(seed)
    s = model.scheme
    k0, K = to_matrices(model.nominal)
    U, A, P = s.U, s.A, s.n_positions
    sigma = model.noise.white
    t = model.tilt
    # the bench model's normal α, β and uniform γ
    assert isinstance(t.alpha, Normal) and isinstance(t.beta, Normal)
    assert isinstance(t.gamma, Uniform)
    sa, sb = t.alpha.sigma, t.beta.sigma
    lo, hi = t.gamma.low, t.gamma.high
    M0 = np.vstack([k0, K.T])
    out = np.empty((n, 4, 3))
    for m in range(n):
        a, b = rng.normal(0.0, (sa, sb))
        c = rng.uniform(lo, hi)
        ca, sn_a, cb, sn_b, cc, sn_c = (
            np.cos(a),
            np.sin(a),
            np.cos(b),
            np.sin(b),
            np.cos(c),
            np.sin(c),
        )
        R = np.array(
            [
                [cb * cc, -cb * sn_c, sn_b],
                [sn_a * sn_b * cc + ca * sn_c, ca * cc - sn_a * sn_b * sn_c, -sn_a * cb],
                [sn_a * sn_c - ca * sn_b * cc, sn_a * cc + ca * sn_b * sn_c, ca * cb],
            ]
        )
        u = k0 + (U @ R) @ K.T + sigma * rng.standard_normal((P, 3))
        if quantum:
            u = quantum * np.rint(u / quantum)
        M, *_ = np.linalg.lstsq(A, u, rcond=None)
        out[m] = M - M0
    return out


def rng_bound(n: int, seed: int = 0, positions: int = 0) -> None:
    """Draw the engine's variates for n calibrations and nothing else (module
    docstring): the bound no engine can beat.

    Parameters
    ----------
    n : int
        Calibrations.
    seed : int
        The random seed.
    positions : int
        P for the full path's 3P output variates; 0 for the fast path's 12 estimate-noise ones.
    """
    for b in range(-(-n // BLOCK)):
        m = min(BLOCK, n - b * BLOCK)
        rng = block_rng(seed, 0, b)
        rng.standard_normal(m)
        rng.standard_normal(m)
        rng.random(m)
        if positions:
            rng.standard_normal((positions, 3, m))
        else:
            rng.standard_normal((4, 3, m))


def bench_inference(serial_only: bool = False) -> dict:
    """One unit attributed end to end (tilt posterior, evidences, the
    four prior variants, the verdict): unit SN-B of the worked example
    (configs/xu2019-attribution.yaml, tilted by 4500″), with the configured workers and serially.

    Parameters
    ----------
    serial_only : bool
        Serially alone (the quick pass: one unit is one fit, so the workers cannot speed it up).

    Returns
    -------
    dict
        ``unit_s`` [s] and the inference entries of ``mcal bench --json``.
    """
    cfg = yaml.safe_load(data_path("xu2019-attribution.yaml").read_text())
    problem = inference_problem(load_config(cfg))
    measured, _ = simulate_measurement(
        problem, problem.unit.reference, [4500.0] * 3, np.random.default_rng(7)
    )
    timings: dict[int, float] = {}
    passes = (1,) if serial_only else (problem.sampler.workers, 1)
    for workers in passes:  # as configured (auto: the CPUs), then serial
        t0 = time.perf_counter()
        v = attribute(problem.with_sampler(workers=workers), [UnitData("bench", measured)])
        timings.setdefault(workers, time.perf_counter() - t0)
    verdict = v[0].verdict
    d = verdict.diagnostics
    ess = [
        e
        for a, e in (d.effective_sample_size or {}).items()
        if verdict.identifiable[a.split("_")[0]]
    ]
    workers = passes[0]
    return {
        "unit_s": timings[1],
        "inference_s": timings[workers],
        "inference_workers": workers,
        "inference_serial_s": timings[1],
        "inference_converged": bool(d.converged),
        # the chain's smallest ESS per angle, or without a chain the importance ESS
        "inference_min_ess": min(ess) if ess else int(d.importance_ess),
        "inference_sampler": d.sampler,
        "inference_importance_ess": d.importance_ess,
        "inference_verdict": verdict.verdict,
    }


def worked_example_fleet(units: int, seed: int, prefix: str = "F"):
    """The worked example's problem and simulated units of it,
    alternately on a level table (3″) and one tilted by 4500″.

    Parameters
    ----------
    units : int
        How many.
    seed : int
        Their random seed.
    prefix : str
        The serials' prefix.

    Returns
    -------
    problem : InferenceProblem
        configs/xu2019-attribution.yaml's problem.
    units : list of UnitData
    """
    cfg = yaml.safe_load(data_path("xu2019-attribution.yaml").read_text())
    problem = inference_problem(load_config(cfg))
    rng = np.random.default_rng(seed)
    data = []
    for k in range(units):
        tilt = [4500.0] * 3 if k % 2 else [3.0] * 3
        measured, _ = simulate_measurement(problem, problem.unit.reference, tilt, rng)
        data.append(UnitData(f"{prefix}{k}", measured))
    return problem, data


def heap_probe(units: int, thresholds: tuple[int, int] | None = None) -> list[dict]:
    """Attribution after an engine run, as on a Dask worker after a sweep:
    each unit with its minor page faults, CPU and system seconds and its verdict.

    ``thresholds`` sets glibc's (mmap, trim) thresholds instead of
    :data:`mcal.engine.allocator.THRESHOLDS`, for a fresh process (scripts/allocator.py,
    tests/test_inference.py), which it treats as mcal's own, as a Dask worker is
    (:mod:`mcal.runtime`; ``mcal.options(malloc_tuning=False)`` before it: glibc's own rule).

    Parameters
    ----------
    units : int
        Units of the worked example's fleet.
    thresholds : (int, int), optional
        glibc's mmap and trim thresholds [bytes].

    Returns
    -------
    list of dict
        Per unit: page faults, CPU and system seconds, the verdict's JSON.
    """
    runtime.adopt(runtime.snapshot())

    if thresholds is not None:
        mmap, trim = thresholds
        allocator.THRESHOLDS = {allocator.M_MMAP_THRESHOLD: mmap, allocator.M_TRIM_THRESHOLD: trim}
    problem, data = worked_example_fleet(units, 5, "S")
    simulate(bench_model(), 100_000, seed=0)
    out = []
    for k, unit in enumerate(data):
        r0, c0 = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
        verdict = attribute_task((problem, unit, k)).verdict.model_dump(mode="json")
        r1, c1 = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
        out.append(
            {
                "faults": r1.ru_minflt - r0.ru_minflt,
                "cpu_s": c1 - c0,
                "sys_s": r1.ru_stime - r0.ru_stime,
                "verdict": verdict,
            }
        )
    return out


def bench_fleet(units: int = FULL["fleet_units"], pdfs: bool = True) -> dict:
    """A fleet of the worked example's units attributed on the available CPUs,
    without reports and, with ``pdfs`` and the report extra installed, as ``mcal infer`` does it
    with an acceptance PDF per unit (the attribution, the words and the PDFs, each over the
    workers).

    Parameters
    ----------
    units : int
        The fleet's size.
    pdfs : bool
        Also measure with the PDFs.

    Returns
    -------
    dict
        ``fleet_units``, ``fleet_units_per_s`` and ``fleet_pdf_units_per_s`` (None without
        the PDFs) [units/s].
    """
    problem, data = worked_example_fleet(units, 11)
    attribute(problem, data[:1])  # the kernel and the pool's imports, outside the timing
    t0 = time.perf_counter()
    results = attribute(problem, data)
    dt = time.perf_counter() - t0
    out = {"fleet_units": units, "fleet_units_per_s": units / dt, "fleet_pdf_units_per_s": None}
    if pdfs and all(importlib.util.find_spec(m) for m in EXTRAS["report"]):
        # optional heavy dependency: the report extra (WeasyPrint, matplotlib)
        from .report.acceptance import acceptance_pdf_task

        t0 = time.perf_counter()
        results = attribute(problem, data)
        results = [dataclasses.replace(r, verdict=with_words(r.verdict)) for r in results]
        head = verdict_file(problem, results[:1]).model_copy(update={"units": {}})
        pmap(acceptance_pdf_task, [(r, head, "bench") for r in results], problem.sampler.workers)
        out["fleet_pdf_units_per_s"] = units / (time.perf_counter() - t0)
    return out


def bench_startup(repeats: int = 3) -> dict:
    """Start-up: ``mcal run --no-report`` of a 1000-sample config against a
    bare ``python -c "import numpy, pandas, pydantic, yaml"``, and ``mcal --help`` / ``mcal run
    --help`` against ``python -c pass``, each a fresh interpreter, in the same run.

    Parameters
    ----------
    repeats : int
        Best of this many.

    Returns
    -------
    dict
        The start-up times [s] and their excess over the bare interpreters [s].
    """
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        cfg: dict = {
            "name": "startup",
            "noise": {"white": 1e-5},
            "tilt": {"convention": "body", "alpha": {"dist": "normal", "sigma": 5}},
            "monte_carlo": {"samples": 1000},
            "output": {"dir": str(Path(tmp) / "out"), "samples": False},
        }
        path = Path(tmp) / "startup.yaml"
        path.write_text(yaml.safe_dump(cfg))
        cmds = {
            "bare": [sys.executable, "-c", "import numpy, pandas, pydantic, yaml"],
            "run": [sys.executable, "-m", "mcal", "run", str(path), "--no-report"],
            "python": [sys.executable, "-c", "pass"],
            "help": [sys.executable, "-m", "mcal", "--help"],
            "run_help": [sys.executable, "-m", "mcal", "run", "--help"],
        }
        best = dict.fromkeys(cmds, np.inf)
        for _ in range(repeats):
            for k, cmd in cmds.items():
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                best[k] = min(best[k], time.perf_counter() - t0)
    return {
        "startup_run_s": best["run"],
        "startup_bare_s": best["bare"],
        "startup_over_bare_s": best["run"] - best["bare"],
        "help_s": max(best["help"], best["run_help"]),
        "python_s": best["python"],
        "help_over_python_s": max(best["help"], best["run_help"]) - best["python"],
    }


def _engine_times(
    model: SimulationModel,
    full: SimulationModel,
    samples: int,
    repeats: int,
    workers: int,
    k: str,
    stage: Callable[[], None],
) -> tuple[dict, float]:
    """The best time [s] of each engine measurement over the interleaved repeats (keys of
    :func:`_rates`), and the pool's start-up time [s]; ``stage()`` after each repeat.
    """
    keys = (
        "engine", "rng", "full", "full_rng", "parallel", "full_parallel", "parallel_cold",
        "numpy", "full_numpy",
    )  # fmt: skip
    t = dict.fromkeys(keys, np.inf)
    P = model.scheme.n_positions

    # The pool of worker processes is started once, as `mcal run` keeps one for a run (its
    # sweep values, budget runs): its start-up (fork, the workers' first pages) is measured
    # apart, and "cold" is a run that starts its own pool.
    pool = LocalExecutor(workers, keep=True)
    t0 = time.perf_counter()
    if workers > 1:
        simulate(model, 4 * BLOCK * workers, seed=0, executor=pool, kernel=k)
    pool_start = time.perf_counter() - t0

    def engine(m, kernel=k, **kw):
        return functools.partial(simulate, m, samples, seed=0, kernel=kernel, **kw)

    try:
        for _ in range(repeats):  # interleaved: every measurement sees the same machine state
            # one process, as a one-worker `mcal run` is (its blocks on one BLAS thread,
            # mcal.engine.simulate)
            t["engine"] = min(t["engine"], _best(engine(model), 1))
            t["rng"] = min(t["rng"], _best(lambda: rng_bound(samples), 1))
            t["full"] = min(t["full"], _best(engine(full), 1))
            t["full_rng"] = min(t["full_rng"], _best(lambda: rng_bound(samples, positions=P), 1))
            if k != "numpy":
                t["numpy"] = min(t["numpy"], _best(engine(model, "numpy"), 1))
                t["full_numpy"] = min(t["full_numpy"], _best(engine(full, "numpy"), 1))
            if workers > 1:
                for key, m in (("parallel", model), ("full_parallel", full)):
                    t[key] = min(t[key], _best(engine(m, executor=pool), 1))
                cold = engine(model, workers=workers)
                t["parallel_cold"] = min(t["parallel_cold"], _best(cold, 1))
            stage()
    finally:
        pool.close()
    if workers <= 1:
        t["parallel"], t["full_parallel"], t["parallel_cold"] = t["engine"], t["full"], t["engine"]
    if k == "numpy":
        t["numpy"], t["full_numpy"] = t["engine"], t["full"]
    return t, pool_start


def _rates(
    t: dict,
    samples: int,
    naive_samples: int,
    t_naive: float,
    t_full_naive: float,
    pool_start: float,
    workers: int,
) -> dict:
    """The bench's rates [calibrations/s] and their ratios from the best times [s]."""
    r = {
        "engine_per_s": samples / t["engine"],
        "naive_per_s": naive_samples / t_naive,
        "rng_bound_per_s": samples / t["rng"],
        "full_engine_per_s": samples / t["full"],
        "full_naive_per_s": naive_samples / t_full_naive,
        "full_rng_bound_per_s": samples / t["full_rng"],
        "parallel_engine_per_s": samples / t["parallel"],
        "full_parallel_engine_per_s": samples / t["full_parallel"],
        "parallel_cold_engine_per_s": samples / t["parallel_cold"],
        "parallel_pool_start_s": pool_start,
        "parallel_workers": workers,
        "numpy_engine_per_s": samples / t["numpy"],
        "full_numpy_engine_per_s": samples / t["full_numpy"],
    }
    r.update(
        ratio_naive=r["engine_per_s"] / r["naive_per_s"],
        ratio_rng_bound=r["engine_per_s"] / r["rng_bound_per_s"],
        full_ratio_naive=r["full_engine_per_s"] / r["full_naive_per_s"],
        full_ratio_rng_bound=r["full_engine_per_s"] / r["full_rng_bound_per_s"],
        parallel_speedup=r["parallel_engine_per_s"] / r["engine_per_s"],
        full_parallel_speedup=r["full_parallel_engine_per_s"] / r["full_engine_per_s"],
        parallel_cold_speedup=r["parallel_cold_engine_per_s"] / r["engine_per_s"],
        kernel_speedup=r["engine_per_s"] / r["numpy_engine_per_s"],
        full_kernel_speedup=r["full_engine_per_s"] / r["full_numpy_engine_per_s"],
        numpy_ratio_rng_bound=r["numpy_engine_per_s"] / r["rng_bound_per_s"],
        full_numpy_ratio_rng_bound=r["full_numpy_engine_per_s"] / r["full_rng_bound_per_s"],
    )
    return r


def run_bench(
    samples: int = FULL["samples"],
    naive_samples: int = FULL["naive_samples"],
    repeats: int = FULL["repeats"],
    inference: bool = True,
    fleet_units: int = FULL["fleet_units"],
    progress=None,
    startup_repeats: int = FULL["startup_repeats"],
    serial_inference_only: bool = False,
) -> dict:
    """``mcal bench``: the engines, the lean naive loops and the random-number
    bounds, interleaved, then the attribution, the fleet and the start-up.

    Parameters
    ----------
    samples : int
        Engine calibrations per measurement.
    naive_samples : int
        Naive-loop calibrations.
    repeats : int
        Interleaved repeats (best of each kept).
    inference : bool
        Also the attribution and the fleet.
    fleet_units : int
        The fleet's size.
    progress : callable, optional
        ``progress(done, total)`` after each stage (the interleaved repeats, the naive loops,
        the inference, the start-up).
    startup_repeats : int
        Repeats of the start-up measurement.
    serial_inference_only : bool
        The unit attributed serially only (the quick pass).

    Returns
    -------
    dict
        The ``--json`` object: rates [calibrations/s], their ratios (against the naive loop,
        the random-number bound, one worker, numpy), the fleet's and the start-up's figures.
    """
    stages = repeats + 2 + (2 if inference else 0) + 1
    done = 0

    def stage() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, stages)

    from dataclasses import replace

    model = bench_model()
    full = replace(model, noise=Noise(white=1e-5, quantization=1e-7), path="full")
    workers = available_cpus()
    k = "numba" if engine_kernel.installed() else "numpy"
    for m in (model, full):  # warm up (and load the kernel before the pool forks)
        simulate(m, 2 * BLOCK, seed=0, kernel=k)
    t, pool_start = _engine_times(model, full, samples, repeats, workers, k, stage)
    t_naive = _best(lambda: naive_loop(model, naive_samples), repeats)
    stage()
    t_full_naive = _best(lambda: naive_loop(full, naive_samples, quantum=1e-7), repeats)
    stage()
    r = _rates(t, samples, naive_samples, t_naive, t_full_naive, pool_start, workers)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    extra: dict = {}
    if inference:
        extra.update(bench_inference(serial_inference_only))
        stage()
        extra.update(bench_fleet(fleet_units))
        stage()
    startup = bench_startup(startup_repeats)
    stage()
    return {
        **extra,
        **startup,
        **r,
        "engine_kernel": k,
        "peak_rss_mb": peak,
        "samples": samples,
        "naive_samples": naive_samples,
        "repeats": repeats,
        "config": "xu2019 scheme, body convention, white noise 1e-5 (full path: quantum 1e-7), "
        "tilt normal(5″)/uniform(±30″)",
        "machine": f"{platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}",
    }


def fleet_line(r: dict) -> str:
    """The bench's fleet line.

    Parameters
    ----------
    r : dict
        :func:`run_bench`'s result.

    Returns
    -------
    str
        Units per second with and without PDFs against their targets, one unit's time.
    """
    pdf = r.get("fleet_pdf_units_per_s")
    return (
        f"  fleet: {r['fleet_units']} units at {r['fleet_units_per_s']:.2f} units/s "
        f"without reports (target >= 10 on 2 workers), "
        + (f"{pdf:.2f} units/s with their PDFs (target >= 3)" if pdf else "no PDFs")
        + f"; one unit serially {r['unit_s']:.2f} s (target <= 0.5)"
    )


def format_bench(r: dict) -> str:
    """The benchmark result as the text ``mcal bench`` prints.

    Parameters
    ----------
    r : dict
        :func:`run_bench`'s result.

    Returns
    -------
    str
    """
    lines = [
        f"mcal bench ({r['config']}; {r['samples']:,} samples, naive {r['naive_samples']:,})",
        "                      engine    lean naive     RNG bound   engine/naive  engine/bound",
        f"  fast path   {r['engine_per_s']:>12,.0f}  {r['naive_per_s']:>12,.0f}  "
        f"{r['rng_bound_per_s']:>12,.0f}  {r['ratio_naive']:>9.1f} (≥50)  "
        f"{r['ratio_rng_bound']:>6.2f} (≥0.5)",
        f"  full path   {r['full_engine_per_s']:>12,.0f}  {r['full_naive_per_s']:>12,.0f}  "
        f"{r['full_rng_bound_per_s']:>12,.0f}  {r['full_ratio_naive']:>9.1f} (≥25)  "
        f"{r['full_ratio_rng_bound']:>6.2f} (≥0.5)",
        f"  post-estimate kernel: {r['engine_kernel']}"
        + (
            f" — {r['kernel_speedup']:.2f}× / {r['full_kernel_speedup']:.2f}× the numpy engine "
            f"(fast / full path; in numpy {r['numpy_ratio_rng_bound']:.2f} / "
            f"{r['full_numpy_ratio_rng_bound']:.2f} of the bound), the same numbers"
            if r["engine_kernel"] != "numpy"
            else " (pip install 'mcal[fast]' for the compiled one)"
        ),
        f"  on {r['parallel_workers']} workers (one pool, started in "
        f"{r['parallel_pool_start_s']:.2f} s): fast path {r['parallel_engine_per_s']:,.0f} "
        f"calibrations/s = {r['parallel_speedup']:.2f}×, full path "
        f"{r['full_parallel_engine_per_s']:,.0f} = {r['full_parallel_speedup']:.2f}× one worker "
        f"(target ≥ 1.7 on 2 cores); a run starting its own pool "
        f"{r['parallel_cold_speedup']:.2f}×",
        f"  start-up: mcal run --no-report (1000 samples) {r['startup_run_s']:.2f} s, bare "
        f"import of numpy/pandas/pydantic/yaml {r['startup_bare_s']:.2f} s: "
        f"+{r['startup_over_bare_s']:.2f} s (target <= 1.0); mcal --help {r['help_s']:.2f} s, "
        f"python -c pass {r['python_s']:.2f} s: +{r['help_over_python_s']:.2f} s "
        "(target <= 0.5)",
        f"  peak RSS {r['peak_rss_mb']:.0f} MB   [{r['machine']}]",
    ]
    if "inference_s" in r:
        lines.append(
            f"  inference: one unit in {r['inference_s']:.2f} s on {r['inference_workers']} "
            f"worker(s) (target < 3 s; serial {r['inference_serial_s']:.2f} s), converged "
            f"{r['inference_converged']}, smallest ESS {r['inference_min_ess']} "
            f"({r.get('inference_sampler', 'emcee')}) "
            f"(target >= 1000), verdict {r['inference_verdict']}"
        )
        lines.append(fleet_line(r))
    return "\n".join(lines)
