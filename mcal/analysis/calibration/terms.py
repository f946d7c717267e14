"""The calibration's uncertainty budget: the budget line (:class:`Term`), the Jacobians from the
output form to the config's form, the GUM's combination (Welch-Satterthwaite, the t-based
coverage factor), and the Type B terms of the tilt and of the registry's force sources.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from ...model.sources import SOURCES, force_draws
from ...physics.coefficients import convert
from ...physics.model import (
    M_ROW,
    response_matrix,
    specific_forces,
)
from ...physics.rotations import rotation_soa
from ...physics.schemes import Scheme
from ...physics.turntable import forces
from ..estimator import Estimator

#: Accelerometer (0 x, 1 y, 2 z) and column q of M = [k0, f_x, f_y, f_z] of each coefficient.
ACC = M_ROW % 3
COLUMN = M_ROW // 3


#: The short labels of the budget lines that are not registry sources (the force sources'
#: are their entries' ``short``): what the certificate's references are keyed by.
SHORT_RESIDUALS = "noise: residuals"
SHORT_PER_POSITION = "noise: per position"
SHORT_NOISE_MODEL = "noise: model"
SHORT_JOINT_TILT = "tilt: joint fit"
SHORT_LEVELLING = "tilt: levelling"


@dataclass(frozen=True)
class Term:
    """One line of the uncertainty budget, for every unit of a batch.

    Attributes
    ----------
    source : str
        What it is, in words.
    kind : {'A', 'B'}
        GUM evaluation type.
    cov : ndarray[U, N, N]
        Its covariance of the parameters (the twelve coefficients in the config's form, then
        the fitted terms, :attr:`BatchFit.names`).
    dof : ndarray[U, N]
        Degrees of freedom per parameter (inf for Type B from a model).
    combined : bool
        Whether it is added into u_c (False: shown for comparison).
    note : str
    mean : ndarray[U, N] or None
        Mean effect (for a Type B term from a distribution), included in its second moment.
    """

    source: str
    kind: str
    cov: np.ndarray = field(repr=False)
    dof: np.ndarray = field(repr=False)
    combined: bool
    note: str = ""
    mean: np.ndarray | None = field(default=None, repr=False)
    short: str = ""

    @functools.cached_property
    def u(self) -> np.ndarray:
        """Standard uncertainty per parameter, ndarray[U, N] (computed once: the records
        read it unit by unit).
        """
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=1, axis2=2), 0.0))


# --- forms and covariance blocks ------------------------------------------------------------


def output_to_form_jacobian(c_out: np.ndarray, form: str) -> np.ndarray:
    """∂(config-form coefficients)/∂(output-form coefficients).

    Normalised: K0_i = k0_i/k1_i, e_ij = E_ij/k1_i, k1 unchanged; the output form's Jacobian is
    the identity.

    Parameters
    ----------
    c_out : ndarray[U, 12]
        Each unit's output-form coefficients.
    form : {'output', 'normalised'}
        The config's form.

    Returns
    -------
    ndarray[U, 12, 12]
    """
    n = c_out.shape[0]
    J = np.broadcast_to(np.eye(12), (n, 12, 12)).copy()
    if form == "output":
        return J
    k1 = c_out[:, 3 + ACC]  # k1 of each coefficient's accelerometer [U, 12]
    rows = np.array([j for j in range(12) if not 3 <= j < 6])
    J[:, rows, rows] = 1.0 / k1[:, rows]
    J[:, rows, 3 + ACC[rows]] = -c_out[:, rows] / k1[:, rows] ** 2
    return J


def reported(est: Estimator, c_out: np.ndarray, form: str) -> np.ndarray:
    """The reported parameters of output-form parameters: the twelve coefficients
    in the config's form, each IEEE 1293 term as b / k1 of its accelerometer (IEEE 1293's units,
    whatever the form).

    Parameters
    ----------
    est : Estimator
        The calibration's estimator (its parameter names).
    c_out : ndarray[U, N]
        Output-form parameters.
    form : {'output', 'normalised'}
        The config's form.

    Returns
    -------
    ndarray[U, N]
    """
    out = np.empty_like(c_out)
    out[:, :12] = convert(c_out[:, :12].T, "output", form).T
    t = np.arange(12, c_out.shape[1])
    out[:, t] = c_out[:, t] / c_out[:, 3 + est.acc[t]]
    return out


def parameters_jacobian(est: Estimator, c_out: np.ndarray, form: str) -> np.ndarray:
    """∂(reported)/∂(output-form parameters) (:func:`reported`): the
    form's Jacobian of the twelve, and for a term K = b/k1 its ∂K/∂b = 1/k1, ∂K/∂k1 = −b/k1².

    Parameters
    ----------
    est : Estimator
        The calibration's estimator.
    c_out : ndarray[U, N]
        Output-form parameters.
    form : {'output', 'normalised'}
        The config's form.

    Returns
    -------
    ndarray[U, N, N]
    """
    n, N = c_out.shape
    J = np.zeros((n, N, N))
    J[:, :12, :12] = output_to_form_jacobian(c_out[:, :12], form)
    t = np.arange(12, N)
    k1 = c_out[:, 3 + est.acc[t]]  # [U, T]
    J[:, t, t] = 1.0 / k1
    J[:, t, 3 + est.acc[t]] = -c_out[:, t] / np.square(k1)
    return J


def blocks_to_cov(V: np.ndarray) -> np.ndarray:
    """The 12 × 12 covariance of the coefficients (output form) from each
    accelerometer's covariance of M's columns (accelerometers independent).

    Parameters
    ----------
    V : ndarray[U, 3, 4, 4]
        Per unit and accelerometer, the covariance of (k0, K row) [output units, output/g].

    Returns
    -------
    ndarray[U, 12, 12]
    """
    cov = V[:, ACC[:, None], COLUMN[:, None], COLUMN[None, :]]
    return np.where(ACC[:, None] == ACC[None, :], cov, 0.0)


def _to_form(cov_out: np.ndarray, J: np.ndarray) -> np.ndarray:
    return J @ cov_out @ np.swapaxes(J, 1, 2)


def _ws_dof(u2_parts: list[np.ndarray], dofs: list[np.ndarray]) -> np.ndarray:
    """Welch-Satterthwaite ν from variance parts and their ν (inf allowed)."""
    total = sum(u2_parts)
    denom = sum(
        np.where(np.isfinite(v), np.square(p) / np.where(np.isfinite(v), v, 1.0), 0.0)
        for p, v in zip(u2_parts, dofs, strict=True)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = np.where(denom > 0, np.square(total) / denom, np.inf)
    return nu


def coverage_probability(k: float) -> float:
    """The coverage probability of ±k on a normal distribution.

    Parameters
    ----------
    k : float
        The coverage factor (``decision.coverage_factor``).

    Returns
    -------
    float
        2Φ(k) − 1 (k = 2: 95.45 %).
    """
    from scipy import stats

    return float(2.0 * stats.norm.cdf(k) - 1.0)


def coverage_factor(nu: np.ndarray, p: float) -> np.ndarray:
    """The coverage factor for each effective degrees of freedom.

    Parameters
    ----------
    nu : ndarray
        Effective degrees of freedom (Welch-Satterthwaite; inf: normal).
    p : float
        The coverage probability.

    Returns
    -------
    ndarray
        k_p = t_ν((1 + p)/2), the normal quantile where ν is infinite.

    References
    ----------
    JCGM 100:2008 (GUM) G.3-G.4.
    """
    from scipy import stats

    q = 0.5 * (1.0 + p)
    nu = np.asarray(nu, dtype=float)
    out = np.full(nu.shape, float(stats.norm.ppf(q)))
    fin = np.isfinite(nu)
    out[fin] = stats.t.ppf(q, np.maximum(nu[fin], 1.0))
    return out


# --- tilt ------------------------------------------------------------------------------------


def levelling_moments(
    scheme: Scheme, convention: str, angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """First and second moments of the tilt's change of the positions' specific forces
    ``δf = f(R) − f(I)``, vec over (p, j): what the estimator's image of it
    (:meth:`~mcal.analysis.estimator.Estimator.force_image`) turns into the levelling term.

    Parameters
    ----------
    angles : ndarray[3, N]
        Tilt draws α, β, γ [rad].

    Returns
    -------
    mean : ndarray[3P]
    second : ndarray[3P, 3P]
        E[δf δfᵀ] (mean included).
    """
    R = rotation_soa(angles[0], angles[1], angles[2])
    df = specific_forces(scheme, R, convention) - specific_forces(
        scheme, np.eye(3)[:, :, None], convention
    )  # [P, 3, N]
    d = df.reshape(3 * scheme.n_positions, -1)
    return d.mean(axis=1), d @ d.T / d.shape[1]


def _response(c_out: np.ndarray) -> np.ndarray:
    """K[U, 3, 3] of output-form coefficients c_out[U, 12] (:func:`response_matrix`)."""
    return np.moveaxis(response_matrix(c_out.T), -1, 0)


@dataclass(frozen=True)
class ForceSource:
    """A source that moves the specific forces of the positions (the tilt, the turntable's
    errors, the local gravity), as the moments of that change δf over ``n`` draws of it alone:
    what :func:`force_term` turns into a Type B term through the calibration's estimator.

    Attributes
    ----------
    source : str
        The budget's words.
    short : str
        Its short label.
    force_mean : ndarray
        E[δf] and E[δf δfᵀ] of the per-position specific forces, [P·3] and [P·3, P·3] vec
        over (p, j) (mean included): what the calibration's estimator maps into its Type B
        term, and what attribution's raw-output likelihood marginalises.
    force_second : ndarray[3P, 3P]
        E[δf δfᵀ] of the per-position specific forces, mean included [g²].
    n : int
        The draws the moments come from.
    note : str
        How the term was evaluated.
    mean : ndarray | None
        The moments of its linear least-squares image ΔF = H δf, [12] and [12, 12] vec over
        (q, j): what attribution's coefficient likelihood marginalises (None for the tilt's
        levelling term, which attribution models as a parameter).
    second : ndarray[12, 12] or None
        E[ΔF ΔFᵀ] of its least-squares image.
    """

    source: str  # the budget's words
    short: str
    #: E[δf] and E[δf δfᵀ] of the per-position specific forces, [P·3] and [P·3, P·3] vec over
    #: (p, j) (mean included): what the calibration's estimator maps into its Type B term, and
    #: what attribution's raw-output likelihood marginalises.
    force_mean: np.ndarray
    force_second: np.ndarray
    n: int
    note: str
    #: The moments of its linear least-squares image ΔF = H δf, [12] and [12, 12] vec over
    #: (q, j): what attribution's coefficient likelihood marginalises (None for the tilt's
    #: levelling term, which attribution models as a parameter).
    mean: np.ndarray | None = None
    second: np.ndarray | None = None


def table_sources(scheme: Scheme, convention: str, errors, n: int, rng_of) -> list[ForceSource]:
    """The configured force sources (the turntable's errors and the local
    gravity, :func:`mcal.model.sources.force_draws`) as :class:`ForceSource` moments, each from
    n draws of it alone on a level table, drawn by the registry's own draw (the engine's).

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme.
    convention : {'body', 'level'}
        The tilt convention.
    errors : TableErrors
        The resolved turntable and gravity sections.
    n : int
        Draws per source (``calibration.levelling_samples``).
    rng_of : callable
        ``rng_of(name)``: the source's generator.

    Returns
    -------
    list of ForceSource
        In ``mcal calibrate``'s order: E[δf] and E[δf δfᵀ] of the per-position specific forces
        [g, g²].
    """
    P = scheme.n_positions
    draws = force_draws(errors, P, n, rng_of)
    I = np.broadcast_to(np.eye(3)[:, :, None], (3, 3, n))
    f0 = specific_forces(scheme, np.eye(3)[:, :, None], convention)  # [P, 3, 1]
    out = []
    for name, drawn in draws.items():
        src = SOURCES[name]
        assert src.budget_words is not None and src.short is not None  # a force source's
        df = forces(scheme, I, convention, drawn) - f0  # [P, 3, n]
        d = np.tensordot(scheme.H, df, axes=(1, 0)).reshape(12, n)  # ΔF [4·3, n]
        f = df.reshape(3 * P, n)
        note = (
            f"second moment of its noise-free effect over {n} draws of it alone (its mean is "
            "included: an uncorrected systematic effect)"
        )
        out.append(
            ForceSource(
                src.budget_words,
                src.short,
                f.mean(axis=1),
                f @ f.T / n,
                n,
                note,
                d.mean(axis=1),
                d @ d.T / n,
            )
        )
    return out


def levelling_term(
    est: Estimator,
    c_out: np.ndarray,
    J: np.ndarray,
    mean_f: np.ndarray,
    second_f: np.ndarray,
    n: int,
) -> Term:
    """The Type B term of an un-estimated tilt: its change of the forces δf
    through the estimator and each unit's response (:func:`force_term`).

    Parameters
    ----------
    est : Estimator
        The calibration's estimator.
    c_out : ndarray[U, N]
        Each unit's output-form parameters.
    J : ndarray[U, N, N]
        ∂(reported)/∂(output-form parameters) (:func:`parameters_jacobian`).
    mean_f, second_f : ndarray
        E[δf] [P·3] and E[δf δfᵀ] [P·3, P·3] of the tilt section's distributions [g, g²].
    n : int
        The tilt draws the moments come from.

    Returns
    -------
    Term
        The Type B line of the budget for the levelling.
    """
    return force_term(
        est,
        c_out,
        J,
        ForceSource(
            "turntable levelling (tilt section's distributions)",
            SHORT_LEVELLING,
            mean_f,
            second_f,
            n,
            f"second moment of the noise-free tilt effect over {n} tilt draws (its mean is "
            "included: an uncorrected systematic effect)",
        ),
    )


def force_term(est: Estimator, c_out: np.ndarray, J: np.ndarray, src: ForceSource) -> Term:
    """The Type B term of a :class:`ForceSource`: parameter n moves by
    ``Σ_j K_{acc_n, j} g[n, j]`` per unit, g the estimator's image of δf
    (:meth:`~mcal.analysis.estimator.Estimator.force_image`), K the unit's response.

    Parameters
    ----------
    est : Estimator
        The calibration's estimator.
    c_out : ndarray[U, N]
        Each unit's output-form parameters.
    J : ndarray[U, N, N]
        ∂(reported)/∂(output-form parameters).
    src : ForceSource
        The source's moments.

    Returns
    -------
    Term
        Its covariance of the reported parameters per unit (mean included: E[δ δᵀ]).

    References
    ----------
    JCGM 100:2008 (GUM) 4.3 (Type B evaluation), 5.1.
    """
    g_mean, g_second = est.force_image(src.force_mean, src.force_second)
    Kn = _response(c_out[:, :12])[:, est.acc, :]  # [U, N, 3]: the row of each parameter's acc.
    mean_out = np.einsum("unj,nj->un", Kn, g_mean)
    cov_out = np.einsum("unj,njml,uml->unm", Kn, g_second, Kn, optimize=True)
    cov = _to_form(cov_out, J)
    mean = np.einsum("uij,uj->ui", J, mean_out)
    return Term(src.source, "B", cov, np.full(c_out.shape, np.inf), True, src.note, mean, src.short)


__all__ = [
    "ACC",
    "blocks_to_cov",
    "COLUMN",
    "coverage_factor",
    "coverage_probability",
    "force_term",
    "ForceSource",
    "levelling_moments",
    "levelling_term",
    "output_to_form_jacobian",
    "parameters_jacobian",
    "reported",
    "SHORT_JOINT_TILT",
    "SHORT_LEVELLING",
    "SHORT_NOISE_MODEL",
    "SHORT_PER_POSITION",
    "SHORT_RESIDUALS",
    "table_sources",
    "Term",
]
