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
    """Rotation about x (right-handed, active): Rx(a) of the module docstring.

    Parameters
    ----------
    a : float or array_like
        Angle [rad]; any shape.

    Returns
    -------
    ndarray[..., 3, 3]
        The rotation matrices, the angle's shape first.
    """
    return rotation_matrix(a, 0.0, 0.0)


def ry(b):
    """Rotation about y (right-handed, active): Ry(b) of the module docstring (the
    paper's eq. 13 printed it in the form of Rx; this is the correct matrix).

    Parameters
    ----------
    b : float or array_like
        Angle [rad]; any shape.

    Returns
    -------
    ndarray[..., 3, 3]
        The rotation matrices, the angle's shape first.

    References
    ----------
    Xu et al. 2019, eq. 13 (with its erratum, DESIGN §2.3).
    """
    return rotation_matrix(0.0, b, 0.0)


def rz(c):
    """Rotation about z (right-handed, active): Rz(c) of the module docstring (the
    paper's eq. 15 printed it in the form of Rx; this is the correct matrix).

    Parameters
    ----------
    c : float or array_like
        Angle [rad]; any shape.

    Returns
    -------
    ndarray[..., 3, 3]
        The rotation matrices, the angle's shape first.

    References
    ----------
    Xu et al. 2019, eq. 15 (with its erratum, DESIGN §2.3).
    """
    return rotation_matrix(0.0, 0.0, c)


def _np_cos_sin(x) -> tuple[np.ndarray, np.ndarray]:
    return np.cos(x), np.sin(x)


def _cos_sin(x) -> tuple[np.ndarray, np.ndarray]:
    """Cosine and sine of x from one tangent of the half angle, t = tan(x/2):
    ``cos x = 1 − 2t²/(1 + t²)``, ``sin x = 2t/(1 + t²)``.

    Against mpmath on 20 000 tilt-sized angles (normal, σ = 5e-5 rad): cos correctly rounded
    (the form 1 − small keeps 1 − cos, the second-order term, to full precision), sin within
    2 ulp (mean 0.4); on 20 000 angles uniform in [−π, π] within 3.6e-16 absolute. It is there
    for speed: numpy's float64 ``tan`` is vectorised here where ``sin`` and ``cos`` are not,
    and with one transcendental instead of two the rotation of a block of 16 384 samples
    takes 0.40-0.54 ms instead of 0.58-0.92 ms (``python scripts/engine_profile.py``, two runs).
    """
    t = np.tan(np.multiply(x, 0.5))
    t2 = np.square(t)
    d = 1.0 / (1.0 + t2)
    d *= 2.0
    t *= d  # 2t/(1 + t²)
    t2 *= -d
    t2 += 1.0  # 1 − 2t²/(1 + t²)
    return t2, t


def rotation_soa(alpha, beta, gamma, half_angle: bool = False) -> np.ndarray:
    """R = Rx(α) Ry(β) Rz(γ) with the matrix axes first.

    Parameters
    ----------
    alpha, beta, gamma : array_like
        Angles [rad], broadcast together to a shape S.
    half_angle : bool
        Sines and cosines from the tangent of the half angle (:func:`_cos_sin`: cos correctly
        rounded, sin within 2 ulp, for tilt-sized angles) instead of numpy's sin and cos —
        the engine's choice, for speed on large arrays.

    Returns
    -------
    ndarray[3, 3, *S]
    """
    cos_sin = _cos_sin if half_angle else _np_cos_sin
    ca, sa = cos_sin(alpha)
    cb, sb = cos_sin(beta)
    cc, sc = cos_sin(gamma)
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
    """The tilt rotation R = Rx(α) Ry(β) Rz(γ), in that order (DESIGN §2.3).

    Parameters
    ----------
    alpha, beta, gamma : float or array_like
        The tilt angles about x, y and z [rad]; broadcast against each other.

    Returns
    -------
    ndarray[..., 3, 3]
        R for each broadcast angle triple, the matrix axes last (``rotation_soa`` puts them
        first).

    References
    ----------
    Xu et al. 2019, eq. 16 (element (3, 1) corrected to -sinβ cosα cosγ + sinα sinγ).
    """
    R = rotation_soa(alpha, beta, gamma)
    return np.moveaxis(np.moveaxis(R, 0, -1), 0, -1)


def tilt_magnitude(alpha, beta):
    """Angle between the tilted z axis and the vertical,
    arccos(cos α cos β).

    This is the out-of-level angle of the table; the azimuth γ does not tilt it. It equals
    ``arccos(R[2, 2])`` for R of :func:`rotation_soa`, computed without the loss of precision
    of arccos near 1.

    Parameters
    ----------
    alpha, beta : float or array_like
        Tilt about x and about y [rad]; broadcast.

    Returns
    -------
    ndarray
        The out-of-level angle [rad], ≥ 0, in the broadcast shape.
    """
    sa, ca = np.sin(alpha), np.cos(alpha)
    sb, cb = np.sin(beta), np.cos(beta)
    # R e_z = (sin β, -sin α cos β, cos α cos β); atan2 keeps full precision for small angles.
    return np.arctan2(np.hypot(sb, sa * cb), ca * cb)
