"""The engine's post-estimate work, in numpy or as one compiled pass (numba, optional).

After a block's estimates are formed, the engine computes the errors ``est − true``, their
moments, extremes and quantile histogram (:class:`~.stats.StreamingStats`) and the
conformity counts — a dozen numpy passes over [12, 16 384] arrays, half the fast path's own
work. With ``pip install 'mcal[fast]'`` the ``numba`` kernel does them in one compiled pass per
coefficient (:mod:`._numba_post`). **The numbers are the same to the bit** either way (every
operation in the same order; tested on both paths, fixed and drawn true values, simple and
guarded rules, values on the limits); only the time differs.

Choosing (``compute.kernel`` in the config, or ``mcal.options(kernel=...)`` — for the command
line ``MCAL_KERNEL`` in the environment — when the config says ``auto``):

``numpy``
    Always numpy.
``numba``
    The compiled kernel for every block after the first chunk (the first chunk sets the
    histogram's bins and the preview in numpy); an error if numba is not installed.
``auto`` (default)
    ``numba`` when numba is installed and either the kernel is already loaded in this process
    or the run has at least :data:`MIN_BLOCKS` blocks a worker process (``mcal run``: the
    campaign's runs together, every sweep value); ``numpy`` otherwise. Loading costs a
    process 0.4-0.5 s (numba's initialisation and the kernel from numba's on-disk cache;
    compiling it, the first time or with the cache unwritable, 2.0-2.4 s), against about
    1.1 ms saved a block on the fast path and 0.9 ms on the full path, each worker saving it on
    its share of the blocks. Runs that keep the per-sample table use numpy (its flags are per
    sample). An installed numba whose kernel does not load (a numpy it does not support, say):
    ``auto`` warns once and runs numpy, an explicit ``numba`` is a one-line error.

``mcal run`` leaves ``auto``'s load to the engine (:data:`PENDING`): on two or more local
workers, one worker starts on the run's first blocks in numpy while this process loads the
kernel, on the core that would otherwise be idle, and the pool forked after the load inherits
it (:meth:`mcal.compute.LocalExecutor.imap_head_start`). On one worker the load comes after
the first chunk instead of before the run: the same cost.
"""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np

from .. import runtime
from ..errors import ConfigError, MissingExtra, require_extra

KERNELS = ("auto", "numpy", "numba")
#: Blocks of 16 384 samples a worker from which ``auto`` loads the kernel (7.3·10⁶ samples on
#: one process): loading costs 0.4-0.5 s, the kernel saves about 1 ms a block, and on W
#: workers each saves it on 1/W of the blocks. The break-even, measured as ``mcal run``'s
#: run_info.elapsed_s of the demo's fast path with each kernel pinned (median of 4-5
#: alternating pairs, docs/performance.md), is about 450 blocks a worker: numba/numpy 1.17 at
#: 305 blocks a worker and 1.14 at 396 (2 workers), 0.92 at 442, 1.03 at 457, 0.88 at 488
#: (2 workers), 0.995 at 457 (1 worker).
MIN_BLOCKS = 448
#: What :func:`resolve` returns, with ``defer``, when ``auto`` chooses numba and this process
#: has not loaded it: the engine loads it (:func:`settle`) where the load can overlap work.
#: A pool's first worker then starts on the run's first blocks in numpy while this process
#: loads the kernel, and the pool forked after it inherits the kernel
#: (:meth:`mcal.compute.LocalExecutor.imap_head_start`; the same numbers).
PENDING = "numba (to load)"
_post = None
_broken = False  # auto found numba installed but its kernel did not load (warned once)


def installed() -> bool:
    """Whether numba can be imported (checked without importing it)."""
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


def loaded() -> bool:
    """Whether this process has loaded the compiled kernel."""
    return _post is not None


def resolve(kernel: str | None, n_blocks: int, workers: int = 1, defer: bool = False) -> str:
    """The post-estimate kernel of a run (module
    docstring). 'numba' is loaded here, in the calling process, so that worker processes forked
    after it inherit it; with ``defer`` the load that ``auto`` chooses is left to the engine
    (:data:`PENDING`).

    Parameters
    ----------
    kernel : {'auto', 'numpy', 'numba'} or None
        ``compute.kernel`` (None: auto); ``mcal.options(kernel=...)`` replaces auto.
    n_blocks : int
        The run's blocks (all of a campaign's runs).
    workers : int
        Its worker processes.
    defer : bool
        ``auto``'s load of numba left to the engine: :data:`PENDING` instead of ``'numba'``
        while this process has not loaded it (``mcal run``). :data:`PENDING` given as
        ``kernel`` stays pending until it is loaded.

    Returns
    -------
    str
        ``'numpy'``, ``'numba'`` or (``defer``) :data:`PENDING`.

    Raises
    ------
    ConfigError
        An unknown kernel.
    MissingExtra
        ``numba`` asked for without it installed, or with a kernel that does not load.
    """
    if kernel == PENDING:
        return "numba" if loaded() else "numpy" if _broken else PENDING
    name = kernel or "auto"
    source = "compute.kernel"
    if name == "auto" and runtime.get("kernel"):
        name, source = runtime.get("kernel"), "mcal.options(kernel)"
    if name not in KERNELS:
        raise ConfigError(f"{source} = {name!r}: allowed: 'auto', 'numpy' or 'numba'")
    if name == "numba":
        require_extra("fast", f"{source}: numba")
        try:
            load()
        except Exception as exc:  # an installed numba that does not work here
            raise MissingExtra(
                f"{source}: numba is installed but its kernel does not load "
                f"({type(exc).__name__}: {exc}); use numpy, or reinstall 'mcal[fast]'"
            ) from exc
        return "numba"
    if name == "auto":
        enough = n_blocks >= MIN_BLOCKS * max(workers, 1)
        if _broken or not (installed() and (loaded() or enough)):
            return "numpy"
        if defer and not loaded():
            return PENDING
        return settle()
    return "numpy"


def settle() -> str:
    """Load the kernel that ``auto`` chose (:data:`PENDING`, or at once in :func:`resolve`):
    ``'numba'``, or ``'numpy'`` if it does not load here (warned once: the same numbers).
    """
    global _broken
    if _broken:
        return "numpy"
    try:
        load()
    except Exception as exc:  # the same numbers without it: say so once, go on in numpy
        warnings.warn(
            f"compute.kernel auto: numba's kernel does not load ({type(exc).__name__}: "
            f"{exc}); the engine runs in numpy (the same numbers)",
            stacklevel=3,
        )
        _broken = True
        return "numpy"
    return "numba"


def load():
    """The compiled kernel (imported, and compiled or read from numba's cache, once)."""
    global _post
    if _post is None:
        # optional heavy dependency: numba (mcal[fast]), loaded only when chosen
        from . import _numba_post

        n = 3  # one call compiles (or loads) it: every argument has one type
        _numba_post.post(
            np.zeros((2, n)), np.zeros((2, 1)), np.ones(2), np.ones(2), np.zeros(2),
            np.full(2, 4.0), np.zeros((6, 2)), True, np.zeros(8, np.int64), np.empty((2, n)),
            np.empty(2), np.empty(2), np.zeros((5, 3), np.int64), np.empty((6, n), np.uint8),
        )  # fmt: skip
        _post = _numba_post.post
    return _post


class BlockPass:
    """The compiled kernel for the blocks of one run, with
    its bins and limits taken once.

    Parameters
    ----------
    stats : StreamingStats
        The run's statistics, its bins set.
    model : SimulationModel
        The run's model (its limits).
    """

    def __init__(self, stats, model):
        self.post = load()
        self.stats = stats
        scale, shift, first, last, self.hist = stats.bins()
        self.bins = tuple(np.ascontiguousarray(a) for a in (scale, shift, first, last))
        self.limits = np.stack(
            [
                *model.limits_for("accept"),
                *model.limits_for("tolerance"),
                *model.limits_for("outer"),
            ]
        )
        self.guarded = model.accept_lower is not None

    def update(self, counts, true: np.ndarray, est: np.ndarray) -> None:
        """``stats.update(est − true, [n])`` and ``counts.update(model, true, est)`` of one
        block, in one compiled pass (the same numbers; no per-sample flags).
        """
        ncol, n = est.shape
        err = np.empty((ncol, n))
        mean, m2 = np.empty(ncol), np.empty(ncol)
        k = np.zeros((5, ncol + 1), np.int64)
        self.post(
            np.ascontiguousarray(est), np.ascontiguousarray(true), *self.bins, self.limits,
            self.guarded, self.hist, err, mean, m2, k, np.empty((6, n), np.uint8),
        )  # fmt: skip
        self.stats.add_moments(n, mean, m2, err.min(axis=1), err.max(axis=1))
        counts.add(n, *k)
