"""Runtime options, set once at the API's entry: ``mcal.options(kernel=..., ...)``
(this module; ``mcal.options`` is its :class:`options`).

As ``xarray.set_options``: a call sets the options for the rest of the process, and the same
call used as a context manager sets them for its block only::

    import mcal
    mcal.options(workers=2)                 # from here on
    with mcal.options(kernel="numpy"):      # in this block only
        mcal.run("configs/demo.yaml")

``kernel`` : {'auto', 'numpy', 'numba'} or None
    The engine's post-estimate kernel and attribution's pattern sums where the config's
    ``compute.kernel`` is ``auto`` (an explicit config choice wins). None: the config's.
    The numbers are the same to the bit either way.
``malloc_tuning`` : bool or None
    Whether mcal sets glibc's allocator thresholds (:mod:`mcal.engine.allocator`) in this
    process. None (default): only in processes mcal owns — the ``mcal`` command line, its
    pool workers and Dask workers running its tasks (:func:`owning`, :func:`adopt`) — never
    in an API user's interpreter.
    True: here too; False: nowhere (the workers inherit it).
``workers`` : int or None
    Processes of the local pool (or of the LocalCluster) in place of ``compute.workers``.

The environment is read only at the command line's entry (:func:`from_environment`):
``MCAL_KERNEL``, ``MCAL_MALLOC_TUNING`` (0 or 1) and ``MCAL_WORKERS``. Nothing else in mcal
reads an environment variable of its own.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from typing import Any

from .errors import ConfigError

KERNELS = ("auto", "numpy", "numba")
_DEFAULTS: dict[str, Any] = {"kernel": None, "malloc_tuning": None, "workers": None}
_state: dict[str, Any] = dict(_DEFAULTS)
_owned = False
#: The environment variables the command line reads, and the option each sets.
ENVIRONMENT = {
    "MCAL_KERNEL": "kernel",
    "MCAL_MALLOC_TUNING": "malloc_tuning",
    "MCAL_WORKERS": "workers",
}


def _checked(name: str, value: Any, where: str) -> Any:
    if name not in _DEFAULTS:
        raise ConfigError(f"{where}: no option {name!r}; allowed: {', '.join(_DEFAULTS)}")
    if value is None:
        return None
    if name == "kernel" and value not in KERNELS:
        raise ConfigError(f"{where} = {value!r}: allowed: 'auto', 'numpy' or 'numba'")
    if name == "malloc_tuning" and not isinstance(value, bool):
        raise ConfigError(f"{where} = {value!r}: allowed: True, False or None")
    if name == "workers" and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise ConfigError(f"{where} = {value!r}: allowed: a whole number >= 1 or None")
    return value


class options:  # noqa: N801 - used like a function, as xarray.set_options
    """Set runtime options (module docstring); as a context manager, for its block only.

    Parameters
    ----------
    kernel : {'auto', 'numpy', 'numba'} or None, optional
    malloc_tuning : bool or None, optional
    workers : int or None, optional
    """

    def __init__(self, **values: Any):
        checked = {k: _checked(k, v, f"mcal.options({k})") for k, v in values.items()}
        self._old = {k: _state[k] for k in checked}
        _state.update(checked)

    def __enter__(self) -> options:
        """The options set, until the block ends."""
        return self

    def __exit__(self, *exc) -> None:
        """Put back what the options were before this call."""
        _state.update(self._old)

    def __repr__(self) -> str:
        """The options now in force."""
        return "mcal.options(" + ", ".join(f"{k}={v!r}" for k, v in _state.items()) + ")"


def get(name: str) -> Any:
    """The value of a runtime option.

    Parameters
    ----------
    name : str
        ``'kernel'``, ``'malloc_tuning'`` or ``'workers'``.

    Returns
    -------
    object
        The value set by :class:`options`, or None (the config's, or the default rule).
    """
    return _state[name]


def snapshot() -> dict:
    """The options and whether this process is mcal's, for a worker process to take on."""
    return {"options": dict(_state), "owned": _owned}


def adopt(state: Mapping) -> None:
    """Take on a :func:`snapshot` (a worker, at its start), and own
    the process: a worker is a process mcal started.

    Parameters
    ----------
    state : mapping
        :func:`snapshot` of the parent.
    """
    global _owned
    _state.update(state["options"])
    _owned = True


@contextlib.contextmanager
def owning() -> Iterator[None]:
    """Own this process for the block (the command line's entry: ``main()`` called
    from a test or a script gives the process back as it was).
    """
    global _owned
    before = _owned
    _owned = True
    try:
        yield
    finally:
        _owned = before


def owned() -> bool:
    """Whether this process is mcal's own."""
    return _owned


def tune_allocator() -> bool:
    """Whether mcal may set the allocator's thresholds in this process (``malloc_tuning``)."""
    value = _state["malloc_tuning"]
    return _owned if value is None else bool(value)


def from_environment(environ: Mapping[str, str]) -> options:
    """The options the environment sets (the command
    line's entry; see ENVIRONMENT).

    Parameters
    ----------
    environ : mapping of str to str
        ``os.environ`` or a stand-in.

    Returns
    -------
    options
        The options of ``MCAL_KERNEL``, ``MCAL_MALLOC_TUNING`` and ``MCAL_WORKERS``.

    Raises
    ------
    ConfigError
        A bad value, one line naming the variable.
    """
    values: dict[str, Any] = {}
    for var, name in ENVIRONMENT.items():
        text = environ.get(var, "").strip()
        if not text:
            continue
        if name == "malloc_tuning":
            if text not in ("0", "1"):
                raise ConfigError(f"{var} = {text!r}: allowed: 0 or 1")
            values[name] = text == "1"
        elif name == "workers":
            if not text.isdigit() or int(text) < 1:
                raise ConfigError(f"{var} = {text!r}: allowed: a whole number >= 1")
            values[name] = int(text)
        else:
            values[name] = _checked(name, text, var)
    return options(**values)


__all__ = [
    "ENVIRONMENT",
    "KERNELS",
    "adopt",
    "from_environment",
    "get",
    "options",
    "owning",
    "owned",
    "snapshot",
    "tune_allocator",
]
