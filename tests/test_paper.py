"""The seed paper's Table 1 (Xu et al. 2019), reproduced (DESIGN §2.6).

The table prints 8 decimals, so its values are known to ±5e-9; a column is reproduced when
every row is within 1e-8 (the printed precision) of the printed value.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from mcal.paper.reproduce import reproduce_table1
from mcal.paper.xu2019 import (
    CONFIG_NAME,
    K0_COLUMNS,
    K1_COLUMNS,
    PRINTED_PRECISION,
    data_path,
    errata_residuals,
    fit_misalignments,
    load_table1,
)
from mcal.physics.coefficients import AXES


@pytest.fixture(scope="module")
def rep():
    return reproduce_table1()


def test_bundled_table_is_the_papers_25_rows():
    t = load_table1()
    assert len(t) == 25
    assert t["tilt_arcsec"].tolist()[:3] == [1, 1.5, 10]
    assert t["tilt_arcsec"].iloc[-1] == 6000
    # Spot checks against the printed table.
    row = t.set_index("tilt_arcsec").loc[3700]
    assert row["rel_err_k1_x"] == -0.00032136 and row["rel_err_k0_z"] == 0.00019621


@pytest.mark.parametrize("column", K1_COLUMNS)
def test_scale_factor_columns_within_printed_precision(rep, column):
    dev = np.abs(rep.deviation[column].to_numpy())
    assert len(dev) == 25
    assert dev.max() < PRINTED_PRECISION


@pytest.mark.parametrize("axis", AXES)
def test_bias_columns_are_K0_relative_error_in_display_steps(rep, axis):
    """Each printed bias value is n steps of s with n = round(φ + r/s), r = −Δk1/(1+Δk1)."""
    column = f"rel_err_k0_{axis}"
    printed = rep.table[column].to_numpy()
    k1 = rep.mcal[f"rel_err_k1_{axis}"].to_numpy()
    exact = rep.exact_bias[column].to_numpy()
    # The cause: K0 = k0/k1 moves by exactly −Δk1/(1+Δk1) (closed form, to 1e-15).
    np.testing.assert_allclose(exact, -k1 / (1 + k1), atol=1e-15)
    d = rep.display[axis]
    n_printed = np.round(printed / d.step).astype(int)
    np.testing.assert_allclose(printed, n_printed * d.step, atol=PRINTED_PRECISION / 2)
    n_mcal = np.round(d.offset + exact / d.step).astype(int)
    np.testing.assert_array_equal(n_mcal, n_printed)
    assert np.abs(rep.deviation[column]).max() < PRINTED_PRECISION
    # The fitted steps are those DESIGN §2.6 reports (printed to 3 digits there).
    assert d.step == pytest.approx({"x": 7.26e-6, "y": 6.21e-6, "z": 7.85e-6}[axis], rel=1e-3)
    assert d.offset_range[0] < d.offset < d.offset_range[1]
    assert len(rep.causes[column]) == 25


def test_bias_in_output_units_is_exactly_invariant(rep):
    """With G's columns summing to zero, k̂0 = k0 in output units (DESIGN §2.6)."""
    assert np.abs(rep.output_bias[list(K0_COLUMNS)].to_numpy()).max() < 1e-12


def test_bundled_config_holds_the_fitted_misalignments():
    cfg = yaml.safe_load(data_path(CONFIG_NAME).read_text())
    fits = fit_misalignments()
    for f in fits.values():
        for name, value in zip(f.names, f.values, strict=True):
            assert cfg["unit"]["E"][name[2:]] == pytest.approx(value, rel=1e-12)
    assert cfg["scheme"] == "xu2019" and cfg["tilt"]["convention"] == "body"
    assert cfg["sweep"]["tilt"] == load_table1()["tilt_arcsec"].tolist()


def test_configs_folder_points_to_the_bundled_config():
    from pathlib import Path

    p = Path(__file__).parents[1] / "configs" / CONFIG_NAME
    assert p.read_text() == data_path(CONFIG_NAME).read_text()


def test_printed_element_31_of_eq16_cannot_fit_the_z_column():
    """DESIGN §2.3: with the printed (3,1) element the z scale-factor column cannot be fitted
    to better than 1e-7; the correct product fits it to the printed precision."""
    r = errata_residuals()
    assert r["correct"] < PRINTED_PRECISION
    assert r["printed"] > 1e-7


ARCSEC = np.pi / 648000


def _engine_value(rep, tilt, name):
    """E_ij at one of Table 1's tilts from the engine run (nominal + mean error)."""
    row = next(r for r in rep.summary["results"] if r["sweep_value"] == tilt)
    c = row["coefficients"][name]
    return c["nominal"] + c["mean_err"]


def test_claim_32_percent_at_1p5_arcsec(rep):
    """ "E_xz relative error 32 % at 1.5″" checked against the first-order closed form: a
    tilt θ moves an installation error by ≈ θ [rad] (K R^T with R ≈ I + [θ×], K ≈ I; the
    neglected terms are θ times the 0.003-0.007 misalignments, < 1 %), so the relative error
    at 1.5″ is ≈ 7.27e-6 / E_xz, nowhere near 32 %."""
    c = rep.claims["E_xz_32_percent"]
    e_xz = fit_misalignments()["x"].values[1]
    first_order = 1.5 * ARCSEC / abs(e_xz)
    assert abs(c["rel_err_at_1p5"]["E_xz"]) == pytest.approx(first_order, rel=0.01)
    # The engine's own calibration at the 1.5″ row gives the same shift (another code path:
    # simulated 12-position least squares, not the claim's matrix product). They agree to
    # 4.5e-8 relative (measured); 1e-6 leaves room and is 4 orders below what the claim needs.
    shift = _engine_value(rep, 1.5, "E_xz") - e_xz
    assert shift / e_xz == pytest.approx(c["rel_err_at_1p5"]["E_xz"], rel=1e-6)
    assert not c["reproduced"]
    # 32 % would need |E_xz| ≈ θ / 0.32; with it, the x scale-factor column misses the
    # paper's printed values by more than their precision (the table is the oracle).
    assert c["E_xz_needed"] == pytest.approx(1.5 * ARCSEC / 0.32, rel=0.01)
    assert c["x_column_residual_if_needed"] > PRINTED_PRECISION


def test_claim_misalignment_above_0p02_beyond_4000(rep):
    """ "Beyond 4000″ the misalignment exceeds 0.02": to first order E_ij(θ) = e_ij + θ, so
    E_xy (fitted e_xy ≈ 0.0033) crosses 0.02 at ≈ (0.02 − e_xy)/θ₁″ ≈ 3450″, before 4000″,
    and E_yz (e_yz ≈ 0.0003) at ≈ 4060″. Tolerance 3 %: the second-order terms measured at
    3000″ are 1 % of the first-order shift."""
    c = rep.claims["above_0p02_beyond_4000"]
    fits = fit_misalignments()
    e_xy, e_yz = fits["x"].values[0], fits["y"].values[1]
    crossing = c["crossings_arcsec"]
    assert crossing["E_xy"] == pytest.approx((0.02 - e_xy) / ARCSEC, rel=0.03)
    assert crossing["E_yz"] == pytest.approx((0.02 - e_yz) / ARCSEC, rel=0.03)
    assert c["first_crossing_name"] == "E_xy"
    # The engine's calibrations at Table 1's tilts bracket the crossing the same way.
    assert abs(_engine_value(rep, 3000, "E_xy")) < 0.02 < abs(_engine_value(rep, 3600, "E_xy"))
    assert abs(_engine_value(rep, 4000, "E_yz")) < 0.02 < abs(_engine_value(rep, 5000, "E_yz"))
    assert c["table_tilts_above"][:3] == [3600, 3700, 3800]
    assert max(abs(v) for v in c["at_4000"].values()) > 0.02  # the paper's statement holds
    assert not c["reproduced"]  # ... but not "only beyond 4000″"


def test_reproduction_matches_the_summary_of_the_campaign(rep):
    """The numbers come from the engine run of the bundled config, not a side calculation."""
    entries = rep.summary["results"]
    assert [e["sweep_value"] for e in entries] == load_table1()["tilt_arcsec"].tolist()
    for e, (_, row) in zip(entries, rep.mcal.iterrows(), strict=True):
        k1 = e["coefficients"]["k1_y"]
        assert k1["rel_mean_err"] == pytest.approx(row["rel_err_k1_y"], abs=1e-15)
    assert isinstance(rep.table, pd.DataFrame)
