"""Names, order and the two forms of the accelerometer triad's coefficients.

Model (DESIGN §2.1, paper eq. 5-6), for accelerometer i with specific force f in body axes [g]::

    U_i = k0_i + k1_i f_i + E_ij f_j + E_ik f_k

or ``u = k0 + K f`` with ``K = diag(k1) + E`` (row = accelerometer, column = axis of f).

Two forms of the same twelve numbers are used throughout:

``output``
    k0 in output units, k1 and E in output units per g.
``normalised``
    K0 = k0 / k1 in g, k1 in output units per g, e_ij = E_ij / k1_i in rad.

A coefficient vector is an array whose *first* axis has length 12, in the order of
:data:`COEFFICIENTS`; any trailing axes (samples) broadcast.
"""

from __future__ import annotations

import numpy as np

AXES = ("x", "y", "z")
COEFFICIENTS: tuple[str, ...] = (
    "k0_x",
    "k0_y",
    "k0_z",
    "k1_x",
    "k1_y",
    "k1_z",
    "E_xy",
    "E_xz",
    "E_yx",
    "E_yz",
    "E_zx",
    "E_zy",
)
GROUPS: dict[str, tuple[str, ...]] = {
    "k0": COEFFICIENTS[0:3],
    "k1": COEFFICIENTS[3:6],
    "E": COEFFICIENTS[6:12],
}
INDEX = {name: i for i, name in enumerate(COEFFICIENTS)}
FORMS = ("output", "normalised")

#: (row, column) of K for each misalignment name, e.g. E_xz -> (0, 2).
E_POSITIONS: dict[str, tuple[int, int]] = {
    f"E_{AXES[i]}{AXES[j]}": (i, j) for i in range(3) for j in range(3) if i != j
}
RAD_TO_ARCSEC = 180.0 / np.pi * 3600.0
#: The standard acceleration of gravity [m/s²] (CGPM 1901), the default stated g.
STANDARD_GRAVITY = 9.80665

UNITS = {
    "output": {"k0": "output units", "k1": "output/g", "E": "output/g"},
    "normalised": {"k0": "g", "k1": "output/g", "E": "rad"},
}


def units_of(form: str, output_unit: str = "output") -> dict[str, str]:
    """The units of each coefficient group in a form, with the output named.

    Parameters
    ----------
    form : {'output', 'normalised'}
        The coefficients' form (:data:`FORMS`).
    output_unit : str
        The output's unit (``unit.output_unit``, e.g. ``'pulse/s'``); the default
        ``'output'`` leaves :data:`UNITS` as it is.

    Returns
    -------
    dict of str to str
        ``{'k0': ..., 'k1': ..., 'E': ...}``; k1 (and E in the output form) in output_unit/g,
        where g is the stated gravity of the calibration.
    """
    if output_unit == "output":
        return dict(UNITS[form])
    per_g = f"{output_unit}/g"
    if form == "output":
        return {"k0": output_unit, "k1": per_g, "E": per_g}
    return {"k0": "g", "k1": per_g, "E": "rad"}


def group_of(name: str) -> str:
    """The group a coefficient belongs to.

    Parameters
    ----------
    name : str
        A name of :data:`COEFFICIENTS` (``'k0_x'``, ``'E_yz'``, …).

    Returns
    -------
    str
        ``'k0'``, ``'k1'`` or ``'E'``: the name's part before its underscore.
    """
    return name.split("_")[0]


def to_matrices(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split output-form coefficients into bias and response matrix.

    Parameters
    ----------
    c : ndarray[12, ...]
        Coefficients in :data:`COEFFICIENTS` order, output form.

    Returns
    -------
    k0 : ndarray[3, ...]
        Bias [output units].
    K : ndarray[3, 3, ...]
        ``diag(k1) + E`` [output/g]; ``K[i, j]`` is accelerometer i's response to f_j.
    """
    c = np.asarray(c, dtype=float)
    K = np.empty((3, 3) + c.shape[1:])
    for i in range(3):
        K[i, i] = c[3 + i]
    for name, (i, j) in E_POSITIONS.items():
        K[i, j] = c[INDEX[name]]
    return c[0:3], K


def from_matrices(k0: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The coefficient vector of a bias vector and a response matrix, the
    inverse of :func:`to_matrices`.

    Parameters
    ----------
    k0 : ndarray[3, ...]
        Bias [output units].
    K : ndarray[3, 3, ...]
        ``diag(k1) + E`` [output/g]; ``K[i, j]`` is accelerometer i's response to f_j.

    Returns
    -------
    ndarray[12, ...]
        Output-form coefficients in :data:`COEFFICIENTS` order; trailing axes broadcast.
    """
    k0 = np.asarray(k0, dtype=float)
    K = np.asarray(K, dtype=float)
    shape = np.broadcast_shapes(k0.shape[1:], K.shape[2:])
    c = np.empty((12,) + shape)
    c[0:3] = k0
    for i in range(3):
        c[3 + i] = K[i, i]
    for name, (i, j) in E_POSITIONS.items():
        c[INDEX[name]] = K[i, j]
    return c


def _k1_per_entry(c: np.ndarray) -> np.ndarray:
    """k1 of the accelerometer each coefficient belongs to, shape like ``c``."""
    k1 = c[3:6]
    rows = [0, 1, 2, 0, 1, 2] + [E_POSITIONS[n][0] for n in COEFFICIENTS[6:]]
    return k1[rows]


def to_normalised(c: np.ndarray) -> np.ndarray:
    """Output form to normalised form (module docstring): K0 = k0/k1,
    e_ij = E_ij/k1_i; k1 unchanged.

    Parameters
    ----------
    c : ndarray[12, ...]
        Output-form coefficients: k0 [output units], k1 and E [output/g].

    Returns
    -------
    ndarray[12, ...]
        Normalised coefficients: K0 [g], k1 [output/g], e [rad].
    """
    c = np.asarray(c, dtype=float)
    out = c / _k1_per_entry(c)
    out[3:6] = c[3:6]
    return out


def to_output(c: np.ndarray) -> np.ndarray:
    """Normalised form to output form (module docstring): k0 = K0 k1,
    E_ij = e_ij k1_i; k1 unchanged.

    Parameters
    ----------
    c : ndarray[12, ...]
        Normalised coefficients: K0 [g], k1 [output/g], e [rad].

    Returns
    -------
    ndarray[12, ...]
        Output-form coefficients: k0 [output units], k1 and E [output/g].
    """
    c = np.asarray(c, dtype=float)
    out = c * _k1_per_entry(c)
    out[3:6] = c[3:6]
    return out


def convert(c: np.ndarray, source: str, target: str) -> np.ndarray:
    """Convert a coefficient vector between the two forms.

    Parameters
    ----------
    c : ndarray[12, ...]
        Coefficients in the form ``source``.
    source, target : {'output', 'normalised'}
        The forms (:data:`FORMS`, validated by the config); equal forms return ``c`` as a
        float array.

    Returns
    -------
    ndarray[12, ...]
        The coefficients in the form ``target``.
    """
    if source == target:
        return np.asarray(c, dtype=float)
    return to_normalised(c) if target == "normalised" else to_output(c)
