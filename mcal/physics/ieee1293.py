"""The instrument model of IEEE Std 1293 beyond the seed paper's linear one: second- and
third-order nonlinearity, the odd-quadratic term and cross-coupling, per accelerometer.

IEEE Std 1293-2018 (linear accelerometers) writes the model equation of an accelerometer with
input axis i and cross axes p, o as

    E/K1 = K0 + a_i + K2 a_i² + K3 a_i³ + Koq |a_i| a_i + δ_o a_p − δ_p a_o
           + Kip a_i a_p + Kio a_i a_o + …                                   [g]

with E the output, K1 the scale factor, K0 the bias [g], δ the misalignments [rad], K2 [g/g²],
K3 [g/g³], Koq [g/g²] and the cross-coupling coefficients Kip, Kio [g/g²]. mcal's linear model
is u_i = k0_i + k1_i f_i + E_ij f_j + E_ik f_k in the output form (docs/model.md); the
nonlinear terms enter as the scale factor times the IEEE 1293 term, so that their values are
in IEEE 1293's units whatever the output unit:

    u_i += k1_i (K2_i f_i² + K3_i f_i³ + Koq_i |f_i| f_i + Kc_ij f_i f_j + Kc_ik f_i f_k)

f the body specific force [g]. Names: ``K2_x``, ``K3_y``, ``Koq_z`` and, for cross-coupling
(IEEE 1293's Kip/Kio on a triad's other two axes), ``Kc_xy``, ``Kc_xz``, ``Kc_yx``, … (the
accelerometer, then the cross axis).

Each term is one entry of :data:`TERMS` (name, words, unit, regressor). :func:`observability`
gives the exact identifiability of the terms by a scheme from its design matrix, and what an
unmodelled term aliases into: on the seed paper's twelve positions K2 moves k0 by K2/3 (in g)
and K3 and Koq move k1 by their whole value (a³ = |a|a = a at ±1 g); cross-coupling needs two
axes loaded at once, which no position with one axis vertical does, so it aliases into nothing
and is seen by nothing. Only intermediate angles — the multipoint tumbles of
:mod:`mcal.physics.schemes` — separate them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .coefficients import AXES


@dataclass(frozen=True)
class Term:
    """A term of the IEEE 1293 model equation.

    Attributes
    ----------
    name : str
        Config name (``model.terms``).
    words : str
        What it is, for reports.
    unit : str
        IEEE 1293's unit.
    columns : callable(f[P, 3], i) -> list of (coefficient name, regressor[P])
        The regressors of accelerometer i (0, 1, 2) at body specific forces f [g]: the term's
        output is k1_i × Σ value × regressor.
    """

    name: str
    words: str
    unit: str
    columns: Callable[[np.ndarray, int], list[tuple[str, np.ndarray]]]

    def names(self) -> list[str]:
        """Its coefficient names, accelerometer by accelerometer."""
        f = np.zeros((1, 3))
        return [n for i in range(3) for n, _ in self.columns(f, i)]


def _cross(f: np.ndarray, i: int) -> list[tuple[str, np.ndarray]]:
    return [(f"Kc_{AXES[i]}{AXES[j]}", f[..., i] * f[..., j]) for j in range(3) if j != i]


TERMS: dict[str, Term] = {
    "K2": Term(
        "K2", "second-order nonlinearity", "g/g²", lambda f, i: [(f"K2_{AXES[i]}", f[..., i] ** 2)]
    ),
    "K3": Term(
        "K3", "third-order nonlinearity", "g/g³", lambda f, i: [(f"K3_{AXES[i]}", f[..., i] ** 3)]
    ),
    "Koq": Term(
        "Koq",
        "odd-quadratic nonlinearity",
        "g/g²",
        lambda f, i: [(f"Koq_{AXES[i]}", np.abs(f[..., i]) * f[..., i])],
    ),
    "cross_coupling": Term(
        "cross_coupling", "cross-coupling (input × cross-axis acceleration)", "g/g²", _cross
    ),
}


def term_names(terms) -> list[str]:
    """The coefficient names of the selected IEEE 1293 terms.

    Parameters
    ----------
    terms : iterable of str
        Keys of :data:`TERMS` (``'K2'``, ``'Kc'``, …), as in ``model.terms``.

    Returns
    -------
    list of str
        Their coefficient names, in :data:`TERMS` order within each term (``'K2_x'``,
        ``'K2_y'``, ``'K2_z'``).
    """
    return [n for t in terms for n in TERMS[t].names()]


def term_of(name: str) -> str:
    """The IEEE 1293 term a coefficient name belongs to.

    Parameters
    ----------
    name : str
        A term coefficient's name (``'K2_x'``, ``'Kc_xy'``).

    Returns
    -------
    str
        Its key of :data:`TERMS` (``'K2'``, ``'Kc'``).

    Raises
    ------
    KeyError
        For a name of no term.
    """
    for key, term in TERMS.items():
        if name in term.names():
            return key
    raise KeyError(name)


def term_outputs(k1: np.ndarray, f: np.ndarray, values: dict[str, float]) -> np.ndarray:
    """The outputs the IEEE 1293 terms add to the linear model,
    ``k1_i Σ value × regressor``.

    Parameters
    ----------
    k1 : ndarray[3, ...]
        Scale factors [output/g].
    f : ndarray[P, 3, ...]
        Specific force in body axes in each position [g].
    values : dict of str to float
        Coefficient names (``'K2_x'``, ``'Kc_xy'``, …) to their values in IEEE 1293's units
        (g/g² for K2, g/g³ for K3, …); names not given are zero.

    Returns
    -------
    ndarray[P, 3, ...]
        The added outputs [output units].

    References
    ----------
    IEEE Std 1293-2018, the accelerometer model equation.
    """
    fm = np.moveaxis(f, 1, -1)  # [P, ..., 3]: the axes last, as the regressors take them
    out = np.zeros(np.broadcast_shapes(fm.shape, np.moveaxis(k1, 0, -1)[None].shape))
    for i in range(3):
        acc: np.ndarray | float = 0.0
        for term in TERMS.values():
            for name, column in term.columns(fm, i):
                v = values.get(name, 0.0)
                if v:
                    acc = acc + v * column
        out[..., i] = np.moveaxis(k1, 0, -1)[..., i] * acc
    return np.moveaxis(out, -1, 1)


@dataclass(frozen=True)
class Alias:
    """Where an unmodelled term's coefficient goes in the linear fit: ``factor`` × its value
    lands in ``coefficient`` (in the normalised form: k0 in g, k1 relative, E in rad).

    Attributes
    ----------
    term : str
        The left-out term coefficient.
    coefficient : str
        The linear coefficient it goes into.
    factor : float
        The factor.
    """

    term: str
    coefficient: str
    factor: float


@dataclass(frozen=True)
class Observability:
    """What a scheme identifies of the IEEE 1293 terms (exact, from its design matrix).

    Attributes
    ----------
    identified : dict[str, bool]
        Term coefficient name → whether the linear model with all the selected terms fitted
        together identifies it.
    aliases : list[Alias]
        Where each term goes when it is left out of the (linear) fit; factors below 1e-12 are
        dropped.
    confounded : dict[str, str]
        For an unidentified term: what it cannot be told apart from, in words.
    """

    scheme: str
    identified: dict[str, bool]
    aliases: list[Alias]
    confounded: dict[str, str]


def _linear_names(i: int) -> list[str]:
    a = AXES[i]
    return [f"k0_{a}"] + [f"k1_{a}" if j == i else f"E_{a}{AXES[j]}" for j in range(3)]


def _confounding(x: np.ndarray, A: np.ndarray, others: list) -> str:
    """Why a regressor is not identified, in words: what it equals at every position — the
    linear model's columns alone where they reproduce it, else with the other terms.
    """
    if np.allclose(x, 0.0, atol=1e-12):
        return "is 0 at every position"
    names = ["1", "f_x", "f_y", "f_z"]
    for cols, labels in ((A, names), (np.column_stack([A] + [c for _, c in others]),
                                      names + [n for n, _ in others])):  # fmt: skip
        coef, *_ = np.linalg.lstsq(cols, x, rcond=None)
        if np.allclose(cols @ coef, x, atol=1e-9):
            parts = [f"{c:+.3g}·{n}" for c, n in zip(coef, labels, strict=True) if abs(c) > 1e-9]
            return "equals " + " ".join(parts) + " at every position"
    return "is confounded with the other terms"


def observability(scheme, terms) -> Observability:
    """The exact observability of IEEE 1293 terms by a scheme (level
    table, nominal orientations): per accelerometer, the design matrix D = [1, f, X] of the
    linear model and the terms' regressors X. A term is identified when no null vector of D
    touches it; an unmodelled term x aliases into the linear coefficients by H x
    (H = (AᵀA)⁻¹Aᵀ of the linear design A = [1, f]).

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme (:func:`~.schemes.build_scheme`).
    terms : iterable of str
        Keys of :data:`TERMS`.

    Returns
    -------
    Observability
        Per term coefficient whether it is identified, where each left-out term aliases
        (factors below 1e-12 dropped), and what an unidentified one is confounded with.

    References
    ----------
    IEEE Std 1293-2018.
    """
    f = scheme.U  # [P, 3] body specific force of each position on a level table
    A = np.column_stack([np.ones(len(f)), f])
    identified: dict[str, bool] = {}
    confounded: dict[str, str] = {}
    aliases: list[Alias] = []
    for i in range(3):
        cols = [(n, x) for t in terms for n, x in TERMS[t].columns(f, i)]
        if not cols:
            continue
        X = np.column_stack([x for _, x in cols])
        D = np.column_stack([A, X])
        _, s, vt = np.linalg.svd(D)
        rank = int(np.sum(s > 1e-10 * s[0]))
        null = vt[rank:]
        lin = _linear_names(i)
        for k, (name, x) in enumerate(cols):
            touched = null.shape[0] > 0 and np.linalg.norm(null[:, 4 + k]) > 1e-9
            identified[name] = not touched
            if touched:
                confounded[name] = _confounding(x, A, [c for c in cols if c[0] != name])
        H = np.linalg.pinv(A)
        for name, x in cols:
            image = H @ x
            for q, c in enumerate(lin):
                if abs(image[q]) > 1e-12:
                    aliases.append(Alias(name, c, float(image[q])))
    return Observability(scheme.name, identified, aliases, confounded)


__all__ = [
    "Alias",
    "Observability",
    "TERMS",
    "Term",
    "observability",
    "term_names",
    "term_of",
    "term_outputs",
]
