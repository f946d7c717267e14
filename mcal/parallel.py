"""Independent pieces of work spread over the machine's cores, and stopped at once.

The fits of one attribution (one per unit of a measured file, one per simulated unit of a
validation), the engine's blocks and the reports are independent: each has its own random
stream, so the results are the same whatever the number of workers (tests/test_inference.py).
With one worker they run in this process.

Workers are processes of :class:`WorkerPool`: forked on Linux (no re-import, about 10 ms to
start), started by ``forkserver`` or ``spawn`` elsewhere (fork is unsafe on macOS, absent on
Windows). Each worker has a pipe of its own to this process and nothing else in common with
it or with the other workers. That is what lets an interrupted run stop its workers at once:
``multiprocessing.Pool`` shares one task queue and one result queue between all workers, each
guarded by a lock that a worker holds while it waits for a task or sends a result. A worker
killed while holding one (SIGTERM to the process group does that), or the pool's task thread
waiting for a bounded window, left ``Pool.terminate`` waiting forever (seen: ``mcal run``
alive 60-120 s after Ctrl-C). Here a stopped pool's workers are simply killed: no lock, no
half-written message can outlive them. A worker that dies on its own is an error naming it,
not a hang.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import os
import pickle
import signal
import sys
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import wait
from typing import Any

from threadpoolctl import ThreadpoolController

from . import runtime


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int | str) -> int:
    """The number of worker processes.

    Parameters
    ----------
    workers : int or 'auto'
        A config's or the command line's value; ``'auto'`` is the available CPUs.

    Returns
    -------
    int
        ``mcal.options(workers=n)`` (``MCAL_WORKERS`` for the command line) where set, else
        ``workers`` resolved.
    """
    if runtime.get("workers"):
        return int(runtime.get("workers"))
    return available_cpus() if workers == "auto" else int(workers)


class WorkerError(RuntimeError):
    """A task that raised in a worker whose exception could not be sent back as it was."""


def _start_worker(state: dict) -> None:
    """What every worker does first: its signals (:func:`_ignore_interrupts`, then unblocked:
    the parent blocks them around the fork, see :class:`WorkerPool`), the parent's options
    (``state``, :func:`mcal.runtime.snapshot`) and one BLAS thread.
    """
    _ignore_interrupts()
    _unblock_interrupts()
    runtime.adopt(state)
    _one_blas_thread()


def _serve(conn, state: dict) -> None:
    """A worker's loop: receive ``(fn, item)``, send back ``(True, fn(item))`` or
    ``(False, exception)``; ``None`` or a closed pipe ends it. The worker takes on the
    parent's options (``state``, :func:`mcal.runtime.snapshot`) and is a process mcal owns.
    """
    _start_worker(state)
    # What the worker inherited (modules, the problem, mcal's and its libraries' objects: some
    # 200 000) is never garbage: out of the collector's way, a full collection scans only what
    # the tasks made. In eight acceptance PDFs, four full collections took 1.0-1.5 s over it
    # all, 0.26 s frozen (scripts/acceptance_parts.py, docs/performance.md).
    gc.freeze()
    first = True
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            break
        if task is None:
            break
        fn, item = task
        try:
            reply = (True, fn(item))
        except Exception as e:  # noqa: BLE001 - sent to the parent, raised there
            e.add_note("in a worker process:\n" + "".join(traceback.format_exception(e)))
            reply = (False, e)
        try:
            try:
                conn.send(reply)
            except (pickle.PicklingError, TypeError, AttributeError):
                text = "".join(traceback.format_exception(reply[1])) if not reply[0] else ""
                conn.send((False, WorkerError(text or "a task's result could not be pickled")))
        except (BrokenPipeError, EOFError, OSError):  # the parent is gone
            break
        if first:
            # What the first task loaded stays for the worker's life (WeasyPrint and its fonts
            # and style sheets, the corner figure): frozen too, after one full collection.
            # An acceptance PDF's full collections then take about half as long
            # (scripts/acceptance_parts.py, docs/performance.md).
            first = False
            del task, fn, item, reply
            gc.collect()
            gc.freeze()
    conn.close()


class WorkerPool:
    """``workers`` processes, each with a pipe of its own (module docstring).

    Parameters
    ----------
    workers : int
        Processes to start (now).
    serve : callable, optional
        Each worker's loop, ``serve(conn, state, *args)`` (default :func:`_serve`: tasks
        sent one at a time; :class:`HeadStart` gives its own).
    args : tuple
        Its further arguments, inherited by the workers.
    """

    def __init__(self, workers: int, serve: Callable | None = None, args: tuple = ()):
        ctx: Any = multiprocessing.get_context(start_method())
        serve = _serve if serve is None else serve
        self._procs: list = []
        self._conns: list = []
        # This process's BLAS is held to one thread while the pool lives, so that forked
        # workers inherit one thread and never set it themselves (_limit_blas); restored
        # when the pool stops.
        self._blas = _limit_blas()
        try:
            for _ in range(workers):
                here, there = ctx.Pipe(duplex=True)
                p = ctx.Process(target=serve, args=(there, runtime.snapshot(), *args), daemon=True)
                # A Ctrl-C or SIGTERM that reaches the new process before it has set its own
                # handlers would interrupt Python's after-fork hooks and print their traceback:
                # the signals stay blocked over the fork, the worker unblocks them once its
                # handlers are set, and the parent receives what arrived meanwhile right after.
                # The worker is listed before that: an interrupt raised as the signals are
                # unblocked reaches abort() with every started worker in hand (one left out
                # lived on, its SIGINT ignored, holding the terminal's stderr open).
                with _interrupts_blocked():
                    p.start()
                    self._procs.append(p)
                    self._conns.append(here)
                    there.close()
        except BaseException:
            self.abort()
            raise
        self.workers = workers
        self.broken = False

    def __repr__(self) -> str:
        """``WorkerPool(2 workers)``."""
        return f"WorkerPool({len(self._procs)} workers{', stopped' if self.broken else ''})"

    def imap(
        self,
        fn: Callable,
        items: Sequence,
        progress: Callable[[int, int], None] | None = None,
        window: int | None = None,
    ) -> Iterator:
        """``fn(x)`` for every item, yielded in the items' order; at most ``window`` items
        submitted and not yet yielded (default: every worker busy, results kept until their
        turn). On any exception (Ctrl-C, SIGTERM, a task's error) the pool is stopped.
        """
        if self.broken:
            raise RuntimeError("this worker pool was stopped; start a new one")
        items = list(items)
        n = len(items)
        idle = deque(range(len(self._procs)))
        busy: dict[Any, tuple[int, int]] = {}  # connection -> (worker, item index)
        done: dict[int, object] = {}
        submitted = yielded = 0
        try:
            while yielded < n:
                while idle and submitted < n and (window is None or submitted - yielded < window):
                    w = idle.popleft()
                    self._conns[w].send((fn, items[submitted]))
                    busy[self._conns[w]] = (w, submitted)
                    submitted += 1
                if yielded in done:
                    yield done.pop(yielded)
                    yielded += 1
                    if progress is not None:
                        progress(yielded, n)
                    continue
                sentinels = {self._procs[w].sentinel: w for w, _ in busy.values()}
                for ready in wait([*busy, *sentinels]):
                    if isinstance(ready, int):  # a worker's process ended
                        w = sentinels[ready]
                        if self._conns[w] in busy and not self._conns[w].poll():
                            code = self._procs[w].exitcode
                            raise RuntimeError(
                                f"worker process {self._procs[w].pid} ended (exit code {code}) "
                                "during a task; see its message above"
                            )
                        continue
                    w, k = busy.pop(ready)
                    ok, value = self._conns[w].recv()
                    if not ok:
                        assert isinstance(value, BaseException)
                        raise value
                    done[k] = value
                    idle.append(w)
        except BaseException:
            self.abort()
            raise

    def close(self) -> None:
        """Stop the workers after their current task (``None`` to each), then join them."""
        if self.broken:
            return
        for conn in self._conns:
            try:
                conn.send(None)
            except OSError:
                pass
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
                p.join()
        self._close_pipes()

    def abort(self) -> None:
        """Stop every worker now (SIGKILL: nothing they share can be left locked)."""
        self.broken = True
        for p in self._procs:
            if p.exitcode is None:
                p.kill()
        for p in self._procs:
            p.join()
        self._close_pipes()

    def _close_pipes(self) -> None:
        self.broken = True
        for conn in self._conns:
            conn.close()
        _restore_blas(self._blas)
        self._blas = []


def _serve_head(conn, state: dict, fn: Callable, items: Sequence, claim) -> None:
    """The loop of :class:`HeadStart`'s worker: claim the next item (``claim``: a lock, the
    next index and the limit, shared with the parent) and run it, until the limit is reached
    or an item raises; then send back each result, ``(True, fn(item))``, in order, and
    ``(False, exception)`` for the one that raised.

    The results are kept until then: the parent reads them only after its own work, and a
    worker sending each as it is made would wait at its second (an engine task's result is
    some 200 kB, a socket's buffer about as much).
    """
    _start_worker(state)
    lock, following, limit = claim
    replies = []
    while True:
        with lock:
            k = following.value
            if k >= limit.value:
                break
            following.value = k + 1
        try:
            replies.append((True, fn(items[k])))
        except Exception as e:  # noqa: BLE001 - sent to the parent, raised there
            e.add_note("in a worker process:\n" + "".join(traceback.format_exception(e)))
            replies.append((False, e))
            break
    try:
        for reply in replies:
            conn.send(reply)
    except (BrokenPipeError, EOFError, OSError):  # the parent is gone
        pass
    conn.close()


class HeadStart:
    """One worker, forked now, that runs ``fn`` over ``items`` in order while this process
    does something else, until :meth:`stop`.

    Made for a fixed cost that the pool's workers must inherit (the engine's compiled kernel,
    loaded in 0.4-0.5 s): this process pays it while the worker uses the idle core, and the
    pool is forked after it. Each item is claimed from a counter the worker shares with this
    process, so :meth:`stop` knows at once which items are the worker's: those it has claimed,
    the one it is on included. Items and results are those of :meth:`WorkerPool.imap`.

    Parameters
    ----------
    fn : callable
        A module-level function of one item.
    items : sequence
        The items the worker may take, from the first; inherited, not pickled, on Linux.
    """

    def __init__(self, fn: Callable, items: Sequence):
        ctx: Any = multiprocessing.get_context(start_method())
        self._lock = ctx.Lock()
        self._next = ctx.RawValue("q", 0)  # the next item to claim
        self._limit = ctx.RawValue("q", len(items))  # no claim from here on
        claim = (self._lock, self._next, self._limit)
        self._pool = WorkerPool(1, _serve_head, (fn, list(items), claim))
        self._stopped: int | None = None

    def stop(self) -> int:
        """No further claims: the number of items the worker has claimed (it finishes the
        one it is on, whose result :meth:`results` still gives).
        """
        with self._lock:
            self._limit.value = self._next.value
            self._stopped = int(self._next.value)
        return self._stopped

    def results(self) -> Iterator:
        """``fn(item)`` of each claimed item, in order (after :meth:`stop`); a task's error is
        raised here, and a worker that ended without its results is an error naming it.
        """
        assert self._stopped is not None, "stop() first"
        conn, proc = self._pool._conns[0], self._pool._procs[0]
        for _ in range(self._stopped):
            if not conn.poll():
                wait([conn, proc.sentinel])
                if not conn.poll():
                    raise RuntimeError(
                        f"worker process {proc.pid} ended (exit code {proc.exitcode}) during "
                        "a task; see its message above"
                    )
            ok, value = conn.recv()
            if not ok:
                raise value
            yield value

    def hand_over_blas(self, pool: WorkerPool) -> None:
        """Give ``pool`` (started while this worker lives) the BLAS threads this process had
        before: ``pool`` restores them when it stops, not this worker's end.
        """
        pool._blas, self._pool._blas = self._pool._blas + pool._blas, []

    def close(self) -> None:
        """Wait for the worker's end (after :meth:`results`); stop it at once otherwise."""
        proc = self._pool._procs[0]
        if self._stopped is not None:
            proc.join(5)
        if proc.exitcode is None:
            self._pool.abort()
            return
        self._pool._close_pipes()

    def abort(self) -> None:
        """Stop the worker now."""
        self._pool.abort()


def pmap(
    fn: Callable,
    items: Sequence,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
) -> list:
    """``[fn(x) for x in items]``, in order, on up to ``workers`` processes.

    ``fn`` must be a module-level function; items and results are pickled. On Ctrl-C, SIGTERM
    or any error the workers are stopped at once; they ignore SIGINT themselves, so only this
    process reports it.

    Parameters
    ----------
    fn : callable
        A module-level function of one item.
    items : sequence
        The items.
    workers : int
        The most worker processes to use.
    progress : callable, optional
        ``progress(done, total)``, called as results arrive.

    Returns
    -------
    list
        The results in the items' order.
    """
    return list(pimap(fn, items, workers, progress))


def new_pool(workers: int) -> WorkerPool:
    """A started pool of worker processes (this platform's start
    method).

    Parameters
    ----------
    workers : int
        Processes.

    Returns
    -------
    WorkerPool
    """
    return WorkerPool(workers)


def pimap(
    fn: Callable,
    items: Sequence,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
    window: int | None = None,
    pool: WorkerPool | None = None,
) -> Iterator:
    """:func:`pmap` as an iterator, with at most ``window`` items
    submitted and not yet yielded: results that are large (per-sample frames) are then consumed
    before more are made, so memory stays bounded when this process is slower than the workers.

    Parameters
    ----------
    fn : callable
        A module-level function of one item.
    items : sequence
        The items.
    workers : int
        The most worker processes.
    progress : callable, optional
        ``progress(done, total)``.
    window : int, optional
        The most items in flight (default: one task per worker at a time, no other bound).
    pool : WorkerPool, optional
        An open pool to use (kept open after).

    Yields
    ------
    object
        ``fn(item)``, in the items' order.
    """
    items = list(items)
    n = min(workers, len(items))
    if n <= 1:
        for k, x in enumerate(items):
            yield fn(x)
            if progress is not None:
                progress(k + 1, len(items))
        return
    own = pool is None
    if pool is None:
        pool = WorkerPool(n)
    try:
        yield from pool.imap(fn, items, progress, window)
    finally:
        if own:
            pool.close()


def start_method() -> str:
    """Fork on Linux; forkserver where it exists, else spawn (safe on every platform)."""
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


_INTERRUPTS = {signal.SIGINT, signal.SIGTERM}


@contextlib.contextmanager
def _interrupts_blocked():
    """SIGINT and SIGTERM held back for the block (where the platform can), then delivered."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _INTERRUPTS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _unblock_interrupts() -> None:
    """A worker takes the interrupts again once its handlers are set."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _INTERRUPTS)


def _one_blas_thread() -> None:
    """A worker keeps to one BLAS thread, for its lifetime: the pool has a worker per core, and
    OpenBLAS's own threads on top of them contend for the same cores (with the frozen heap,
    a 100-unit fleet on two workers went from 8.6-9.4 to 10.2-10.8 units/s, docs/performance.md).
    A forked worker has inherited one thread from the pool's parent (:class:`WorkerPool`), so
    nothing is set (:func:`_limit_blas`). Libraries loaded later in the worker are held to one
    thread by their environment variables, set here before they load.
    """
    global _HELD
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"
    _limit_blas()
    _HELD = True


#: This process is a pool worker held to one BLAS thread for its life (:func:`_one_blas_thread`):
#: :func:`one_blas_thread` has nothing to do there (it found the libraries each task, ~4 ms).
_HELD = False


def _limit_blas(limit: int = 1) -> list[tuple[Any, int]]:
    """Hold each threaded library above ``limit`` threads to ``limit``, leaving the others
    alone; returns those changed, each with its thread count before (for
    :func:`_restore_blas`).

    Only the libraries above the limit are set because OpenBLAS, after a fork, restarts its
    thread pool on the next ``openblas_set_num_threads`` call, even one that sets the count
    it already has; the new threads then spin for about 0.1 s. In a freshly forked pool
    worker that was every task's ``threadpool_limits(1)``: two spinning threads per worker
    beside the two workers on two cores made each worker's first block 0.12 s instead of
    0.035 s (``scripts/first_blocks.py``, docs/performance.md).
    """
    changed = []
    # the libraries loaded now (threadpoolctl, 3-9 ms): one loaded since the last call counts
    for lib in ThreadpoolController().lib_controllers:
        n = lib.num_threads
        if n is not None and n > limit:
            lib.set_num_threads(limit)
            changed.append((lib, n))
    return changed


def _restore_blas(changed: list[tuple[Any, int]]) -> None:
    """Give the libraries :func:`_limit_blas` changed their thread counts back."""
    for lib, n in changed:
        lib.set_num_threads(n)


@contextlib.contextmanager
def one_blas_thread(limit: int = 1) -> Iterator[None]:
    """BLAS held to ``limit`` threads for the block, then as it was; a library already at or
    below it is not touched (:func:`_limit_blas`: in a forked worker, setting OpenBLAS at
    all restarts its threads).

    Parameters
    ----------
    limit : int
        Threads each BLAS or OpenMP library may use.
    """
    if _HELD:  # a pool worker: one thread already, whatever it loads (_one_blas_thread)
        yield
        return
    changed = _limit_blas(limit)
    try:
        yield
    finally:
        _restore_blas(changed)


def _ignore_interrupts() -> None:
    """Workers leave Ctrl-C to the parent, which stops them (no traceback from each), and
    end at once on SIGTERM (the default action: nothing they share with the parent or each
    other can be left locked; a forked worker would otherwise inherit the ``mcal`` command
    line's handler).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


__all__ = [
    "HeadStart",
    "WorkerError",
    "WorkerPool",
    "available_cpus",
    "new_pool",
    "one_blas_thread",
    "pimap",
    "pmap",
    "resolve_workers",
    "start_method",
]
