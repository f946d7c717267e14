"""Outputs of the triad in each position, and the least-squares estimates (eq. 5-9).

Two tilt conventions (DESIGN §2.4), both with R = R(α, β, γ) of :mod:`.rotations`:

``body`` (the paper's eq. 17, ΔΦ = G·R)
    ``f_p = Rᵀ u_p``: the rotation sits between the table and the body, the same in every
    position (indistinguishable from a mounting misalignment). Closed form for any scheme
    of full rank: ``k̂0 = k0`` and ``K̂ = K Rᵀ``.
``level`` (the physical base tilt; R maps the level frame to the table frame)
    ``f_p = C_pᵀ Rᵀ e_U``: the horizontal gravity component of the tilt is fixed in the table
    frame, so its effect depends on the headings of the scheme.

The least-squares estimate is linear in the outputs, and the outputs are linear in the
coefficients, so the noise-free estimate is ``k̂0 = k0 + K F[0]``, ``K̂[:, l] = K F[1+l]``
with ``F = H f`` (``ndarray[4, 3, ...]``), the least-squares image of the specific forces.
Each convention supplies ``forces`` (per position, for the per-position path) and
``projection`` (F computed directly, for the vectorised engine); they agree exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .coefficients import from_matrices, to_matrices
from .positions import E_UP
from .schemes import Scheme


def _body_forces(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # f_p[j] = Σ_l R[l, j] u_p[l]
    return np.einsum("lj...,pl->pj...", R, scheme.U)


def _level_forces(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # w = Rᵀ e_U is the U row of R; f_p[j] = Σ_l C_p[l, j] w[l]
    w = np.tensordot(E_UP, R, axes=(0, 0))
    return np.einsum("plj,l...->pj...", scheme.C, w)


def _body_projection(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    # H U = [0; I] for any full-rank scheme, so F[0] = 0 and F[1 + l, j] = R[l, j].
    F = np.zeros((4,) + R.shape[1:])
    F[1:] = R
    return F


def _level_projection(scheme: Scheme, R: np.ndarray) -> np.ndarray:
    w = np.tensordot(E_UP, R, axes=(0, 0))
    return np.tensordot(scheme.level_projection(), w, axes=(2, 0))


@dataclass(frozen=True)
class Convention:
    """A tilt convention: how R enters the specific force of each position."""

    name: str
    description: str
    forces: Callable[[Scheme, np.ndarray], np.ndarray]
    projection: Callable[[Scheme, np.ndarray], np.ndarray]


CONVENTIONS: dict[str, Convention] = {
    "body": Convention(
        "body",
        "f_p = Rᵀ u_p: one rotation between table and body in every position (paper eq. 17)",
        _body_forces,
        _body_projection,
    ),
    "level": Convention(
        "level",
        "f_p = C_pᵀ Rᵀ e_U: the table base tilted from local level (α about E, β about N)",
        _level_forces,
        _level_projection,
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
    k0, K = to_matrices(c)
    return k0[None] + np.einsum("ij...,pj...->pi...", K, f)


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
    M = np.tensordot(scheme.H, u, axes=(1, 0))  # [4, 3(accelerometer), ...]
    return from_matrices(M[0], np.swapaxes(M[1:], 0, 1))


def projected_estimate(c: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Noise-free estimate from the least-squares image F of the specific forces.

    ``k̂0 = k0 + K F[0]``, ``K̂[:, l] = K F[1 + l]``.

    Parameters
    ----------
    c : ndarray[12, ...]
        Output-form true coefficients.
    F : ndarray[4, 3, ...]
        ``H f`` (see the module docstring).
    """
    k0, K = to_matrices(c)
    KF = np.einsum("ij...,qj...->qi...", K, F)  # [4, 3, ...]
    return from_matrices(k0 + KF[0], np.swapaxes(KF[1:], 0, 1))


def noise_free_estimate(c: np.ndarray, scheme: Scheme, R: np.ndarray, convention: str):
    """Estimated coefficients of a noise-free calibration under tilt R, ndarray[12, ...]."""
    return projected_estimate(c, CONVENTIONS[convention].projection(scheme, R))
