"""Calibration schemes: ordered lists of positions, with their least-squares design.

Named schemes live in :data:`SCHEMES` (a registry, not an if/elif chain). Each axis is put up
and down; the schemes differ by the *headings* at which this is done, which matters only in
the ``level`` tilt convention (DESIGN §2.4):

``xu2019``
    The paper's eq. 7: +x, +x, -x, -x, +y, +y, -y, -y, +z, +z, -z, -z. The paper does not give
    headings; here each pair repeats one heading, so in the level convention its pairs do not
    cancel the tilt.
``six``
    Each axis up and down once.
``twelve-180``
    Each up/down orientation at two headings 180° apart: the first-order tilt effect on bias
    and misalignment cancels in the level convention.
``twelve-90``
    Each up/down orientation at two headings 90° apart, the headings chosen (out of the 4096
    such arrangements) so that the first-order tilt effect on the bias cancels; in the level
    convention every misalignment then shifts by ±α/2 at first order (tests/test_physics.py).
``twentyfour``
    All 24 right-handed orientations (each up/down orientation at four headings).
``tumble-N`` (N = 8, 12, 16, 24, 36)
    Multipoint tumbles: N positions at 360°/N about each body axis held horizontal (3N
    positions, codes ``TX0``, ``TX45``, …; :mod:`mcal.physics.ieee1293`). A custom list may mix
    tumble codes at any angles with the letter codes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import SchemeError
from .coefficients import AXES
from .positions import all_right_handed, position_matrix, tumble_code


@dataclass(frozen=True)
class SchemeInfo:
    """A named scheme: its codes and a one-line description.

    Attributes
    ----------
    codes : tuple[str, ...]
        Its position codes.
    description : str
        One line about it.
    """

    codes: tuple[str, ...]
    description: str


SCHEMES: dict[str, SchemeInfo] = {
    "xu2019": SchemeInfo(
        ("UNW", "UNW", "DNE", "DNE", "NUE", "NUE", "NDW", "NDW", "ENU", "ENU", "ESD", "ESD"),
        "paper eq. 7: each axis up twice and down twice, pairs at one heading",
    ),
    "six": SchemeInfo(
        ("UNW", "DNE", "NUE", "NDW", "ENU", "ESD"),
        "each axis up and down once",
    ),
    "twelve-180": SchemeInfo(
        ("UNW", "USE", "DNE", "DSW", "NUE", "SUW", "NDW", "SDE", "ENU", "WSU", "ESD", "WND"),
        "each up/down orientation at two headings 180° apart",
    ),
    "twelve-90": SchemeInfo(
        ("UNW", "UEN", "DSW", "DES", "NUE", "WUN", "SDE", "WDS", "ENU", "NWU", "ESD", "SWD"),
        "each up/down orientation at two headings 90° apart, bias balanced",
    ),
    "twentyfour": SchemeInfo(
        tuple(all_right_handed()),
        "all 24 right-handed orientations (four headings per up/down orientation)",
    ),
}

#: The multipoint tumbles (IEEE Std 1293 annex: multipoint tumble analysis): N positions at
#: 360°/N about each body axis held horizontal, 3N in all.
TUMBLE_SIZES = (8, 12, 16, 24, 36)


def tumble_codes(n: int, axes: tuple[int, ...] = (0, 1, 2)) -> tuple[str, ...]:
    """The position codes of an n-point tumble about each of the given
    axes.

    Parameters
    ----------
    n : int
        Points per axis, at 0, 360/n, … degrees.
    axes : tuple of int
        The body axes tumbled about (0, 1, 2 for x, y, z), in order.

    Returns
    -------
    tuple of str
        The codes (:func:`~.positions.tumble_code`), axis by axis.
    """
    return tuple(tumble_code(a, 360.0 * k / n) for a in axes for k in range(n))


for _n in TUMBLE_SIZES:
    SCHEMES[f"tumble-{_n}"] = SchemeInfo(
        tumble_codes(_n),
        f"multipoint tumble: {_n} positions at {360 / _n:g}° about each axis held horizontal "
        f"({3 * _n} positions; what it identifies of the IEEE 1293 terms: mcal schemes --terms)",
    )

_COLUMN_NAMES = ("bias", "response to f_x", "response to f_y", "response to f_z")


def _column_coefficients(q: int) -> list[str]:
    """The coefficient names estimated by column q of M = [k0, f_x, f_y, f_z] (eq. 8)."""
    if q == 0:
        return [f"k0_{a}" for a in AXES]
    j = q - 1
    return [f"k1_{AXES[i]}" if i == j else f"E_{AXES[i]}{AXES[j]}" for i in range(3)]


@dataclass(frozen=True)
class Scheme:
    """An ordered list of positions with its least-squares quantities (paper eq. 8-9).

    Attributes
    ----------
    name : str
        Registry name, or ``'custom'``.
    codes : tuple[str, ...]
        Position codes, length P.
    C : ndarray[P, 3, 3]
        Position matrices (columns = body axes in level coordinates).
    U : ndarray[P, 3]
        Ideal body specific force of each position [g] (the rows of the paper's G).
    A : ndarray[P, 4]
        Design matrix ``[1, U]``.
    H : ndarray[4, P]
        Least-squares estimator ``(AᵀA)⁻¹Aᵀ``; ``M = H P`` gives [k0, f_x, f_y, f_z] rows.
    AtA_inv : ndarray[4, 4]
        ``(AᵀA)⁻¹``: the estimate covariance per accelerometer for unit white noise.
    """

    name: str
    codes: tuple[str, ...]
    C: np.ndarray = field(repr=False)
    U: np.ndarray = field(repr=False)
    A: np.ndarray = field(repr=False)
    H: np.ndarray = field(repr=False)
    AtA_inv: np.ndarray = field(repr=False)

    @property
    def n_positions(self) -> int:
        """Number of positions of the scheme."""
        return len(self.codes)

    def estimate_covariance(self, white: float, bias_drift: float = 0.0) -> np.ndarray:
        """Covariance of one accelerometer's estimates M[:, i] (bias and the three responses).

        White noise σ on every position's output gives σ²(AᵀA)⁻¹; a random bias step of std
        σ_d between consecutive positions (b_p = Σ_{m<p} s_m, i.e. b = D s) adds
        σ_d² (HD)(HD)ᵀ (DESIGN §2.5). ndarray[4, 4] in output units².
        """
        cov = white**2 * self.AtA_inv
        if bias_drift > 0:
            P = self.n_positions
            HD = self.H @ np.tril(np.ones((P, P - 1)), -1)
            cov = cov + bias_drift**2 * HD @ HD.T
        return cov

    def output_covariance(self, white: float, bias_drift: float = 0.0) -> np.ndarray:
        """Covariance of one accelerometer's P per-position outputs, ndarray[P, P]."""
        P = self.n_positions
        cov = white**2 * np.eye(P)
        if bias_drift > 0:
            D = np.tril(np.ones((P, P - 1)), -1)
            cov = cov + bias_drift**2 * D @ D.T
        return cov

    def level_projection(self) -> np.ndarray:
        """T[q, j, l] = Σ_p H[q, p] C_p[l, j], ndarray[4, 3, 3].

        In the level convention ``f_p = C_pᵀ w`` with w = Rᵀ e_U, so the least-squares
        image of the specific force is ``F[q, j] = Σ_l T[q, j, l] w_l``.
        """
        return np.einsum("qp,plj->qjl", self.H, self.C)


def build_scheme(spec: str | list[str] | tuple[str, ...]) -> Scheme:
    """A :class:`Scheme` from a registry name or a list of position codes.

    Parameters
    ----------
    spec : str or sequence of str
        A name of :data:`SCHEMES` (``'xu2019'``, ``'six'``, ``'twelve-180'``,
        ``'twelve-90'``, ``'twentyfour'``) or of a multipoint tumble (``'tumble-12'``), or the
        position codes in measurement order.

    Returns
    -------
    Scheme
        The positions, their matrices C_p, the design matrix A = [1, U] and its
        least-squares operator H = (AᵀA)⁻¹Aᵀ (paper eq. 8-9).

    Raises
    ------
    SchemeError
        Unknown name, empty list, malformed or left-handed code, or a design matrix that is
        not of full column rank (the message names the coefficients it cannot identify).

    References
    ----------
    Xu et al. 2019, eq. 7-9 and Table 1's twelve positions.
    """
    if isinstance(spec, str):
        if spec not in SCHEMES:
            raise SchemeError(
                f"unknown scheme {spec!r}; named schemes are {', '.join(SCHEMES)} "
                "(or give a list of position codes such as [UNW, DNE, ...])"
            )
        name, codes = spec, SCHEMES[spec].codes
    else:
        name, codes = "custom", tuple(str(c).upper() for c in spec)
    if len(codes) == 0:
        raise SchemeError("the scheme has no positions; give a name or a list of codes")
    C = np.stack([position_matrix(c) for c in codes])
    U = C[:, 2, :]  # u_p = C_pᵀ e_U is the U row of C_p
    A = np.column_stack([np.ones(len(codes)), U])
    rank = np.linalg.matrix_rank(A)
    if rank < 4:
        # Column q of M is identifiable iff e_q lies in the row space of A (⟂ null space).
        _, s, vt = np.linalg.svd(A)
        null = vt[rank:]
        lost = [q for q in range(4) if np.linalg.norm(null[:, q]) > 1e-9]
        names = [f"{_COLUMN_NAMES[q]} ({', '.join(_column_coefficients(q))})" for q in lost]
        raise SchemeError(
            f"scheme {name if name != 'custom' else list(codes)} has {len(codes)} positions but "
            f"its design matrix [1, G] has rank {rank} < 4: it cannot identify "
            + "; ".join(names)
            + ". Add positions with each axis up and down"
        )
    AtA_inv = np.linalg.inv(A.T @ A)
    H = AtA_inv @ A.T
    return Scheme(name=name, codes=codes, C=C, U=U, A=A, H=H, AtA_inv=AtA_inv)
