"""Right-handed rotation matrices and the tilt rotation R(α, β, γ) (DESIGN §2.3).

::

    Rx(a) = [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]
    Ry(b) = [[cos b, 0, sin b], [0, 1, 0], [-sin b, 0, cos b]]
    Rz(c) = [[cos c, -sin c, 0], [sin c, cos c, 0], [0, 0, 1]]
    R(α, β, γ) = Rx(α) Ry(β) Rz(γ)

The paper prints Ry (its eq. 13) and Rz (eq. 15) in the form of Rx, and element (3, 1) of its
eq. 16 as ``+sinβ cosα cosγ + sinα sinγ``; the product above gives
``-sinβ cosα cosγ + sinα sinγ``. Table 1's z scale-factor column is matched only by the
correct product (tests/test_paper.py).

All functions take angles in radians and broadcast over any array shape. ``rotation_soa``
returns the matrix axes *first* (``ndarray[3, 3, ...]``), the layout the engine computes in;
``rotation_matrix`` returns them last (``ndarray[..., 3, 3]``), the usual numpy layout.
"""

from __future__ import annotations

import numpy as np


def rx(a):
    """Rotation about x by ``a`` [rad] -> ndarray[..., 3, 3]."""
    return rotation_matrix(a, 0.0, 0.0)


def ry(b):
    """Rotation about y by ``b`` [rad] -> ndarray[..., 3, 3]."""
    return rotation_matrix(0.0, b, 0.0)


def rz(c):
    """Rotation about z by ``c`` [rad] -> ndarray[..., 3, 3]."""
    return rotation_matrix(0.0, 0.0, c)


def rotation_soa(alpha, beta, gamma) -> np.ndarray:
    """R = Rx(α) Ry(β) Rz(γ) with the matrix axes first.

    Parameters
    ----------
    alpha, beta, gamma : array_like
        Angles [rad], broadcast together to a shape S.

    Returns
    -------
    ndarray[3, 3, *S]
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    cb, sb = np.cos(beta), np.sin(beta)
    cc, sc = np.cos(gamma), np.sin(gamma)
    shape = np.broadcast_shapes(np.shape(ca), np.shape(cb), np.shape(cc))
    R = np.empty((3, 3) + shape)
    # Written into R in place: the engine calls this on every chunk.
    sa_sb = sa * sb
    ca_sb = ca * sb
    np.multiply(cb, cc, out=R[0, 0, ...])
    np.multiply(cb, sc, out=R[0, 1, ...])
    np.negative(R[0, 1, ...], out=R[0, 1, ...])
    R[0, 2] = sb
    np.multiply(sa_sb, cc, out=R[1, 0, ...])
    R[1, 0] += ca * sc
    np.multiply(ca, cc, out=R[1, 1, ...])
    R[1, 1] -= sa_sb * sc
    np.multiply(sa, cb, out=R[1, 2, ...])
    np.negative(R[1, 2, ...], out=R[1, 2, ...])
    np.multiply(sa, sc, out=R[2, 0, ...])
    R[2, 0] -= ca_sb * cc
    np.multiply(sa, cc, out=R[2, 1, ...])
    R[2, 1] += ca_sb * sc
    np.multiply(ca, cb, out=R[2, 2, ...])
    return R


def rotation_matrix(alpha, beta, gamma) -> np.ndarray:
    """R = Rx(α) Ry(β) Rz(γ) -> ndarray[..., 3, 3] (angles in rad, broadcast)."""
    R = rotation_soa(alpha, beta, gamma)
    return np.moveaxis(np.moveaxis(R, 0, -1), 0, -1)


def tilt_magnitude(alpha, beta):
    """Angle between the tilted z axis and the vertical, arccos(cos α cos β) [rad].

    This is the out-of-level angle of the table; the azimuth γ does not tilt it. It equals
    ``arccos(R[2, 2])`` for R of :func:`rotation_soa`, computed without the loss of precision
    of arccos near 1.
    """
    sa, ca = np.sin(alpha), np.cos(alpha)
    sb, cb = np.sin(beta), np.cos(beta)
    # R e_z = (sin β, -sin α cos β, cos α cos β); atan2 keeps full precision for small angles.
    return np.arctan2(np.hypot(sb, sa * cb), ca * cb)
