"""The least-squares estimator of ``mcal calibrate``, per accelerometer: the linear model of the
seed paper with the IEEE Std 1293 terms the config fits (``model.terms``).

Accelerometer i's outputs over the P positions are fitted by the design

    D_i = [1, f_x, f_y, f_z, X_i]        (P × Q, Q = 4 + the terms' regressors per accelerometer)

with f the nominal body specific force of each position [g] and X_i the terms' regressors
(:data:`mcal.physics.ieee1293.TERMS`: f_i², f_i³, |f_i| f_i, f_i f_j). Its rows of
``H_i = (D_iᵀD_i)⁻¹D_iᵀ`` give M[:, i] = [k0, K_i·, b_i] with b = k1_i × the IEEE 1293 value,
so that the reported term is ``b / k1_i`` in IEEE 1293's units (g/g², g/g³) whatever the output
unit. Without terms every H_i is the scheme's own H (paper eq. 9) and the estimator is the
seed paper's. A linear bias drift (``calibration.drift``) is one more column per accelerometer,
the position's index less the middle one, reported like a term as b/k1 [g per position].

The parameters are numbered as mcal's twelve coefficients (:data:`COEFFICIENTS` order) followed
by the terms in :func:`~mcal.physics.ieee1293.term_names` order; ``acc[n]`` and ``row[n]`` give
each one's accelerometer and row of M. The regressors are evaluated at the nominal forces: a
tilt's effect on them is the term's value times the tilt, second order and left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..physics.coefficients import AXES, COEFFICIENTS
from ..physics.ieee1293 import TERMS, observability, term_names, term_of
from ..physics.model import M_ROW
from ..physics.schemes import SCHEMES, Scheme, build_scheme

#: The fitted drift's unit and words: g per position step (b/k1, as the terms).
DRIFT_UNIT = "g/position"
DRIFT_WORDS = "bias drift per position (linear, in the scheme's order)"


@dataclass(frozen=True)
class Estimator:
    """The per-accelerometer least-squares estimator of one scheme with the fitted terms.

    Attributes
    ----------
    scheme : Scheme
    terms : tuple of str
        The fitted IEEE 1293 terms (``model.terms``), none for the linear model.
    names : tuple of str
        Every parameter: the twelve coefficients, then the terms' coefficients.
    acc, row : ndarray[N]
        Each parameter's accelerometer (0 x, 1 y, 2 z) and row of M.
    D : ndarray[3, P, Q]
        The design of each accelerometer.
    H : ndarray[3, Q, P]
        Its estimator (D_iᵀD_i)⁻¹D_iᵀ.
    DtD_inv : ndarray[3, Q, Q]
        (D_iᵀD_i)⁻¹: each accelerometer's estimate covariance for unit white noise.
    """

    scheme: Scheme
    terms: tuple[str, ...]
    names: tuple[str, ...]
    #: Whether a linear bias drift (``drift_x`` …, ``calibration.drift``) is fitted.
    drift: bool
    acc: np.ndarray = field(repr=False)
    row: np.ndarray = field(repr=False)
    D: np.ndarray = field(repr=False)
    H: np.ndarray = field(repr=False)
    DtD_inv: np.ndarray = field(repr=False)

    @property
    def Q(self) -> int:
        """Rows of M: 4 and the terms' regressors per accelerometer."""
        return self.D.shape[2]

    @property
    def dof(self) -> int:
        """Residual degrees of freedom per accelerometer, P − Q."""
        return self.scheme.n_positions - self.Q

    @property
    def term_names(self) -> tuple[str, ...]:
        """The fitted terms' coefficient names (``K2_x``, ``Kc_xy``, …, ``drift_x``)."""
        return self.names[12:]

    def describe(self, name: str) -> tuple[str, str]:
        """(unit, words) of a fitted term's coefficient (after the twelve)."""
        if name.startswith("drift_"):
            return DRIFT_UNIT, DRIFT_WORDS
        term = TERMS[term_of(name)]
        return term.unit, term.words

    def fit(self, Y: np.ndarray) -> np.ndarray:
        """M[U, Q, 3] of outputs Y[U, P, 3]."""
        return np.einsum("iqp,upi->uqi", self.H, Y)

    def predict(self, M: np.ndarray) -> np.ndarray:
        """The fitted outputs [U, P, 3] of M[U, Q, 3]."""
        return np.einsum("ipq,uqi->upi", self.D, M)

    def parameters(self, M: np.ndarray) -> np.ndarray:
        """The parameters [U, N] (output form; a term as b = k1 × its value) of M[U, Q, 3]."""
        return M[:, self.row, self.acc]

    def hat(self) -> np.ndarray:
        """The leverages h[P, 3]: the diagonal of D_i H_i per accelerometer."""
        return np.einsum("ipq,iqp->pi", self.D, self.H)

    def blocks_to_cov(self, V: np.ndarray) -> np.ndarray:
        """Per-accelerometer covariances of M's rows V[U, 3, Q, Q] (accelerometers independent)
        as the covariance of the parameters [U, N, N].
        """
        cov = V[:, self.acc[:, None], self.row[:, None], self.row[None, :]]
        return np.where(self.acc[:, None] == self.acc[None, :], cov, 0.0)

    def noise_covariance(self, white: float, bias_drift: float = 0.0) -> np.ndarray:
        """Each accelerometer's covariance of M's rows [3, Q, Q] under white noise σ on every
        output and a random bias step σ_d between consecutive positions (as
        :meth:`Scheme.estimate_covariance`, per accelerometer).
        """
        cov = white**2 * self.DtD_inv
        if bias_drift > 0:
            P = self.scheme.n_positions
            HD = self.H @ np.tril(np.ones((P, P - 1)), -1)  # [3, Q, P-1]
            cov = cov + bias_drift**2 * HD @ np.swapaxes(HD, 1, 2)
        return cov

    def force_image(self, mean_f: np.ndarray, second_f: np.ndarray):
        """The least-squares image of a perturbation δf of the positions' specific forces
        (vec over (p, j), its mean [3P] and second moment [3P, 3P]): g[n, j] = Σ_p H[acc_n,
        row_n, p] δf[p, j], the part of parameter n that force component j moves (before the
        response K). Returns its mean [N, 3] and second moment [N, 3, N, 3].
        """
        P = self.scheme.n_positions
        Hn = self.H[self.acc, self.row]  # [N, P]
        W = np.einsum("np,jk->njpk", Hn, np.eye(3)).reshape(len(self.names) * 3, 3 * P)
        mean = (W @ mean_f).reshape(-1, 3)
        second = (W @ second_f @ W.T).reshape(len(self.names), 3, len(self.names), 3)
        return mean, second


def drift_regressor(P: int) -> np.ndarray:
    """The bias drift's regressor of a scheme's positions.

    Parameters
    ----------
    P : int
        The number of positions.

    Returns
    -------
    ndarray[P]
        Each position's index less the middle one, in positions (the drift is per position).
    """
    return np.arange(P) - (P - 1) / 2.0


def build_estimator(scheme: Scheme, terms=(), drift: bool = False) -> Estimator:
    """The least-squares :class:`Estimator` of a scheme: per
    accelerometer the design matrix D = [1, f, X] with the IEEE 1293 terms' regressors X and,
    where ``drift``, a linear bias drift over the positions, and H = (DᵀD)⁻¹Dᵀ.

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme.
    terms : iterable of str
        Keys of :data:`mcal.physics.ieee1293.TERMS` to fit beside the coefficients
        (``model.terms``).
    drift : bool
        Fit a linear bias drift per accelerometer (``calibration.drift: correct``).

    Returns
    -------
    Estimator
        The coefficient names (the twelve, the terms', the drifts'), D, H and (DᵀD)⁻¹.

    Raises
    ------
    ConfigError
        A term the scheme does not identify (:func:`require_identified`), or a drift it cannot
        separate from the coefficients.

    References
    ----------
    Xu et al. 2019, eq. 9; IEEE Std 1293-2018.
    """
    terms = tuple(terms)
    if terms:
        require_identified(scheme, terms)
    f = scheme.U
    P = len(f)
    drifts = [f"drift_{a}" for a in AXES] if drift else []
    names = list(COEFFICIENTS) + term_names(terms) + drifts
    acc = np.concatenate([M_ROW % 3, np.zeros(len(names) - 12, dtype=int)])
    row = np.concatenate([M_ROW // 3, np.zeros(len(names) - 12, dtype=int)])
    Ds = []
    for i in range(3):
        cols = [(n, x) for t in terms for n, x in TERMS[t].columns(f, i)]
        if drift:
            cols.append((f"drift_{AXES[i]}", drift_regressor(P)))
        for r, (n, _) in enumerate(cols):
            k = names.index(n)
            acc[k], row[k] = i, 4 + r
        Ds.append(np.column_stack([np.ones(len(f)), f] + [x for _, x in cols]))
    D = np.stack(Ds)
    if drift and min(np.linalg.matrix_rank(d) for d in D) < D.shape[2]:
        raise ConfigError(
            f"calibration.drift: scheme {scheme.name}'s {P} positions cannot separate a linear "
            "drift from the coefficients (its design matrix with the drift is rank deficient); "
            "repeat the first position at the end, or use calibration.drift: off"
        )
    DtD_inv = np.linalg.inv(np.swapaxes(D, 1, 2) @ D)
    H = DtD_inv @ np.swapaxes(D, 1, 2)
    return Estimator(scheme, terms, tuple(names), drift, acc, row, D, H, DtD_inv)


def separating_scheme(terms) -> str | None:
    """The named scheme with the fewest positions that identifies every
    coefficient of the terms.

    Parameters
    ----------
    terms : iterable of str
        Keys of :data:`mcal.physics.ieee1293.TERMS`.

    Returns
    -------
    str or None
        A name of :data:`mcal.physics.schemes.SCHEMES`, or None when none identifies them all.
    """
    best = None
    for name in SCHEMES:
        s = build_scheme(name)
        if all(observability(s, terms).identified.values()) and (
            best is None or s.n_positions < best.n_positions
        ):
            best = s
    return None if best is None else best.name


def require_identified(scheme: Scheme, terms) -> None:
    """Check that a scheme identifies every coefficient of the terms.

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme.
    terms : iterable of str
        Keys of :data:`mcal.physics.ieee1293.TERMS`.

    Raises
    ------
    ConfigError
        One line naming the first coefficient the scheme does not identify, what it cannot be
        told from, where its value goes in the linear fit, and a scheme that separates them.
    """
    obs = observability(scheme, terms)
    missing = [n for n, ok in obs.identified.items() if not ok]
    if not missing:
        return
    name = missing[0]
    into = [a for a in obs.aliases if a.term == name]
    goes = (
        "so its value goes into "
        + ", ".join(f"{a.coefficient} (× {a.factor:.4g})" for a in into)
        + " in the linear fit"
        if into
        else "and no coefficient sees it"
    )
    where = separating_scheme(terms)
    more = f" ({len(missing)} coefficients in all)" if len(missing) > 1 else ""
    raise ConfigError(
        f"model.terms: {name} is not identified by scheme {scheme.name}{more}: it "
        f"{obs.confounded[name]}, {goes}; "
        + (
            f"scheme {where} separates them (mcal schemes --terms)"
            if where
            else "no named scheme separates them; give a custom scheme with intermediate angles"
        )
    )


__all__ = [
    "DRIFT_UNIT",
    "DRIFT_WORDS",
    "Estimator",
    "build_estimator",
    "drift_regressor",
    "require_identified",
    "separating_scheme",
]
