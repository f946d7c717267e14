"""Position codes: the orientation of the unit on a level table (DESIGN §2.2).

A position is written as three letters from ``U D N S E W``: the level directions that body
x, y and z point to. ``UNW`` = x up, y north, z west. A multipoint tumble's intermediate
angles are written ``T`` + the body axis tumbled about + the angle in degrees (``TX22.5``,
:func:`tumble_matrix`). The level frame is (E, N, U), so::

    C_p = [x_body | y_body | z_body]   (columns in level coordinates)

At rest the specific force is g·Up, so the ideal body specific force of position p is
``u_p = C_pᵀ e_U`` [g]. Only right-handed codes (det C_p = +1) exist physically: there are 24.
"""

from __future__ import annotations

import functools
import itertools
import re

import numpy as np

from ..errors import SchemeError

#: Unit vectors of the level frame (E, N, U).
DIRECTIONS: dict[str, tuple[int, int, int]] = {
    "E": (1, 0, 0),
    "W": (-1, 0, 0),
    "N": (0, 1, 0),
    "S": (0, -1, 0),
    "U": (0, 0, 1),
    "D": (0, 0, -1),
}
OPPOSITE = {"E": "W", "W": "E", "N": "S", "S": "N", "U": "D", "D": "U"}
E_UP = np.array([0.0, 0.0, 1.0])


def _matrix(code: str) -> np.ndarray:
    return np.array([DIRECTIONS[c] for c in code], dtype=float).T


def is_right_handed(code: str) -> bool:
    """Whether a code names a right-handed position.

    Parameters
    ----------
    code : str
        Three letters of U D N S E W: the level directions of body x, y and z (``'UNW'``).

    Returns
    -------
    bool
        True for a well-formed code whose axes form a right-handed frame (det C_p = +1);
        False for a left-handed or malformed one.
    """
    try:
        return bool(np.linalg.det(_checked_matrix(code)) > 0)
    except SchemeError:
        return False


def _checked_matrix(code: str) -> np.ndarray:
    if not isinstance(code, str) or len(code) != 3 or any(c not in DIRECTIONS for c in code):
        raise SchemeError(
            f"position code {code!r} is not three letters from U D N S E W "
            "(the level directions of body x, y, z, e.g. UNW) nor a tumble position "
            "(T, the axis, the angle in degrees: TX22.5)"
        )
    C = _matrix(code)
    if abs(np.linalg.det(C)) < 0.5:
        raise SchemeError(
            f"position code {code!r} points two body axes along the same level axis; "
            "x, y and z must point along three different axes (e.g. UNW)"
        )
    return C


def right_handed_alternatives(code: str) -> list[str]:
    """The right-handed codes one letter away from a
    left-handed code: each axis reversed in turn.

    Parameters
    ----------
    code : str
        A well-formed left-handed position code (``'UNE'``).

    Returns
    -------
    list of str
        Three codes, x, y and z reversed in turn (``['DNE', 'USE', 'UNW']``).
    """
    return [code[:k] + OPPOSITE[code[k]] + code[k + 1 :] for k in range(3)]


#: A tumble position: "T", the body axis tumbled about, the angle in degrees (``TX22.5``).
TUMBLE = re.compile(r"^T([XYZ])(\d{1,3}(?:\.\d+)?)$")


def tumble_matrix(axis: int, degrees: float) -> np.ndarray:
    """C_p of a tumble position: body axis ``axis`` horizontal (North) and
    the unit turned about it by φ, so that with (a, b, c) the body axes in cyclic order from the
    tumble axis a the specific force is f_a = 0, f_b = sin φ, f_c = cos φ (φ = 0: c up).

    Parameters
    ----------
    axis : {0, 1, 2}
        The body axis tumbled about (x, y, z).
    degrees : float
        The tumble angle φ [deg].

    Returns
    -------
    ndarray[3, 3]
        C_p: columns are body x, y, z in level (E, N, U) coordinates.

    References
    ----------
    IEEE Std 1293-2018, the multipoint tumble test.
    """
    phi = np.deg2rad(degrees)
    north, west, up = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0]), E_UP
    b_axis, c_axis = (axis + 1) % 3, (axis + 2) % 3
    C = np.empty((3, 3))
    C[:, axis] = north
    C[:, b_axis] = np.cos(phi) * west + np.sin(phi) * up
    C[:, c_axis] = -np.sin(phi) * west + np.cos(phi) * up
    return C


def tumble_code(axis: int, degrees: float) -> str:
    """The code of a tumble position.

    Parameters
    ----------
    axis : {0, 1, 2}
        The body axis tumbled about (x, y, z).
    degrees : float
        The tumble angle [deg], printed with ``%g``.

    Returns
    -------
    str
        ``'T'``, the axis letter, the angle: ``'TX0'``, ``'TY22.5'``.
    """
    return f"T{'XYZ'[axis]}{degrees:g}"


def position_matrix(code: str) -> np.ndarray:
    """C_p of a position code: columns are body x, y, z in level
    (E, N, U) coordinates. A tumble code (:data:`TUMBLE`, an intermediate angle of a multipoint
    tumble) gives :func:`tumble_matrix`.

    Parameters
    ----------
    code : str
        Three letters of U D N S E W (``'UNW'``: x up, y north, z west), case-insensitive, or
        a tumble code (``'TX22.5'``, angle below 360°).

    Returns
    -------
    ndarray[3, 3]
        The orthonormal C_p, det +1.

    Raises
    ------
    SchemeError
        For a malformed or left-handed code; the message names right-handed alternatives.
    """
    m = TUMBLE.match(code.upper()) if isinstance(code, str) else None
    if m is not None:
        degrees = float(m.group(2))
        if degrees >= 360.0:
            raise SchemeError(f"tumble position {code!r}: the angle must be below 360°")
        return tumble_matrix("XYZ".index(m.group(1)), degrees)
    C = _checked_matrix(code.upper() if isinstance(code, str) else code)
    if np.linalg.det(C) < 0:
        alts = ", ".join(right_handed_alternatives(code.upper()))
        raise SchemeError(
            f"position code {code!r} is left-handed (x × y points opposite to z); "
            f"right-handed codes one letter away: {alts}"
        )
    return C


def specific_force(code: str) -> np.ndarray:
    """The ideal body specific force of a position on a level table,
    u_p = C_pᵀ e_U.

    Parameters
    ----------
    code : str
        A position code (:func:`position_matrix`).

    Returns
    -------
    ndarray[3]
        Specific force along body x, y, z [g] (+1 along the axis that points up).
    """
    return position_matrix(code).T @ E_UP


def all_right_handed() -> list[str]:
    """The 24 right-handed position codes, ordered by the up axis (+x, -x, +y, -y, +z, -z)."""
    return list(_right_handed())


@functools.cache
def _right_handed() -> tuple[str, ...]:
    """:func:`all_right_handed`, found once (216 determinants, about 2 ms; a station file checks
    each of its rows' codes against them).
    """
    codes = [
        "".join(p) for p in itertools.product(DIRECTIONS, repeat=3) if is_right_handed("".join(p))
    ]

    def key(code: str) -> tuple[int, int, str]:
        u = specific_force(code)
        axis = int(np.argmax(np.abs(u)))
        return (axis, 0 if u[axis] > 0 else 1, code)

    return tuple(sorted(codes, key=key))
