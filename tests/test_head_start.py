"""A head start on a run's work while this process pays a fixed cost the pool must inherit
(mcal.parallel.HeadStart, mcal.compute.LocalExecutor.imap_head_start), and the engine's use
of it: one worker starts on the first blocks in numpy while ``mcal run`` loads the compiled
kernel, and the pool forked after it runs the rest with the kernel (kernel.PENDING).

The forward model here is a few lines of the test's own (``_square``); the engine's numbers are
compared with a one-process numpy run of the same seed, bit for bit.
"""

from __future__ import annotations

import multiprocessing
import time

import pytest

from mcal import parallel
from mcal.compute import LocalExecutor
from mcal.engine import kernel
from mcal.engine.simulate import BLOCK, Noise, simulate

from .test_engine import model
from .test_kernel import _same_result, needs_numba, numba_installed_not_loaded

pytestmark = pytest.mark.skipif(
    parallel.start_method() != "fork", reason="the head start needs forked workers"
)


def _square(item):
    kind, x = item
    if x == "boom":
        raise ValueError("item boom failed")
    time.sleep(0.02)
    return kind, x * x


def _claims(monkeypatch) -> list[int]:
    """The number of items the first worker had claimed at each stop (recorded here)."""
    seen: list[int] = []
    stop = parallel.HeadStart.stop

    def recording(self):
        seen.append(stop(self))
        return seen[-1]

    monkeypatch.setattr(parallel.HeadStart, "stop", recording)
    return seen


def test_the_first_worker_starts_while_this_process_works_and_the_pool_takes_the_rest(
    monkeypatch,
):
    """While work() sleeps 0.3 s here, the first worker (20 ms an item) claims some of the 40
    head items; the pool, forked after work(), gets the items after them from rest(j, value),
    with work()'s value. Every item's result once, in order; progress counts them."""
    claims = _claims(monkeypatch)
    asked = []

    def rest(j, value):
        asked.append((j, value))
        return [(value, x) for x in range(j, 60)]

    done = []
    ex = LocalExecutor(2)
    got = list(
        ex.imap_head_start(
            _square,
            [("head", x) for x in range(40)],
            lambda: time.sleep(0.3) or "pool",
            rest,
            done.append,
        )
    )
    (j,) = claims
    assert 1 <= j < 40, j  # 0.3 s against 20 ms an item: some, not all
    assert asked == [(j, "pool")]
    assert got == [("head", x * x) for x in range(j)] + [("pool", x * x) for x in range(j, 60)]
    assert done == list(range(1, 61))
    assert not multiprocessing.active_children()  # the first worker and the pool are gone


def test_a_kept_pool_is_the_executors_and_the_callers_blas_comes_back_when_it_stops():
    """With keep, the pool forked after work() is the executor's for its later calls (no head
    start then). This process's BLAS is held to one thread from the first worker's start until
    the kept pool stops: the first worker's end hands the limit over instead of lifting it."""
    from threadpoolctl import threadpool_limits

    from .test_engine import _blas_threads

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads(None)
        ex = LocalExecutor(2, keep=True)
        try:
            assert ex.can_head_start()
            head = [("head", x) for x in range(4)]
            got = list(ex.imap_head_start(_square, head, lambda: 0, lambda j, v: head[j:]))
            assert got == [("head", x * x) for x in range(4)]
            assert not ex.can_head_start()  # the kept pool is started
            held = _blas_threads(None)
            assert list(ex.imap(_square, [("later", 3)])) == [("later", 9)]
        finally:
            ex.close()
        assert held == [1] * len(before)
        assert _blas_threads(None) == before == [2] * len(before)
    assert not LocalExecutor(1).can_head_start()  # one worker: nothing to overlap


@pytest.mark.parametrize("where", ["head", "pool", "work"])
def test_an_error_in_either_part_is_raised_here_and_leaves_no_process(monkeypatch, where):
    """An item that raises on the first worker or on the pool, or work() raising here: the
    exception reaches the caller as it was, and every worker is stopped."""
    claims = _claims(monkeypatch)

    def work():
        if where == "work":
            raise RuntimeError("work failed")
        time.sleep(0.2)

    head = [("head", "boom" if where == "head" else x) for x in range(20)]
    tail = [("pool", x) for x in range(20, 30)] + [("pool", "boom")] * (where == "pool")

    def rest(j, _):
        return head[j:] + tail

    match = "work failed" if where == "work" else "item boom failed"
    with pytest.raises((RuntimeError, ValueError), match=match):
        list(LocalExecutor(2).imap_head_start(_square, head, work, rest))
    assert not multiprocessing.active_children()
    if where == "head":
        assert claims == [1]  # the first worker stopped at the item that raised


@needs_numba
def test_a_run_whose_kernel_is_pending_gives_the_one_process_numpy_numbers(monkeypatch):
    """simulate with kernel.PENDING on a local executor with no pool: the first worker runs
    blocks in numpy while this process loads the kernel (made to take 0.5 s here), the kept
    pool forked after it runs the rest with it. Bit for bit the numbers of one process in
    numpy; the first worker did some of the blocks; the kernel is loaded after, and a later
    run on the kept pool takes the kernel with no head start."""
    claims = _claims(monkeypatch)
    monkeypatch.setattr(kernel, "_post", None)  # as in a fresh `mcal run`
    monkeypatch.setattr(kernel, "load", _slow(kernel.load))
    m = model(Noise(white=1e-5))
    n = 200 * BLOCK + 123
    ref = simulate(m, n, seed=7, kernel="numpy")
    ex = LocalExecutor(2, keep=True)
    try:
        _same_result(ref, simulate(m, n, seed=7, executor=ex, kernel=kernel.PENDING))
        assert kernel.loaded()
        assert kernel.resolve(kernel.PENDING, 0) == "numba"
        _same_result(ref, simulate(m, n, seed=7, executor=ex, kernel=kernel.PENDING))
    finally:
        ex.close()
    assert len(claims) == 1 and 1 <= claims[0], claims


def _slow(load):
    def slow():
        if kernel._post is None:
            time.sleep(0.5)
        return load()

    return slow


def test_a_pending_kernel_that_does_not_load_runs_numpy_with_one_warning(monkeypatch):
    """'auto' deferred (kernel.PENDING) and the load failing when the engine settles it: one
    warning, the rest of the run in numpy on the pool, the one-process numbers."""

    def broken():
        time.sleep(0.3)
        raise ImportError("Numba needs NumPy 2.3 or less")

    numba_installed_not_loaded(monkeypatch, broken)
    assert kernel.resolve("auto", kernel.MIN_BLOCKS * 2, 2, defer=True) == kernel.PENDING
    m = model(Noise(white=1e-5))
    n = 120 * BLOCK
    ref = simulate(m, n, seed=2, kernel="numpy")
    with pytest.warns(UserWarning, match=r"numba's kernel does not load \(ImportError: Numba"):
        got = simulate(m, n, seed=2, executor=LocalExecutor(2), kernel=kernel.PENDING)
    _same_result(ref, got)
    assert kernel.resolve(kernel.PENDING, 0) == "numpy"  # settled: no second attempt


def test_defer_leaves_only_autos_load_pending(monkeypatch):
    """resolve(defer=True): 'auto' that would load numba gives PENDING, without loading it;
    a loaded kernel is 'numba' at once; too short a run is numpy; an explicit kernel is as
    without defer; without defer 'auto' loads it there."""
    loads: list[int] = []
    numba_installed_not_loaded(monkeypatch, lambda: loads.append(1))
    enough = kernel.MIN_BLOCKS * 2
    assert kernel.resolve("auto", enough, 2, defer=True) == kernel.PENDING
    assert kernel.resolve(kernel.PENDING, 0) == kernel.PENDING  # still to load
    assert kernel.resolve("auto", enough - 1, 2, defer=True) == "numpy"
    assert kernel.resolve("numpy", enough, 2, defer=True) == "numpy"
    assert loads == []
    assert kernel.resolve("auto", enough, 2) == "numba" and loads == [1]  # loaded here
    monkeypatch.setattr(kernel, "_post", object())
    assert kernel.resolve("auto", enough, 2, defer=True) == "numba"
