"""Turntable errors beyond the out-of-level base: angle-setting errors, axis non-orthogonality,
wobble, and the local gravity (DESIGN §2.10). Written once here; docs/model.md repeats it.

Gimbal model of the three-axis table
    The outer axis is vertical (level U), the middle axis horizontal (level E at outer angle
    0), the inner axis perpendicular to the middle one. The commanded orientation of position
    p (columns = body axes in level coordinates, :func:`.positions.position_matrix`) is
    ``C_p = Rz(o) Rx(m) Ry(i)`` with the gimbal angles ``(o, m, i)`` =
    ``scipy.spatial.transform.Rotation.from_matrix(C_p).as_euler('ZXY')`` (intrinsic; at
    gimbal lock scipy sets the inner angle to 0). ``Rx, Ry, Rz`` are the right-handed active
    rotations about the frame's current axes (scipy's matrices).

The realised orientation, in this order (left = applied last, in the level frame)::

    C = W · Rz(o + ε_o) · Ry(δ_mo) · Rx(m + ε_m) · Rz(δ_im) · Ry(i + ε_i)

- ``ε_o, ε_m, ε_i`` — the angle-setting error of each table axis at each position
  (``turntable.position_error``, drawn independently per position, axis and calibration);
- ``δ_mo`` — non-orthogonality of the middle axis to the outer one (turns the middle axis
  about the outer frame's y); ``δ_im`` — of the inner axis to the middle one (turns it about
  the middle frame's z) (``turntable.orthogonality``, fixed or drawn per calibration);
- ``W = Rx(w_E) Ry(w_N)`` — the outer axis's wobble at each position, a small rotation about
  the two horizontal level axes (``turntable.wobble``, per position and calibration).

The specific force of position p is then ``f_p = Cᵀ Rᵀ e_U`` in the level convention and
``f_p = Rᵀ Cᵀ e_U`` in the body convention (R the base tilt of :mod:`.model`), scaled by
``g_true / g_stated`` (``gravity``: the calibration assumes the stated local g, the true one
is drawn N(value, u²)): it enters k1 and E (output form) or k1 and K0 (normalised form).

On a gravity-only test a rotation about level U changes nothing (e_U is its axis): the outer
angle's setting error enters only through the other rotations it moves.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field

import numpy as np

from .positions import E_UP, position_matrix
from .schemes import Scheme

ARCSEC = np.pi / 648000.0


@functools.cache
def _gimbal(codes: tuple[str, ...]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    C = np.stack([position_matrix(c) for c in codes])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy sets one angle to 0
        angles = Rotation.from_matrix(C).as_euler("ZXY")
    back = Rotation.from_euler("ZXY", angles).as_matrix()
    assert np.allclose(back, C, atol=1e-12), "gimbal decomposition does not rebuild C_p"
    angles.setflags(write=False)
    return angles


def gimbal_angles(scheme: Scheme) -> np.ndarray:
    """The three-axis turntable's gimbal angles that put the unit in each
    position of a scheme.

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme.

    Returns
    -------
    ndarray[P, 3]
        Outer, middle and inner gimbal angle of each position [rad].
    """
    return _gimbal(tuple(scheme.codes))


def _rot_t(axis: int, angle, v: np.ndarray) -> np.ndarray:
    """``R_axis(angle)ᵀ v`` for vectors v[3, ...] (angle broadcast against v[0])."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.empty((3,) + np.broadcast_shapes(v.shape[1:], np.shape(c)))
    j, k = [(1, 2), (2, 0), (0, 1)][axis]
    out[axis] = v[axis]
    out[j] = c * v[j] + s * v[k]
    out[k] = -s * v[j] + c * v[k]
    return out


@dataclass(frozen=True)
class TableDraws:
    """One chunk's turntable errors [rad] (None where absent).

    Attributes
    ----------
    setting : ndarray[P, 3, n] or None
        ε_o, ε_m, ε_i per position.
    wobble : ndarray[P, 2, n] or None
        w_E, w_N per position.
    orthogonality : ndarray[2, n] or ndarray[2, 1] or None
        δ_mo, δ_im.
    gravity_scale : ndarray[n] or None
        g_true / g_stated.
    """

    setting: np.ndarray | None = field(default=None, repr=False)
    wobble: np.ndarray | None = field(default=None, repr=False)
    orthogonality: np.ndarray | None = field(default=None, repr=False)
    gravity_scale: np.ndarray | None = field(default=None, repr=False)

    @property
    def empty(self) -> bool:
        """Whether no error is present."""
        return all(
            x is None for x in (self.setting, self.wobble, self.orthogonality, self.gravity_scale)
        )

    def combined(self, other: TableDraws) -> TableDraws:
        """Two independent sources' errors acting together: angles add, gravity scales
        multiply (where only one holds a field, its array is taken as it is).
        """

        def both(a, b, op):
            return b if a is None else a if b is None else op(a, b)

        return TableDraws(
            setting=both(self.setting, other.setting, np.add),
            wobble=both(self.wobble, other.wobble, np.add),
            orthogonality=both(self.orthogonality, other.orthogonality, np.add),
            gravity_scale=both(self.gravity_scale, other.gravity_scale, np.multiply),
        )

    @classmethod
    def concatenate(cls, parts: list[TableDraws]) -> TableDraws:
        """Consecutive blocks' draws of one source joined along the calibrations (last) axis."""

        def cat(xs):
            return None if xs[0] is None else np.concatenate(xs, axis=-1)

        return cls(
            setting=cat([p.setting for p in parts]),
            wobble=cat([p.wobble for p in parts]),
            orthogonality=cat([p.orthogonality for p in parts]),
            gravity_scale=cat([p.gravity_scale for p in parts]),
        )


def body_from_level(scheme: Scheme, v: np.ndarray, d: TableDraws) -> np.ndarray:
    """``Cᵀ v`` for each position with the realised orientation C of the gimbal model.

    Parameters
    ----------
    v : ndarray[3, n]
        A vector in level coordinates (the level convention's ``Rᵀ e_U``, or ``e_U``).

    Returns
    -------
    ndarray[P, 3, n]
    """
    g = gimbal_angles(scheme)
    out = []
    for p in range(scheme.n_positions):
        x = v
        if d.wobble is not None:  # Wᵀ = Ry(w_N)ᵀ Rx(w_E)ᵀ
            x = _rot_t(0, d.wobble[p, 0], x)
            x = _rot_t(1, d.wobble[p, 1], x)
        e = d.setting[p] if d.setting is not None else (0.0, 0.0, 0.0)
        dmo, dim = (
            (d.orthogonality[0], d.orthogonality[1])
            if d.orthogonality is not None
            else (
                0.0,
                0.0,
            )
        )
        x = _rot_t(2, g[p, 0] + e[0], x)
        x = _rot_t(1, dmo, x)
        x = _rot_t(0, g[p, 1] + e[1], x)
        x = _rot_t(2, dim, x)
        x = _rot_t(1, g[p, 2] + e[2], x)
        out.append(x)
    return np.stack(out)


def forces(scheme: Scheme, R: np.ndarray, convention: str, d: TableDraws) -> np.ndarray:
    """Body specific force of every position with the table errors, ndarray[P, 3, n].

    Parameters
    ----------
    R : ndarray[3, 3, n]
        Base tilt (:func:`.rotations.rotation_soa`).
    """
    n = R.shape[2]
    if convention == "level":
        w = np.tensordot(E_UP, R, axes=(0, 0))  # Rᵀ e_U, [3, n]
        f = body_from_level(scheme, w, d)
    else:
        u = body_from_level(scheme, np.broadcast_to(E_UP[:, None], (3, n)), d)  # Cᵀ e_U
        f = np.einsum("lj...,pl...->pj...", R, u)  # Rᵀ u
    if d.gravity_scale is not None:
        f = f * d.gravity_scale
    return f


__all__ = ["ARCSEC", "TableDraws", "body_from_level", "forces", "gimbal_angles"]
