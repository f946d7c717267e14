"""Where independent pieces of work run: this machine's processes or a Dask cluster.

``executor(compute)`` gives an object with ``imap(fn, items, progress=None, window=None)``:
``fn`` applied to every item, results yielded **in the items' order** (so every merge is the
same as a serial run's), ``progress(done, total)`` called as results arrive.

``local``
    :func:`mcal.parallel.pimap`: a process pool of ``compute.workers``.
``dask``
    A ``dask.distributed`` client: of the scheduler at ``compute.address`` (or
    ``--scheduler``), or of a ``LocalCluster`` of ``workers`` processes (one thread each)
    that mcal starts and closes. Tasks are submitted with ``pure=False`` and gathered with
    ``as_completed``; results are re-ordered by index. A scheduler that cannot be reached is
    one line within :data:`CONNECT_TIMEOUT` seconds, before any work. On Ctrl-C or an error
    the futures are cancelled. A worker lost mid-run is retried by Dask; every task's random
    stream comes from its own spawn key, never from the worker, so the numbers do not change.

Every task carries its inputs (the engine model, a few hundred kilobytes at most); the tasks
are sized to whole groups of engine blocks or units (tenths of a second or more) against
Dask's ~1 ms per task.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

from . import runtime
from .errors import McalError, require_extra
from .parallel import HeadStart, new_pool, pimap, resolve_workers, start_method

if TYPE_CHECKING:
    from .parallel import WorkerPool

#: The only address mcal's own LocalCluster listens on.
LOOPBACK = "127.0.0.1"
#: Seconds to wait for a scheduler before giving up (one line, no work done).
CONNECT_TIMEOUT = 10.0
BACKENDS = ("local", "dask")

#: Dask settings of the LocalCluster mcal starts (its workers get them from the nanny); the same
#: keys belong in a cluster's own ``distributed.yaml`` (docs/scale.md). Measured by
#: ``python scripts/dask_settings.py fleet`` (40-unit fleet, 2 workers, this 2-core machine):
#:
#: - the worker's statistical profiler (every 10 ms), its 20 ms event-loop tick and the 0.1 s /
#:   0.5 s monitors took 1.1-1.2 s of each worker's main thread during the fleet, every bit of
#:   it taken from the compute thread through the GIL; with these settings 0.2 s (fleet 21.9 /
#:   22.9 s against 19.4 / 20.3 s). They feed only the dashboard and the event-loop warnings,
#:   which mcal's own cluster does not show.
#: - the nanny's ``MALLOC_TRIM_THRESHOLD_=65536`` fixed glibc's trim threshold for the whole
#:   worker; since mcal sets its own thresholds in every task (engine.allocator) it no longer
#:   slows a fleet (17.2 / 18.0 s with it, in the same alternation), and it is left unset so
#:   that a worker's allocator is what mcal sets, not the nanny. (A nanny also copies the
#:   variable into its parent's environment, where later clusters inherit it.)
WORKER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


class LocalExecutor:
    """Worker processes on this machine.

    Parameters
    ----------
    workers : int
        Processes.
    keep : bool
        Keep one pool for the executor's life (closed by :meth:`close`), shared by a run's
        many engine calls.
    """

    backend = "local"

    def __init__(self, workers: int, keep: bool = False):
        self.workers = workers
        self.keep = keep  # one pool for the executor's life (closed by close())
        self._pool: WorkerPool | None = None

    def imap(
        self,
        fn: Callable,
        items: Sequence,
        progress: Callable[[int, int], None] | None = None,
        window: int | None = None,
    ) -> Iterator:
        """``fn`` over ``items`` in order (see the module docstring)."""
        if self.keep and self.workers > 1 and self._pool is None:
            self._pool = new_pool(self.workers)
        return pimap(fn, items, self.workers, progress, window, pool=self._pool)

    def can_head_start(self) -> bool:
        """Whether :meth:`imap_head_start` can overlap a fixed cost with the work here: more
        than one worker, no pool started yet, and workers that inherit this process (fork).
        """
        return self.workers > 1 and self._pool is None and start_method() == "fork"

    def imap_head_start(
        self,
        fn: Callable,
        head: Sequence,
        work: Callable[[], Any],
        rest: Callable[[int, Any], Sequence],
        progress: Callable[[int], None] | None = None,
    ) -> Iterator:
        """``fn`` over a run's items in order, with one worker starting on them while
        ``work()`` runs in this process (:class:`mcal.parallel.HeadStart`).

        The pool is forked after ``work`` (its workers inherit what it loaded) and takes the
        items ``rest(j, work())``: those after the first ``j`` of ``head``, which the first
        worker claimed before ``work`` ended. Results are yielded in order: the ``j`` of
        ``head``, then those of ``rest``. With ``keep`` the pool stays for later calls.

        Parameters
        ----------
        fn : callable
            A module-level function of one item.
        head : sequence
            The run's first items in the form the first worker runs them (without what
            ``work`` provides).
        work : callable
            This process's work meanwhile; its value goes to ``rest``.
        rest : callable(j, value) -> sequence
            The items after the first ``j`` of ``head``, for the pool.
        progress : callable(k), optional
            Called with the number of results yielded so far.
        """
        first = HeadStart(fn, head)
        pool: WorkerPool | None = None
        try:
            value = work()
            j = first.stop()
            pool = new_pool(self.workers)  # forked now: the workers inherit what work() loaded
            first.hand_over_blas(pool)
            if self.keep:
                self._pool = pool
            later = pool.imap(fn, rest(j, value))
            # the pool is given its first tasks (and one is done) before the first worker's
            # results are read: they wait in its pipe meanwhile
            ahead = list(itertools.islice(later, 1))
            done = list(first.results())  # a quarter of the run at most
            first.close()
            for k, value in enumerate(itertools.chain(done, ahead, later), 1):
                yield value
                if progress is not None:
                    progress(k)
        except BaseException:
            first.abort()
            if pool is not None:
                pool.abort()
                self._pool = None
            raise
        finally:
            if pool is not None and not self.keep:
                pool.close()

    def close(self) -> None:
        """Stop the kept pool, if any (its workers are idle between the run's calls)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def abort(self) -> None:
        """Stop the kept pool's workers now, busy or not (:meth:`WorkerPool.abort`)."""
        if self._pool is not None:
            self._pool.abort()
            self._pool = None


class _Owned:
    """``fn`` run on a Dask worker as in a process mcal owns, with the caller's options
    (:mod:`mcal.runtime`): the worker runs mcal's tasks, so its allocator may be tuned.
    """

    def __init__(self, fn: Callable, state: dict):
        self.fn, self.state = fn, state
        self.__name__ = getattr(fn, "__name__", "task")  # the tasks' key names

    def __call__(self, item):
        """``fn(item)`` after taking on the options."""
        runtime.adopt(self.state)
        return self.fn(item)


class DaskExecutor:
    """A dask.distributed client (module docstring).

    Parameters
    ----------
    client : distributed.Client
        The client.
    workers : int
        The cluster's workers.
    """

    backend = "dask"

    def __init__(self, client, workers: int):
        self.client = client
        self.workers = workers

    def imap(
        self,
        fn: Callable,
        items: Sequence,
        progress: Callable[[int, int], None] | None = None,
        window: int | None = None,
    ) -> Iterator:
        """``fn`` over ``items``, results in order as they complete (module docstring)."""
        from distributed import as_completed

        items = list(items)
        if not items:
            return
        futures = self.client.map(_Owned(fn, runtime.snapshot()), items, pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        ready: dict[int, object] = {}
        nxt = 0
        done = 0
        try:
            for fut in as_completed(futures):
                ready[index[fut.key]] = fut.result()
                done += 1
                if progress is not None:
                    progress(done, len(items))
                while nxt in ready:
                    yield ready.pop(nxt)
                    nxt += 1
        except BaseException:
            self.client.cancel(futures)
            raise


@contextlib.contextmanager
def _remote(address: str):
    """A running Dask scheduler's executor (closed after): one line when none answers."""
    from distributed import Client

    try:
        remote = Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as e:
        raise McalError(
            f"compute.address / --scheduler {address}: no Dask scheduler answered within "
            f"{CONNECT_TIMEOUT:g} s ({type(e).__name__}); start one with 'dask scheduler' "
            "and its workers with 'dask worker ADDRESS'"
        ) from None
    try:
        n = max(1, len(remote.scheduler_info().get("workers", {})))
        yield DaskExecutor(remote, n)
    finally:
        remote.close()


def _close_cluster(client, cluster, interrupted: bool) -> None:
    """Close a LocalCluster and its client: at once after an interrupt (the workers killed,
    a short close that may not finish), else in the normal way.
    """
    if interrupted:
        # The workers killed, then a short close that may not finish: the interrupt
        # goes on unchanged (the command line then ends its process at once).
        _kill_cluster_processes()
        # What the half-closed cluster logs as the process ends (cancelled nanny tasks)
        # is noise after an interrupt the command has already reported.
        logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)
        with contextlib.suppress(Exception):
            if client is not None:
                client.close(timeout=0.5)
            if cluster is not None:
                cluster.close(timeout=1)
        if cluster is not None:  # not closed again at exit (Dask would wait 10 s)
            cluster.shutdown_on_close = False
    else:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


@contextlib.contextmanager
def executor(
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    local_directory: str | None = None,
    dashboard: bool = False,
):
    """The executor of a ``compute`` section (a context: a LocalCluster is closed after).

    Parameters
    ----------
    backend : {'local', 'dask'}
    workers : int
        Processes (local) or LocalCluster workers (dask without an address).
    address : str, optional
        A running Dask scheduler's address.
    local_directory : str, optional
        The LocalCluster workers' scratch folder (``mcal run``: its output folder's staging
        area, removed on every exit); Dask's default (the system's temporary folder) if None.
    dashboard : bool
        Serve the LocalCluster's dashboard, on 127.0.0.1:8787 (or the next free port). Every
        socket of mcal's LocalCluster — scheduler, workers, nannies, their HTTP servers —
        listens on 127.0.0.1 only.
    """
    if backend == "local" and address is None:
        ex = LocalExecutor(workers, keep=True)  # a run's engine calls share one pool
        try:
            yield ex
        except BaseException:
            # Ctrl-C, SIGTERM or an error, perhaps between two results of a task list whose
            # tasks are still running: stop the workers now (close() waits for their tasks,
            # up to 5 s a worker)
            ex.abort()
            raise
        ex.close()
        return
    require_extra("dask", "compute.backend: dask")
    from distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if address:
        with _remote(address) as ex:
            yield ex
        return
    import dask

    settings = dict(WORKER_CONFIG)
    if local_directory is not None:  # every scratch folder of the cluster in the staging area
        settings["temporary-directory"] = local_directory
    cluster: Any = None
    client: Any = None
    interrupted = False
    try:
        with dask.config.set(settings), _workers_leave_sigint_to_us():
            # Loopback only: ":0" would serve the scheduler's HTTP routes on 0.0.0.0. With the
            # dashboard off the HTTP server still runs (health routes), on a free loopback
            # port.
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host=LOOPBACK,
                dashboard_address=f"{LOOPBACK}:{8787 if dashboard else 0}",
                scheduler_kwargs={"dashboard": dashboard},
                worker_dashboard_address=None,
                local_directory=local_directory,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
        if dashboard:
            logging.getLogger("mcal").warning("Dask dashboard: %s", client.dashboard_link)
        yield DaskExecutor(client, workers)
    except BaseException as e:
        interrupted = not isinstance(e, Exception)  # Ctrl-C, SIGTERM: stop now
        raise
    finally:
        _close_cluster(client, cluster, interrupted)


@contextlib.contextmanager
def _workers_leave_sigint_to_us():
    """SIGINT ignored while the LocalCluster starts its worker processes: they inherit it
    (an ignored signal stays ignored across exec, and Python then installs no handler), so a
    Ctrl-C at the terminal reaches only mcal, which stops the cluster — instead of every
    worker printing its own KeyboardInterrupt traceback. (A blocked mask would be held
    instead of lost, but spawned processes do not inherit it.) The cost: a Ctrl-C during the
    cluster's start, 1-3 s, is not seen; SIGTERM is.
    """
    # The workers are killed on an interrupt; the resource tracker that multiprocessing
    # starts beside them then cleans up their semaphores and warns about each as the process
    # ends. Its warnings say nothing about the run: its -W option is passed on from ours.
    quiet_tracker = "ignore::UserWarning:multiprocessing.resource_tracker"
    sys.warnoptions.append(quiet_tracker)
    try:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, old)
    finally:
        sys.warnoptions.remove(quiet_tracker)


def _kill_cluster_processes() -> None:
    """The LocalCluster's worker processes killed at once (their nannies live in this
    process; what the workers hold is lost anyway on an interrupt).
    """
    import multiprocessing

    for p in multiprocessing.active_children():
        if p.name.startswith("Dask"):
            p.kill()


def from_spec(compute, scheduler: str | None = None, local_directory=None):
    """The executor context of a config's ``compute`` section.

    Parameters
    ----------
    compute : ComputeSpec
        The section (backend, workers, scheduler).
    scheduler : str, optional
        A Dask scheduler's address (``--scheduler``; implies the dask backend).
    local_directory : str or Path, optional
        Where a Dask LocalCluster keeps its scratch folders (:func:`executor`).

    Returns
    -------
    context manager
        Yields a :class:`LocalExecutor` or :class:`DaskExecutor`, closed after.
    """
    backend = "dask" if scheduler else compute.backend
    return executor(
        backend,
        resolve_workers(compute.workers),
        scheduler or compute.address,
        None if local_directory is None else str(local_directory),
        compute.dashboard,
    )


__all__ = [
    "BACKENDS",
    "CONNECT_TIMEOUT",
    "WORKER_CONFIG",
    "DaskExecutor",
    "LocalExecutor",
    "executor",
    "from_spec",
]
