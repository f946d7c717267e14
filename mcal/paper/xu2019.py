"""The seed paper's Table 1 (Xu et al. 2019), reproduced from the body-convention model.

What the table shows (DESIGN §2.6):

Scale factor (columns Δk1x, Δk1y, Δk1z)
    In the body convention ``K̂ = K Rᵀ`` exactly, so accelerometer i's relative scale-factor
    error is ``Σ_j (K_ij / k1_i) R_ij(θ, θ, θ) − 1``: linear in its two misalignments
    ``e_ij = E_ij / k1_i``. The paper does not publish them; :func:`fit_misalignments` fits
    them by least squares to the 25 rows of each column.

    For x the two regressors ``R_01 = −sinθ cosθ`` and ``R_02 = sinθ`` are nearly collinear,
    so the column pins ``e_xz − e_xy`` tightly (≈ 2.07e-5) and ``e_xy`` only through
    third-order terms; the fit reports this conditioning.

Bias (columns Δk0x, Δk0y, Δk0z)
    In output units the bias is exactly invariant (``k̂0 = k0``: G's columns sum to zero).
    The printed numbers are those of the bias in g, ``K0 = k0 / k1``, whose relative error is
    ``−Δk1 / (1 + Δk1)``, shown with a fixed display resolution: every printed value is an
    integer multiple n of a step s (≈ 7.26e-6, 6.21e-6, 7.85e-6 of K0 for x, y, z) with
    ``n = round(φ + r / s)`` for the exact relative error r and one offset φ per axis (the
    position of the true K0 between two display steps). :func:`fit_display` finds s and φ.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from ..physics.coefficients import AXES, E_POSITIONS, GROUPS
from ..physics.rotations import rotation_matrix

ARCSEC = np.pi / 648000.0
PRINTED_PRECISION = 1e-8  # the table prints 8 decimals
K1_COLUMNS = ("rel_err_k1_x", "rel_err_k1_y", "rel_err_k1_z")
K0_COLUMNS = ("rel_err_k0_x", "rel_err_k0_y", "rel_err_k0_z")
CONFIG_NAME = "xu2019-table1.yaml"


def data_path(name: str) -> Path:
    """The path of a data file shipped with the reproduction.

    Parameters
    ----------
    name : str
        The file's name in ``mcal/paper/data`` (``'table1.csv'``, …).

    Returns
    -------
    Path
    """
    return Path(str(resources.files("mcal.paper") / "data" / name))


def load_table1() -> pd.DataFrame:
    """The paper's Table 1 as printed (25 rows, tilt α = β = γ in arcsec)."""
    return pd.read_csv(data_path("xu2019_table1.csv"), comment="#")


def _rotations(tilt_arcsec: np.ndarray) -> np.ndarray:
    th = np.asarray(tilt_arcsec, dtype=float) * ARCSEC
    return rotation_matrix(th, th, th)  # [n, 3, 3]


@dataclass(frozen=True)
class MisalignmentFit:
    """Least-squares fit of the misalignments to one scale-factor column.

    Attributes
    ----------
    accelerometer : str
        'x', 'y' or 'z'.
    names : tuple[str, str]
        E.g. ('E_xy', 'E_xz').
    values : tuple[float, float]
        E / k1 [rad].
    max_residual : float
        Largest |model − printed| over the 25 rows.
    condition : float
        Condition number of the 25×2 regressor matrix.
    """

    accelerometer: str
    names: tuple[str, str]  # e.g. ('E_xy', 'E_xz')
    values: tuple[float, float]  # E / k1 [rad]
    max_residual: float  # largest |model − printed| over the 25 rows
    condition: float  # condition number of the 25×2 regressor matrix


def fit_misalignments(table: pd.DataFrame | None = None) -> dict[str, MisalignmentFit]:
    """Fit e_ij = E_ij / k1_i [rad] to Table 1's scale-factor columns.

    Model (body convention, α = β = γ = θ): ``Δk1_i/k1_i = R_ii − 1 + e_ij R_ij + e_ik R_ik``.

    Parameters
    ----------
    table : pandas.DataFrame, optional
        Table 1 as :func:`load_table1` reads it (default the shipped copy).

    Returns
    -------
    dict of str to MisalignmentFit
        Accelerometer ('x', 'y', 'z') to its fit: the two e [rad], the largest residual over
        the 25 rows and the regressors' condition number.

    References
    ----------
    Xu et al. 2019, Table 1.
    """
    t = load_table1() if table is None else table
    R = _rotations(t["tilt_arcsec"].to_numpy())
    out = {}
    for i, axis in enumerate(AXES):
        j, k = [a for a in range(3) if a != i]
        y = t[K1_COLUMNS[i]].to_numpy() - (R[:, i, i] - 1.0)
        X = np.column_stack([R[:, i, j], R[:, i, k]])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        resid = X @ coef - y
        out[axis] = MisalignmentFit(
            accelerometer=axis,
            names=(f"E_{axis}{AXES[j]}", f"E_{axis}{AXES[k]}"),
            values=(float(coef[0]), float(coef[1])),
            max_residual=float(np.abs(resid).max()),
            condition=float(np.linalg.cond(X)),
        )
    return out


def x_profile(e_xy: float, table: pd.DataFrame | None = None) -> tuple[float, float]:
    """The best e_xz and the largest residual of the x column with e_xy held
    fixed. The x column constrains e_xz − e_xy tightly and e_xy itself only weakly; this profile
    shows which e_xy the table allows (largest residual within the printed precision).

    Parameters
    ----------
    e_xy : float
        The value held [rad].
    table : pandas.DataFrame, optional
        Table 1 as :func:`load_table1` reads it (default the shipped copy).

    Returns
    -------
    e_xz, max_residual : float
        [rad], and the residual in Table 1's relative units.
    """
    t = load_table1() if table is None else table
    R = _rotations(t["tilt_arcsec"].to_numpy())
    y = t[K1_COLUMNS[0]].to_numpy() - (R[:, 0, 0] - 1.0) - e_xy * R[:, 0, 1]
    x = R[:, 0, 2]
    e_xz = float(x @ y / (x @ x))
    return e_xz, float(np.abs(e_xz * x - y).max())


def allowed_e_xy(table: pd.DataFrame | None = None, tol: float = PRINTED_PRECISION):
    """The interval of e_xy whose profile fit stays within a tolerance of
    every x row.

    Parameters
    ----------
    table : pandas.DataFrame, optional
        Table 1 as :func:`load_table1` reads it (default the shipped copy).
    tol : float
        The tolerance (default Table 1's printed precision).

    Returns
    -------
    lo, hi : float
        The interval [rad].
    """
    best = fit_misalignments(table)["x"].values[0]

    def excess(e):
        return x_profile(e, table)[1] - tol

    lo = brentq(excess, best - 0.05, best)
    hi = brentq(excess, best, best + 0.05)
    return float(lo), float(hi)


@dataclass(frozen=True)
class DisplayFit:
    """Display resolution of one printed bias column.

    Attributes
    ----------
    step : float
        S, relative to K0.
    offset : float
        Φ, in steps.
    offset_range : tuple[float, float]
        The φ interval consistent with all 25 rows.
    """

    step: float  # s, relative to K0
    offset: float  # φ, in steps
    offset_range: tuple[float, float]  # the φ interval consistent with all 25 rows


def fit_display(printed: np.ndarray, exact: np.ndarray) -> DisplayFit:
    """The display resolution of a printed bias column: step s and offset φ
    with ``printed = s · round(φ + exact / s)`` for all rows.

    s is the least-squares step over the nonzero printed values (each an integer multiple of s);
    φ is the middle of the interval that reproduces every row's integer.

    Parameters
    ----------
    printed : ndarray
        The column as printed.
    exact : ndarray
        The exact relative errors.

    Returns
    -------
    DisplayFit
        s (relative to K0), φ (in steps) and the φ interval consistent with every row.
    """
    nz = printed[printed != 0]
    s0 = np.min(np.abs(nz))
    n = np.round(nz / s0)
    step = float(np.sum(nz * n) / np.sum(n * n))
    counts = np.round(printed / step)
    # round(φ + r/s) = m  <=>  m − 1/2 <= φ + r/s < m + 1/2
    lo = np.max(counts - 0.5 - exact / step)
    hi = np.min(counts + 0.5 - exact / step)
    if not lo < hi:
        raise ValueError("no single display offset reproduces every row")
    return DisplayFit(step=step, offset=0.5 * (lo + hi), offset_range=(float(lo), float(hi)))


def displayed(exact: np.ndarray, fit: DisplayFit) -> np.ndarray:
    """The value the paper would print for an exact relative error.

    Parameters
    ----------
    exact : ndarray
        Exact relative errors.
    fit : DisplayFit
        The column's display resolution (:func:`fit_display`).

    Returns
    -------
    ndarray
        s · round(φ + exact / s).
    """
    return fit.step * np.round(fit.offset + np.asarray(exact) / fit.step)


@dataclass(frozen=True)
class Reproduction:
    """Table 1 side by side with mcal (frozen; consumed by the CLI and the report).

    Attributes
    ----------
    table : pd.DataFrame
        Printed.
    mcal : pd.DataFrame
        Mcal's numbers in the same columns (bias columns as displayed).
    exact_bias : pd.DataFrame
        Exact relative error of K0 before the display rounding.
    output_bias : pd.DataFrame
        Relative change of k0 in output units (identically 0).
    deviation : pd.DataFrame
        Mcal − printed.
    max_deviation : dict[str, float]
        Per column, the largest |mcal − printed|.
    fits : dict[str, MisalignmentFit]
        The misalignment fits per accelerometer.
    display : dict[str, DisplayFit]
        The bias columns' display resolution.
    causes : pd.DataFrame
        One sentence per bias cell.
    claims : dict[str, dict]
        The paper's claims checked.
    summary : dict
        The campaign's summary.json.
    """

    table: pd.DataFrame  # printed
    mcal: pd.DataFrame  # mcal's numbers in the same columns (bias columns as displayed)
    exact_bias: pd.DataFrame  # exact relative error of K0 before the display rounding
    output_bias: pd.DataFrame  # relative change of k0 in output units (identically 0)
    deviation: pd.DataFrame  # mcal − printed
    max_deviation: dict[str, float]
    fits: dict[str, MisalignmentFit]
    display: dict[str, DisplayFit]
    causes: pd.DataFrame  # one sentence per bias cell
    claims: dict[str, dict]
    summary: dict  # the campaign's summary.json


def _causes(exact: np.ndarray, fit: DisplayFit, printed: np.ndarray) -> list[str]:
    out = []
    for r, p in zip(exact, printed, strict=True):
        n = int(np.round(p / fit.step))
        x = fit.offset + r / fit.step
        if n == 0:
            out.append(f"0 steps: φ + r/s = {x:+.3f} rounds to 0 (|r| = {abs(r):.2e})")
        else:
            out.append(f"{n:+d} steps of {fit.step:.4e}: φ + r/s = {x:+.3f}")
    return out


def errata_residuals(table: pd.DataFrame | None = None) -> dict[str, float]:
    """The largest residual of the best z scale-factor fit with the
    correct element (3, 1) of R = Rx Ry Rz and with the element as printed in the paper's eq. 16
    (DESIGN §2.3).

    Parameters
    ----------
    table : pandas.DataFrame, optional
        Table 1 as :func:`load_table1` reads it (default the shipped copy).

    Returns
    -------
    dict of str to float
        ``'correct'`` and ``'printed'``: each fit's largest residual, in Table 1's relative
        units.

    References
    ----------
    Xu et al. 2019, eq. 16 and Table 1.
    """
    t = load_table1() if table is None else table
    th = t["tilt_arcsec"].to_numpy() * ARCSEC
    R = _rotations(t["tilt_arcsec"].to_numpy())
    printed = np.sin(th) * np.cos(th) ** 2 + np.sin(th) ** 2  # +sinβ cosα cosγ + sinα sinγ
    y = t[K1_COLUMNS[2]].to_numpy() - (R[:, 2, 2] - 1.0)
    out = {}
    for name, col in (("correct", R[:, 2, 0]), ("printed", printed)):
        X = np.column_stack([col, R[:, 2, 1]])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        out[name] = float(np.abs(X @ coef - y).max())
    return out


def _tilted(K: np.ndarray, tilt_arcsec: float) -> np.ndarray:
    """K̂ = K Rᵀ: the response the paper's body-convention tilt α = β = γ = θ gives [output/g]."""
    return K @ _rotations(np.array([tilt_arcsec]))[0].T


def _claim_32_percent(K: np.ndarray, table: pd.DataFrame, lo: float, hi: float) -> dict:
    """The first claim against the fitted response ``K`` (k1 = 1) and the e_xy interval
    [lo, hi] the table allows.
    """
    # Claim 1: "the relative error of E_xz reaches 32 % at 1.5″".
    K15 = _tilted(K, 1.5)
    rel = {
        n: float((K15[E_POSITIONS[n]] - K[E_POSITIONS[n]]) / K[E_POSITIONS[n]]) for n in GROUPS["E"]
    }
    shift_xz = K15[0, 2] - K[0, 2]
    needed = abs(shift_xz) / 0.32
    # The x column with |e_xz| = needed: e_xy follows from the pinned difference.
    diff = K[0, 2] - K[0, 1]
    needed_resid = min(x_profile(sign * needed - diff, table)[1] for sign in (1.0, -1.0))
    largest = max(rel, key=lambda k: abs(rel[k]))
    claim1 = {
        "claim": "E_xz relative error 32 % at 1.5″",
        "rel_err_at_1p5": rel,
        "reproduced": bool(abs(abs(rel["E_xz"]) - 0.32) < 0.005),
        "E_xz_needed": float(needed),
        "x_column_residual_if_needed": float(needed_resid),
        "e_xy_allowed": [lo, hi],
        "text": (
            f"not reproduced: with the fitted E_xz = {K[0, 2]:.6f} the 1.5″ tilt shifts it by "
            f"{shift_xz:.3e}, a relative error of {100 * rel['E_xz']:.2f} %. 32 % needs "
            f"|E_xz| ≈ {needed:.2e}, and then the x scale-factor column misses the printed "
            f"values by {needed_resid:.1e} (> their precision 1e-8): the table pins "
            f"e_xz − e_xy = {diff:.3e} and allows e_xy only in [{lo:.4f}, {hi:.4f}]. "
            f"No misalignment reaches 32 %: the largest is {largest} at "
            f"{100 * abs(rel[largest]):.2f} %."
        ),
    }
    return claim1


def _claim_beyond_4000(K: np.ndarray, table: pd.DataFrame, lo: float, hi: float) -> dict:
    """The second claim against the fitted response ``K`` and the e_xy interval [lo, hi]."""

    # Claim 2: "beyond 4000″ the misalignment exceeds 0.02".
    def worst(t):
        Kh = _tilted(K, t)
        return float(np.abs(Kh - np.diag(np.diag(Kh))).max())

    crossings = {}
    for name in GROUPS["E"]:

        def g(t, ij=E_POSITIONS[name]):
            return abs(_tilted(K, t)[ij]) - 0.02

        crossings[name] = float(brentq(g, 1.0, 20000.0)) if g(20000.0) > 0 else None
    first = min((v, k) for k, v in crossings.items() if v is not None)
    above = [float(t) for t in table["tilt_arcsec"].to_numpy() if worst(t) > 0.02]
    K4000 = _tilted(K, 4000.0)
    at4000 = {n: float(K4000[E_POSITIONS[n]]) for n in crossings}
    # E_xy ≈ e_xy + θ: its crossing over the e_xy interval the table allows (lo, hi above).
    span = []
    for e_xy in (lo, hi):
        Ke = K.copy()
        Ke[0, 1], Ke[0, 2] = e_xy, x_profile(e_xy, table)[0]
        span.append(
            float(
                brentq(
                    lambda t, Ke=Ke: abs(_tilted(Ke, t)[0, 1]) - 0.02,
                    1.0,
                    20000.0,
                )
            )
        )
    claim2 = {
        "claim": "misalignment above 0.02 beyond 4000″",
        "first_crossing_arcsec": first[0],
        "first_crossing_name": first[1],
        "crossings_arcsec": crossings,
        "table_tilts_above": above,
        "at_4000": at4000,
        "reproduced": bool(worst(4000.0) > 0.02 and first[0] > 3800.0),
        "E_xy_crossing_range_arcsec": sorted(span),
        "text": (
            f"partly reproduced: at 4000″ |E_xy| = {abs(at4000['E_xy']):.4f} > 0.02, and E_yz "
            f"crosses 0.02 at {crossings['E_yz']:.0f}″, just beyond 4000″; but E_xy already "
            f"exceeds 0.02 from {crossings['E_xy']:.0f}″, so Table 1's rows "
            f"{', '.join(f'{t:g}' for t in above if t < 4000)}″ are above the limit too. The "
            f"early crossing is E_xy's nominal (≈ {K[0, 1]:.4f}) added to the tilt; over the "
            f"e_xy interval the table allows, E_xy crosses between {min(span):.0f}″ and "
            f"{max(span):.0f}″."
        ),
    }
    return claim2


def claim_checks(
    fits: dict[str, MisalignmentFit], table: pd.DataFrame | None = None
) -> dict[str, dict]:
    """Check the seed paper's two claims with the fitted misalignments
    (k1 = 1).

    Parameters
    ----------
    fits : dict of str to MisalignmentFit
        :func:`fit_misalignments`.
    table : pandas.DataFrame, optional
        Table 1 (default the shipped copy).

    Returns
    -------
    dict of str to dict
        Per claim, what it says and what the table and the fits give.

    References
    ----------
    Xu et al. 2019, §3 and Table 1.
    """
    table = load_table1() if table is None else table
    K = np.eye(3)
    for f in fits.values():
        for name, v in zip(f.names, f.values, strict=True):
            K[E_POSITIONS[name]] = v

    lo, hi = allowed_e_xy(table)
    claim1 = _claim_32_percent(K, table, lo, hi)
    claim2 = _claim_beyond_4000(K, table, lo, hi)
    return {"E_xz_32_percent": claim1, "above_0p02_beyond_4000": claim2}


def compare_table1(result) -> Reproduction:
    """Compare a run of the bundled campaign (configs/xu2019-table1.yaml)
    with Table 1; :func:`mcal.paper.reproduce.reproduce_table1` runs it and calls this.

    Parameters
    ----------
    result : CampaignResult
        The run.

    Returns
    -------
    Reproduction
        Per column and row, mcal's value against the printed one, within the printed
        precision or not.
    """
    table = load_table1()
    samples = result.samples  # one noise-free calibration per sweep value
    assert samples is not None  # the reproduction config keeps its samples
    tilts = samples["sweep_value"].to_numpy()
    if not np.allclose(tilts, table["tilt_arcsec"].to_numpy()):
        raise RuntimeError("the bundled config's sweep differs from Table 1's tilts")
    mcal = pd.DataFrame({"tilt_arcsec": tilts})
    exact = pd.DataFrame({"tilt_arcsec": tilts})
    out_bias = pd.DataFrame({"tilt_arcsec": tilts})
    display, causes = {}, pd.DataFrame({"tilt_arcsec": tilts})
    for axis, k0c, k1c in zip(AXES, K0_COLUMNS, K1_COLUMNS, strict=True):
        mcal[k1c] = (samples[f"err_k1_{axis}"] / samples[f"true_k1_{axis}"]).to_numpy()
        r = (samples[f"err_k0_{axis}"] / samples[f"true_k0_{axis}"]).to_numpy()
        exact[k0c] = r
        # Output-unit bias k̂0 = K̂0 k̂1 against k0 = K0 k1: exactly invariant.
        k0_hat = samples[f"est_k0_{axis}"] * samples[f"est_k1_{axis}"]
        k0_true = samples[f"true_k0_{axis}"] * samples[f"true_k1_{axis}"]
        out_bias[k0c] = ((k0_hat - k0_true) / k0_true).to_numpy()
        fit = fit_display(table[k0c].to_numpy(), r)
        display[axis] = fit
        mcal[k0c] = displayed(r, fit)
        causes[k0c] = _causes(r, fit, table[k0c].to_numpy())
    columns = [c for c in table.columns if c != "tilt_arcsec"]
    mcal = mcal[["tilt_arcsec", *columns]]
    deviation = mcal.copy()
    deviation[columns] = mcal[columns].to_numpy() - table[columns].to_numpy()
    fits = fit_misalignments(table)
    return Reproduction(
        table=table,
        mcal=mcal,
        exact_bias=exact,
        output_bias=out_bias,
        deviation=deviation,
        max_deviation={c: float(np.abs(deviation[c]).max()) for c in columns},
        fits=fits,
        display=display,
        causes=causes,
        claims=claim_checks(fits, table),
        summary=result.summary,
    )


def format_comparison(rep: Reproduction) -> str:
    """The plain-text comparison ``mcal reproduce xu2019`` prints.

    Parameters
    ----------
    rep : Reproduction
        :func:`compare_table1`.

    Returns
    -------
    str
    """
    cols = [c for c in rep.table.columns if c != "tilt_arcsec"]
    short = {c: c.replace("rel_err_", "Δ") for c in cols}
    lines = [
        "Xu et al. 2019, Table 1: relative errors at tilt α = β = γ (paper | mcal), ×1e-8",
        "tilt[″] " + " ".join(f"{short[c]:>17}" for c in cols),
    ]
    for r in range(len(rep.table)):
        t = rep.table["tilt_arcsec"].iloc[r]
        cells = [
            f"{round(rep.table[c].iloc[r] * 1e8):7d}|{rep.mcal[c].iloc[r] * 1e8 + 0.0:9.1f}"
            for c in cols
        ]
        lines.append(f"{t:7g} " + " ".join(f"{x:>17}" for x in cells))
    lines.append("max|dev| " + " ".join(f"{rep.max_deviation[c]:>17.1e}" for c in cols))
    lines.append("")
    lines.append("Fitted misalignments (least squares on the scale-factor columns, k1 = 1):")
    for f in rep.fits.values():
        lines.append(
            f"  {f.names[0]} = {f.values[0]:+.8f}, {f.names[1]} = {f.values[1]:+.8f} rad  "
            f"(max residual {f.max_residual:.1e}, condition {f.condition:.0f})"
        )
    lines.append("Bias columns: K0 = k0/k1 relative error −Δk1/(1+Δk1), printed in steps:")
    for axis, d in rep.display.items():
        lines.append(
            f"  {axis}: step s = {d.step:.6e} of K0, offset φ = {d.offset:.3f} "
            f"(any φ in [{d.offset_range[0]:.3f}, {d.offset_range[1]:.3f}] fits all rows)"
        )
    lines.append(
        "  In output units the bias is exactly invariant: max |Δk0/k0| = "
        f"{np.abs(rep.output_bias[list(K0_COLUMNS)].to_numpy()).max():.1e}"
    )
    lines.append("")
    for c in rep.claims.values():
        lines.append(f"Claim '{c['claim']}': {c['text']}")
    return "\n".join(lines)
