"""The vectorised, chunked Monte Carlo of multi-position calibrations under tilt.

Each sample is one complete calibration: tilt angles and true coefficients are drawn, the
outputs of every position are formed (or, on the fast path, their least-squares image), the
coefficients are estimated by least squares and compared with the truth.

Random numbers
    Samples are generated in blocks of :data:`BLOCK` samples; block b of stream s has its own
    generator ``PCG64(SeedSequence(seed, spawn_key=(s, b)))`` and draws its inputs in a fixed
    order (tilt, coefficient spread, noise). A chunk is a whole number of blocks, so the
    samples — and, through :mod:`.stats`, the statistics — are identical whatever the chunk.

Paths
    ``full``: per-position outputs ``u_p = k0 + K f_p + noise``, optionally quantised, then
    ``M = H u`` (paper eq. 9). ``fast``: without quantisation the estimate is linear in the
    outputs, so the noise-free estimate is formed from ``F = H f`` and the Gaussian noise of
    the estimate is drawn directly with covariance ``σ²(AᵀA)⁻¹ + σ_d² (HD)(HD)ᵀ`` per
    accelerometer (white noise σ, bias drift σ_d; DESIGN §2.5). ``auto`` takes ``fast`` unless
    quantisation is on.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import pandas as pd

from ..compute import LocalExecutor
from ..parallel import one_blas_thread
from ..physics.coefficients import COEFFICIENTS, RAD_TO_ARCSEC
from . import kernel as _kernel
from .allocator import keep_freed_memory
from .draws import _chunk, _draw_block, _Draws, _source_rng, add_output_noise, block_rng
from .inputs import (
    BLOCK,
    PREVIEW,
    TILT_COLUMNS,
    Conformity,
    EstimateNoise,
    Noise,
    SimulationModel,
    SimulationResult,
    TableErrors,
    Tilt,
)
from .stats import StreamingStats, block_slices

#: Worker tasks per worker and run (whole groups of blocks). Each task carries the model and
#: an empty quantile histogram and returns its statistics; measured at 4e6 samples on two
#: workers, 4 gave 1.74-1.75× (full path) and 1.90-1.93× (fast), 8 gave 1.59-1.66× and
#: 1.75-1.84×, 16 1.57-1.65× and 1.68-1.74×.
TASKS_PER_WORKER = 4


def simulate(
    model: SimulationModel,
    n: int,
    seed: int,
    stream: int = 0,
    chunk: int = BLOCK,
    keep_samples: bool = False,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
    sink: Callable[[pd.DataFrame], None] | None = None,
    executor=None,
    kernel: str | None = None,
) -> SimulationResult:
    """Run ``n`` calibrations of ``model`` and accumulate their statistics.

    Parameters
    ----------
    model : SimulationModel
    n : int
        Number of calibrations.
    seed : int
        Root seed (the config's ``seed``).
    stream : int
        Independent stream index (the sweep index).
    chunk : int
        Samples per chunk; rounded down to a whole number of blocks (at least one). Only the
        memory use depends on it, not the numbers.
    keep_samples : bool
        Keep the per-sample table (DESIGN §3 columns).
    progress : callable(done, total), optional
    workers : int
        Processes for the chunks after the first (default 1: this process). The numbers are
        bit-identical for any number of workers: every block has its own stream, and the
        per-block statistics are merged in block order. The blocks this process runs keep to
        one BLAS thread, as the workers' do (the caller's threads are given back after).
    sink : callable(frame), optional
        With ``keep_samples``, takes each chunk's per-sample frame in block order as it is
        made (streamed to disk) instead of keeping them: ``samples`` is then None.
    executor : a :mod:`mcal.compute` executor, optional
        Where the chunks run (a Dask cluster); default ``workers`` local processes.
    kernel : {'auto', 'numpy', 'numba'}, optional
        The post-estimate work in numpy or compiled (:mod:`.kernel`; ``compute.kernel``):
        the same numbers, only the time differs. Default 'auto'. :data:`.kernel.PENDING`
        (``mcal run``: ``auto`` chose numba and left its load here) loads it beside a first
        worker's blocks where a local pool is about to start, before the run otherwise.

    Returns
    -------
    SimulationResult
    """
    keep_freed_memory()
    # the per-sample table needs numpy's per-sample flags: no block of such a run is the kernel's
    blocks = 0 if keep_samples else -(-n // BLOCK)
    used = _kernel.resolve(kernel, blocks, executor.workers if executor is not None else workers)
    if keep_samples:
        used = "numpy"
    return _simulate(
        model, n, seed, stream, chunk, keep_samples, progress, workers, sink, executor, used
    )


#: The engine runs on worker processes only when each has at least this many blocks
#: (a pool costs ~10 ms to fork; a block ~6 ms on the fast path).
MIN_BLOCKS_PER_WORKER = 8


#: The smallest engine task, in blocks: 16 blocks are ~0.1 s on the fast path, a hundred times
#: a Dask task's scheduling cost (~1 ms). At 10⁶ samples a value (60 blocks for 2 workers) it
#: makes 4 tasks instead of 8 of 7.5 blocks (57 ms each); a 25-value sweep, 2 runs of
#: ``python scripts/dask_settings.py sweep``: 6.15-6.19 s locally and 6.70-6.74 s on a 2-worker
#: Dask cluster, against 6.69-6.84 s and 7.12-8.05 s with no minimum. From 2·10⁶ samples up
#: TASKS_PER_WORKER sets the size.
MIN_TASK_BLOCKS = 16


def task_chunks(n_chunks: int, workers: int, per_chunk: int, keep_samples: bool) -> int:
    """Chunks in one worker task: about
    :data:`TASKS_PER_WORKER` tasks each, none under :data:`MIN_TASK_BLOCKS` blocks, unless the
    samples are kept, whose frames travel back (tasks of about four blocks bound the memory).

    Parameters
    ----------
    n_chunks : int
        The run's chunks.
    workers : int
        Worker processes.
    per_chunk : int
        Blocks per chunk.
    keep_samples : bool
        The per-sample table is kept.

    Returns
    -------
    int
    """
    k = max(-(-n_chunks // (TASKS_PER_WORKER * workers)), -(-MIN_TASK_BLOCKS // per_chunk), 1)
    if keep_samples:
        k = min(k, max(1, 4 // per_chunk))
    return k


def task_sizes(n_chunks: int, workers: int, per_chunk: int, keep_samples: bool) -> list[int]:
    """Chunks in each worker task, in order: :func:`task_chunks` each, except near the end of
    a run whose tasks are at least twice :data:`MIN_TASK_BLOCKS` blocks. There each task is
    what is left over ``2·workers``, down to :data:`MIN_TASK_BLOCKS` blocks (guided
    scheduling), so that the workers end within a small task of each other: with equal tasks
    a worker a few per cent slower than the other kept it waiting 0.09-0.55 s at the end of
    a 1.6·10⁷-sample run (tasks of ~1 s; docs/performance.md). The numbers do not depend on
    it.

    Parameters
    ----------
    n_chunks : int
        The run's chunks.
    workers : int
        Worker processes.
    per_chunk : int
        Blocks per chunk.
    keep_samples : bool
        The per-sample table is kept (tasks of :func:`task_chunks`, all equal).

    Returns
    -------
    list of int
        Chunks per task, summing to ``n_chunks``.
    """
    k = task_chunks(n_chunks, workers, per_chunk, keep_samples)
    small = -(-MIN_TASK_BLOCKS // per_chunk)
    if keep_samples or k < 2 * small:
        return [min(k, n_chunks - i) for i in range(0, n_chunks, k)]
    sizes, left = [], n_chunks
    while left:
        size = min(k, max(small, -(-left // (2 * workers))), left)
        sizes.append(size)
        left -= size
    return sizes


def _run_chunks(
    model,
    n,
    seed,
    stream,
    noise,
    chunks,
    keep_samples,
    stats,
    counts,
    sink=None,
    preview=False,
    kernel="numpy",
):
    """Feed the chunks ``[(b0, last), ...]`` through the engine into ``stats`` and
    ``counts``; returns the per-sample frames (when kept, unless ``sink`` takes each as it is
    made) and, with ``preview``, the first :data:`PREVIEW` samples as a frame. With
    ``kernel`` 'numba' the blocks after the pilot go through :class:`.kernel.BlockPass`.
    """
    frames, first = [], None
    block_pass = None  # the compiled kernel, once the bins are set
    for b0, last in chunks:
        sizes = np.array([min(BLOCK, n - b * BLOCK) for b in range(b0, last)])
        draws = _Draws.join(
            [
                _draw_block(
                    model,
                    block_rng(seed, stream, b0 + i),
                    int(m),
                    noise,
                    functools.partial(_source_rng, seed, stream, b0 + i),
                )
                for i, m in enumerate(sizes)
            ]
        )
        m = int(sizes.sum())
        angles, true, est = _chunk(model, draws, m, noise)
        if kernel == "numba" and stats.binned and not keep_samples and not preview:
            if block_pass is None:
                block_pass = _kernel.BlockPass(stats, model)
            for cut in block_slices(sizes):
                block_pass.update(counts, true if true.shape[1] == 1 else true[:, cut], est[:, cut])
            continue
        err = est - true
        stats.update(err, sizes)
        passed, p_all = counts.update(model, true, est)
        if keep_samples or (preview and first is None):
            frame = _frame(angles, true, est, err, passed, p_all)
            if first is None:
                first = frame.iloc[:PREVIEW].copy()
            if keep_samples and sink is not None:
                sink(frame)
            elif keep_samples:
                frames.append(frame)
    return frames, first


def _samples_of(chunks, n: int) -> int:
    """Samples in the chunks ``[(b0, last), ...]`` of an n-sample run (the last block short)."""
    return sum(min(last * BLOCK, n) - b0 * BLOCK for b0, last in chunks)


def _worker_task(task):
    """(model, n, seed, stream, chunks, keep_samples, empty stats) -> (stats, counts, frames)
    of a run's later chunks on a worker process (picklable, module level).
    """
    model, n, seed, stream, chunks, keep_samples, stats, kernel = task
    noise = model.estimate_noise() if model.resolved_path == "fast" else None
    counts = _ConformityCounter()
    # One BLAS thread per worker: two processes with two OpenBLAS threads each ran the full
    # path at 0.86× the single process; pinned, 1.86×. The local pool's workers keep to one
    # thread from their start (mcal.parallel); this covers the executors' workers too (Dask).
    # Only a library above one thread is set: after a fork, setting OpenBLAS at all restarts
    # its threads, which then spin (mcal.parallel._limit_blas).
    keep_freed_memory()
    with one_blas_thread():
        frames, _ = _run_chunks(
            model, n, seed, stream, noise, chunks, keep_samples, stats, counts, kernel=kernel
        )
    return stats, counts, frames


def _tasks(model, n, seed, stream, rest, workers, per_chunk, keep_samples, err_stats, kernel):
    """The worker tasks of the chunks after the first (:func:`task_sizes` of them, in order)
    and each task's samples.
    """
    cuts = np.cumsum([0, *task_sizes(len(rest), workers, per_chunk, keep_samples)])
    groups = [rest[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    tasks = [
        (model, n, seed, stream, g, keep_samples, err_stats.empty_like(), kernel) for g in groups
    ]
    return tasks, [_samples_of(g, n) for g in groups]


#: The head start's tasks, in blocks (:func:`_head_start`): small, so that the first worker's
#: task in hand when the kernel is loaded ends soon after the pool starts.
HEAD_TASK_BLOCKS = MIN_TASK_BLOCKS


def _head_start(ex, model, n, seed, stream, rest, workers, per_chunk, err_stats):
    """The results (an iterator) of the chunks ``rest`` when ``auto`` chose the compiled
    kernel and this process has not loaded it (:data:`.kernel.PENDING`), on a local executor
    that has no pool yet; None when the run is too short for it.

    One worker starts on the first chunks in numpy, in tasks of :data:`HEAD_TASK_BLOCKS`
    blocks (at most a quarter of the run), while this process loads the kernel (0.4-0.7 s);
    the pool forked after it runs the chunks the first worker did not claim with the kernel
    (:meth:`mcal.compute.LocalExecutor.imap_head_start`). The same numbers: every block is
    drawn from its own stream and merged in block order, and both kernels give the same bits.
    """
    k = max(1, HEAD_TASK_BLOCKS // per_chunk)
    groups = [rest[i : i + k] for i in range(0, len(rest) // 4 // k * k, k)]
    if not groups:
        return None
    head = [(model, n, seed, stream, g, False, err_stats.empty_like(), "numpy") for g in groups]

    def later(j, kernel):
        return _tasks(model, n, seed, stream, rest[j * k :], workers, per_chunk, False,
                      err_stats, kernel)[0]  # fmt: skip

    return ex.imap_head_start(_worker_task, head, _kernel.settle, later)


def _worker_results(
    ex, model, n, seed, stream, rest, workers, per_chunk, keep_samples, err_stats, kernel,
    progress, done,
):  # fmt: skip
    """The results of the chunks ``rest`` on the executor's workers (tasks sized for
    ``workers`` of them), in order, and whether the caller reports the progress from each
    result's samples: it does for the head start (:func:`_head_start`, when the kernel is
    :data:`.kernel.PENDING`); otherwise the executor reports it task by task.
    """
    if kernel == _kernel.PENDING and isinstance(ex, LocalExecutor) and ex.can_head_start():
        head = _head_start(ex, model, n, seed, stream, rest, workers, per_chunk, err_stats)
        if head is not None:
            return head, True
    kernel = _kernel.settle() if kernel == _kernel.PENDING else kernel
    tasks, sizes = _tasks(
        model, n, seed, stream, rest, workers, per_chunk, keep_samples, err_stats, kernel
    )

    def report(i, total):
        if progress is not None:
            progress(done + sum(sizes[:i]), n)

    window = 2 * workers if keep_samples else None  # frames: a bounded number in flight
    return ex.imap(_worker_task, tasks, report, window), False


def _simulate(
    model,
    n,
    seed,
    stream,
    chunk,
    keep_samples,
    progress,
    workers=1,
    sink=None,
    executor=None,
    kernel="numpy",
):
    noise = model.estimate_noise() if model.resolved_path == "fast" else None
    per_chunk = max(1, chunk // BLOCK)
    n_blocks = -(-n // BLOCK)
    err_stats = StreamingStats(12)
    counts = _ConformityCounter()
    chunks = [(b0, min(b0 + per_chunk, n_blocks)) for b0 in range(0, n_blocks, per_chunk)]
    # The first chunk runs here: its samples set the quantile histogram's bins (the pilot)
    # and the preview; the rest run here or, split into tasks of whole chunks, on workers.
    # This process's blocks keep to one BLAS thread, as the workers' do: with OpenBLAS's
    # default (a thread per core), the one-worker `mcal run` of 1.6·10⁷ samples took the same
    # time and spun on the other core (CPU 20.6 s against 11.5 s; docs/performance.md).
    with one_blas_thread():
        frames, first = _run_chunks(
            model, n, seed, stream, noise, chunks[:1], keep_samples, err_stats, counts, sink,
            True,
        )  # fmt: skip
    done = _samples_of(chunks[:1], n)
    if progress is not None:
        progress(done, n)
    rest = chunks[1:]
    if executor is not None:
        workers = executor.workers
    workers = min(workers, (n_blocks - chunks[0][1]) // MIN_BLOCKS_PER_WORKER)
    if workers > 1 and err_stats.binned:
        ex = executor if executor is not None else LocalExecutor(workers)
        results, by_counts = _worker_results(
            ex, model, n, seed, stream, rest, workers, per_chunk, keep_samples, err_stats,
            kernel, progress, done,
        )  # fmt: skip
        for st, ct, fr in results:
            err_stats.merge(st)
            counts.merge(ct)
            for f in fr:
                if sink is not None:
                    sink(f)
                else:
                    frames.append(f)
            if by_counts and progress is not None:
                done += ct.n
                progress(done, n)
    else:
        kernel = _kernel.settle() if kernel == _kernel.PENDING else kernel
        with one_blas_thread():
            for c in rest:
                fr, _ = _run_chunks(model, n, seed, stream, noise, [c], keep_samples, err_stats,
                                    counts, sink, kernel=kernel)  # fmt: skip
                frames.extend(fr)
                done += _samples_of([c], n)
                if progress is not None:
                    progress(done, n)
    samples = pd.concat(frames, ignore_index=True) if keep_samples and sink is None else None
    assert first is not None  # n >= 1: the first chunk sets it
    return SimulationResult(
        n=n,
        path=model.resolved_path,
        errors=err_stats.result(),
        pass_count=counts.passed[:12].copy(),
        pass_all_count=int(counts.passed[12]),
        conformity=counts.result(model),
        preview=first,
        samples=samples,
    )


def simulate_arrays(
    model: SimulationModel, n: int, seed: int, stream: int = 0, first_block: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """True and estimated coefficients of n calibrations, drawn block
    by block exactly as :func:`simulate` draws them (the same numbers for the same seed and
    stream), for studies that decide on the samples afterwards (mcal design, samples: auto).

    Parameters
    ----------
    model : SimulationModel
        The engine model.
    n : int
        Calibrations.
    seed : int
        The config's ``seed``.
    stream : int
        The run's stream (:func:`block_rng`).
    first_block : int
        The first block's index: the samples continue a run's stream from there.

    Returns
    -------
    true, est : ndarray[12, n]
        True and estimated coefficients, in the model's form.
    """
    noise = model.estimate_noise() if model.resolved_path == "fast" else None
    true_parts, est_parts = [], []
    keep_freed_memory()
    for b in range(first_block, first_block + -(-n // BLOCK)):
        m = min(BLOCK, n - (b - first_block) * BLOCK)
        d = _draw_block(
            model,
            block_rng(seed, stream, b),
            m,
            noise,
            functools.partial(_source_rng, seed, stream, b),
        )
        _, true, est = _chunk(model, d, m, noise)
        true_parts.append(np.broadcast_to(true, est.shape))
        est_parts.append(est)
    return np.concatenate(true_parts, axis=1), np.concatenate(est_parts, axis=1)


def _counts(ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trues per row of a mask [12, n] and of the samples true in every row (ndarray[13]),
    and that all-rows mask [n].
    """
    # count_nonzero of each row: 5× the speed of ok.sum(axis=1) at 16 384 samples.
    every = np.asarray(ok.all(axis=0))
    rows = [np.count_nonzero(r) for r in ok]
    return np.array([*rows, np.count_nonzero(every)], dtype=np.int64), every


class _ConformityCounter:
    """Pass counts and the good/pass contingency per coefficient and for all (index 12)."""

    def __init__(self):
        self.passed = np.zeros(13, dtype=np.int64)
        self.good_pass = np.zeros(13, dtype=np.int64)
        self.good = np.zeros(13, dtype=np.int64)
        self.within_t = np.zeros(13, dtype=np.int64)
        self.within_outer = np.zeros(13, dtype=np.int64)
        self.n = 0

    @staticmethod
    def _within(model, which, x):
        """(count per coefficient and of all [13], mask [12, n], all-rows mask [n]) of x
        within the limits (inclusive).
        """
        lo, hi = model.limits_for(which)
        ok = x >= lo[:, None]
        ok &= x <= hi[:, None]
        counts, every = _counts(ok)
        return counts, ok, every

    def update(self, model: SimulationModel, true: np.ndarray, est: np.ndarray):
        npass, passed, p_all = self._within(model, "accept", est)
        n = est.shape[1]
        good = (true >= model.lower[:, None]) & (true <= model.upper[:, None])
        if model.accept_lower is not None:  # a guarded rule: count the statements too
            self.within_t += self._within(model, "tolerance", est)[0]
            self.within_outer += self._within(model, "outer", est)[0]
        self.passed += npass
        self.n += n
        if good.shape[1] == 1:  # fixed true coefficients: good is one flag per coefficient
            g = np.append(good[:, 0], good[:, 0].all())
            self.good_pass += np.where(g, npass, 0)
            self.good += np.where(g, n, 0)
        else:
            self.good_pass += _counts(good & passed)[0]
            self.good += _counts(good)[0]
        return passed, p_all

    def add(self, n: int, passed, good, good_pass, within_t, within_outer) -> None:
        """Add the counts ([13] each) of n samples (from :class:`.kernel.BlockPass`)."""
        self.passed += passed
        self.good += good
        self.good_pass += good_pass
        self.within_t += within_t
        self.within_outer += within_outer
        self.n += n

    def merge(self, other: _ConformityCounter) -> None:
        """Add another counter's counts (of other blocks)."""
        for name in ("passed", "good_pass", "good", "within_t", "within_outer"):
            getattr(self, name).__iadd__(getattr(other, name))
        self.n += other.n

    def result(self, model: SimulationModel) -> Conformity:
        gp = self.good_pass
        simple = model.accept_lower is None
        return Conformity(
            good_pass=gp.copy(),
            good_fail=self.good - gp,
            bad_pass=self.passed - gp,
            bad_fail=self.n - self.good - (self.passed - gp),
            within_tolerance=self.passed.copy() if simple else self.within_t.copy(),
            within_outer=self.passed.copy() if simple else self.within_outer.copy(),
        )


def _frame(angles, true, est, err, passed, p_all) -> pd.DataFrame:
    data = {name: angles[a] * RAD_TO_ARCSEC for a, name in enumerate(TILT_COLUMNS)}
    true = np.broadcast_to(true, est.shape)
    for kind, arr in (("true", true), ("est", est), ("err", err)):
        for c, name in enumerate(COEFFICIENTS):
            data[f"{kind}_{name}"] = arr[c]
    for c, name in enumerate(COEFFICIENTS):
        data[f"pass_{name}"] = passed[c]
    data["pass_all"] = p_all
    return pd.DataFrame(data)


__all__ = [
    "BLOCK",
    "MIN_BLOCKS_PER_WORKER",
    "MIN_TASK_BLOCKS",
    "PREVIEW",
    "TASKS_PER_WORKER",
    "TILT_COLUMNS",
    "Conformity",
    "EstimateNoise",
    "Noise",
    "SimulationModel",
    "SimulationResult",
    "TableErrors",
    "Tilt",
    "add_output_noise",
    "block_rng",
    "simulate",
    "simulate_arrays",
    "task_chunks",
    "task_sizes",
]
