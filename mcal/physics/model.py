"""Outputs of the triad in each position, and the least-squares estimates (eq. 5-9).

Two tilt conventions (DESIGN §2.4), both with R = R(α, β, γ) of :mod:`.rotations`:

``body`` (the paper's eq. 17, ΔΦ = G·R)
    ``f_p = Rᵀ u_p``: the rotation sits between the table and the body, the same in every
    position (indistinguishable from a mounting misalignment). Closed form for any scheme
    of full rank: ``k̂0 = k0`` and ``K̂ = K Rᵀ``.
``level`` (the physical base tilt; R maps the level frame to the table frame)
    ``f_p = C_pᵀ Rᵀ e_U``: the horizontal gravity component of the tilt is fixed in the table
    frame, so its effect depends on the headings of the scheme.

Estimates are held as ``M`` (``ndarray[4, 3, ...]``, paper eq. 9 for the three accelerometers
at once): ``M[0, i] = k̂0_i`` and ``M[1 + l, i] = K̂[i, l]``. Least squares is linear in the
outputs and the outputs are linear in the coefficients, so the noise-free ``M`` is
``K F`` plus ``k0`` in row 0, with ``F = H f`` (``ndarray[4, 3, ...]``) the least-squares image
of the specific forces. Each convention supplies ``forces`` (per position, for the
per-position path), ``projection`` (F itself, computed directly) and ``image`` (the noise-free
M, for the vectorised engine); they agree exactly (tests/test_physics.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .coefficients import E_POSITIONS, INDEX, from_matrices
from .positions import E_UP
from .schemes import Scheme

# Row of the flattened M[4, 3] (q * 3 + accelerometer) holding each coefficient.
M_ROW = np.empty(12, dtype=np.intp)
for _i in range(3):
    M_ROW[_i] = _i
    M_ROW[3 + _i] = 3 * (1 + _i) + _i
for _name, (_i, _j) in E_POSITIONS.items():
    M_ROW[INDEX[_name]] = 3 * (1 + _j) + _i


def response_matrix(c: np.ndarray) -> np.ndarray:
    """The response matrix K = diag(k1) + E (paper eq. 6).

    Parameters
    ----------
    c : ndarray[12, ...]
        Output-form coefficients in :data:`~.coefficients.COEFFICIENTS` order.

    Returns
    -------
    ndarray[3, 3, ...]
        K [output/g]; ``K[i, j]`` is accelerometer i's response to the specific force along
        body axis j.

    References
    ----------
    Xu et al. 2019, eq. 5-6.
    """
    K = np.empty((3, 3) + c.shape[1:])
    for i in range(3):
        K[i, i] = c[3 + i]
    for name, (i, j) in E_POSITIONS.items():
        K[i, j] = c[INDEX[name]]
    return K


def apply_response(c: np.ndarray, F: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``out[q, i] = Σ_j K[i, j] F[q, j]`` for the K of ``c``.

    Parameters
    ----------
    c : ndarray[12] or ndarray[12, n]
        Output-form coefficients (one unit for all samples, or one per sample).
    F : ndarray[Q, 3, n] or ndarray[Q, 3]
        Specific forces (Q = P positions) or their least-squares image (Q = 4).
    out : ndarray of the result's shape, optional
        Where to write the result.
    """
    K = response_matrix(c)
    if F.ndim == 2:  # no sample axis
        return np.matmul(F, K.reshape(3, 3).T, out=out)
    if K.ndim == 2 or K.shape[2] == 1:  # one K for all samples: a BLAS product
        return np.matmul(np.ascontiguousarray(K.reshape(3, 3)), F, out=out)
    out = np.multiply(F[:, 0:1], K[None, :, 0], out=out)
    out += F[:, 1:2] * K[None, :, 1]
    out += F[:, 2:3] * K[None, :, 2]
    return out


def _bias(c: np.ndarray, R: np.ndarray) -> np.ndarray:
    """k0 of c, shaped to broadcast against ``ndarray[3, ...]`` of the sample shape of R
    ``[3, 3, ...]`` or of forces f ``[P, 3, ...]`` (two leading axes either way).
    """
    return c[0:3].reshape((3,) + (1,) * (R.ndim - 2)) if c.ndim == 1 else c[0:3]


def _body_forces(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # f_p[j] = Σ_l R[l, j] u_p[l]
    return np.einsum("lj...,pl->pj...", R, scheme.U)


def _level_forces(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # w = Rᵀ e_U is the U row of R; f_p[j] = Σ_l C_p[l, j] w[l]
    w = np.tensordot(E_UP, R, axes=(0, 0))
    return np.einsum("plj,l...->pj...", scheme.C, w)


def _body_projection(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # H U = [0; I] for any full-rank scheme: F[0] = 0 and F[1 + l, j] = R[l, j].
    F = np.empty((4,) + R.shape[1:])
    F[0] = 0.0
    F[1:] = R
    return F


def _level_projection(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    w = np.tensordot(E_UP, R, axes=(0, 0))  # w = Rᵀ e_U, [3, ...]
    return np.tensordot(scheme.level_projection(), w, axes=(2, 0))  # [4, 3, ...]


def _body_image(c: np.ndarray, scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # H U = [0; I] for any full-rank scheme: F[0] = 0 and F[1 + l, j] = R[l, j], so
    # M[0] = k0 and M[1 + l] = K R[l] (K̂ = K Rᵀ).
    M = np.empty((4, 3) + np.broadcast_shapes(R.shape[2:], c.shape[1:]))
    M[0] = _bias(c, R)
    apply_response(c, R, out=M[1:])
    return M


def _level_image(c: np.ndarray, scheme: Scheme, R: np.ndarray) -> np.ndarray:
    M = apply_response(c, _level_projection(scheme, R))
    M[0] += _bias(c, R)
    return M


def _body_outputs(c: np.ndarray, scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # u_p = k0 + K Rᵀ u_p is linear in the position's gravity direction u_p: with the design
    # row A_p = [1, u_pᵀ] and the image M = [k0; (K Rᵀ)ᵀ], u_p = A_p M — one product for all
    # positions, instead of forming every f_p and applying K to it.
    return np.tensordot(scheme.A, _body_image(c, scheme, R), axes=(1, 0))


def response_outputs(c: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Noise-free outputs ``u_p = k0 + K f_p``, K applied by
    :func:`apply_response` (a BLAS product for one K): the engine's form of :func:`outputs`,
    which attribution's simulations keep (their numbers stay bit-identical).

    Parameters
    ----------
    c : ndarray[12] or ndarray[12, n]
        Output-form coefficients (one unit, or one per sample).
    f : ndarray[P, 3, n]
        Specific force in body axes in each position [g].

    Returns
    -------
    ndarray[P, 3, n]
        Outputs [output units]; ``[p, i]`` is accelerometer i in position p.
    """
    u = apply_response(c, f)
    u += _bias(c, f)
    return u


def _level_outputs(c: np.ndarray, scheme: Scheme, R: np.ndarray) -> np.ndarray:
    return response_outputs(c, _level_forces(scheme, R))


@dataclass(frozen=True)
class Convention:
    """A tilt convention: how R enters the specific force of each position — and everything
    the rest of mcal needs to know about it (the schema, the attribution, the reports read
    this entry; adding a convention is adding one entry).

    Attributes
    ----------
    forces, projection, image, outputs : callable
        Of R ``[3, 3, ...]``: the specific forces f_p ``[P, 3, ...]``, their least-squares image
        ``H f`` ``[4, 3, ...]``, and — of output-form coefficients c as well — the noise-free
        estimate M ``[4, 3, ...]`` and the noise-free outputs ``u_p = k0 + K f_p``
        ``[P, 3, ...]``.
    free_angles : tuple[int, ...]
        The angles (0 α, 1 β, 2 γ) that change the data and are inferred by attribution;
        the others are fixed at 0 there.
    angle_words : str
        What α, β, γ are, for reports.
    fixed_angle_note : str
        Why an angle is not inferred ('' when all are).
    """

    name: str
    description: str
    forces: Callable[[Scheme, np.ndarray], np.ndarray]
    projection: Callable[[Scheme, np.ndarray], np.ndarray]
    image: Callable[[np.ndarray, Scheme, np.ndarray], np.ndarray]
    outputs: Callable[[np.ndarray, Scheme, np.ndarray], np.ndarray]
    free_angles: tuple[int, ...] = (0, 1, 2)
    angle_words: str = ""
    fixed_angle_note: str = ""


CONVENTIONS: dict[str, Convention] = {
    "body": Convention(
        "body",
        "f_p = Rᵀ u_p: one rotation between table and body in every position (the paper's eq. 17)",
        _body_forces,
        _body_projection,
        _body_image,
        _body_outputs,
        free_angles=(0, 1, 2),
        angle_words="α, β, γ: rotations about the body's x, y, z axes, the same in every "
        "position (indistinguishable from a mounting rotation)",
    ),
    "level": Convention(
        "level",
        "f_p = C_pᵀ Rᵀ e_U: the table base tilted from local level (α about East, β about "
        "North, γ azimuth)",
        _level_forces,
        _level_projection,
        _level_image,
        _level_outputs,
        free_angles=(0, 1),
        angle_words="α about East, β about North: the base's tilt from local level; γ an "
        "azimuth offset that enters only at second order",
        fixed_angle_note="γ only turns the tilt direction in the table frame, which α and β "
        "already span: attribution fixes it at 0",
    ),
}


def specific_forces(scheme: Scheme, R: np.ndarray, convention: str) -> np.ndarray:
    """Body specific force of every position under tilt.

    Parameters
    ----------
    scheme : Scheme
    R : ndarray[3, 3, ...]
        Tilt rotation, matrix axes first (:func:`.rotations.rotation_soa`).
    convention : {'body', 'level'}

    Returns
    -------
    ndarray[P, 3, ...]
        f_p [g].
    """
    return CONVENTIONS[convention].forces(scheme, R)


def outputs(c: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Noise-free outputs ``u_p = k0 + K f_p``.

    Parameters
    ----------
    c : ndarray[12, ...]
        Output-form coefficients.
    f : ndarray[P, 3, ...]
        Specific force [g].

    Returns
    -------
    ndarray[P, 3, ...]
        Outputs [output units]; ``[p, i]`` is accelerometer i in position p.
    """
    c = np.asarray(c, dtype=float)
    u = np.einsum("ij...,pj...->pi...", response_matrix(c), f)
    u += c[0:3][None]
    return u


def coefficients_from_M(M: np.ndarray) -> np.ndarray:
    """The coefficient vector of a least-squares estimate held as M
    (module docstring).

    Parameters
    ----------
    M : ndarray[4, 3, ...]
        ``M[0, i] = k̂0_i`` [output units], ``M[1 + l, i] = K̂[i, l]`` [output/g] (paper eq. 9
        for the three accelerometers at once).

    Returns
    -------
    ndarray[12, ...]
        Output-form coefficients in :data:`~.coefficients.COEFFICIENTS` order.
    """
    return M.reshape((12,) + M.shape[2:])[M_ROW]


def lsq_estimate(scheme: Scheme, u: np.ndarray) -> np.ndarray:
    """Least-squares coefficients from per-position outputs (eq. 9, M = (AᵀA)⁻¹AᵀP).

    Parameters
    ----------
    u : ndarray[P, 3, ...]
        Outputs of the three accelerometers in each position.

    Returns
    -------
    ndarray[12, ...]
        Output-form estimates.
    """
    return coefficients_from_M(np.tensordot(scheme.H, u, axes=(1, 0)))


def noise_free_estimate(c: np.ndarray, scheme: Scheme, R: np.ndarray, convention: str):
    """Estimated coefficients of a noise-free calibration under tilt R, ndarray[12, ...].

    Parameters
    ----------
    c : ndarray[12] or ndarray[12, n]
        Output-form true coefficients.
    R : ndarray[3, 3] or ndarray[3, 3, n]
    """
    c = np.asarray(c, dtype=float)
    return coefficients_from_M(CONVENTIONS[convention].image(c, scheme, R))


__all__ = [
    "CONVENTIONS",
    "Convention",
    "apply_response",
    "coefficients_from_M",
    "from_matrices",
    "lsq_estimate",
    "noise_free_estimate",
    "outputs",
    "response_matrix",
    "specific_forces",
]
