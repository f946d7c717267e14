"""Physics layer: rotations, positions, schemes, least squares, the closed forms.

Sources: DESIGN §2.1-2.4 (the paper's eq. 5-9 and 17 with the errata of §2.3). Closed forms are
exact identities, so they are checked to 1e-12 (a few hundred ulps of the O(1) quantities).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mcal.errors import SchemeError
from mcal.physics.coefficients import (
    COEFFICIENTS,
    from_matrices,
    to_matrices,
    to_normalised,
    to_output,
)
from mcal.physics.model import (
    CONVENTIONS,
    lsq_estimate,
    noise_free_estimate,
    outputs,
    specific_forces,
)
from mcal.physics.positions import all_right_handed, position_matrix, specific_force
from mcal.physics.rotations import (
    _cos_sin,
    rotation_matrix,
    rotation_soa,
    rx,
    ry,
    rz,
    tilt_magnitude,
)
from mcal.physics.schemes import SCHEMES, build_scheme
from mcal.workflow.pilot import inference_problem

ARCSEC = np.pi / 648000


def random_unit(rng):
    return np.r_[rng.normal(0, 1e-3, 3), rng.normal(1, 1e-2, 3), rng.normal(0, 1e-3, 6)]


# --- rotations -------------------------------------------------------------------------------


def test_elementary_rotations_are_the_standard_right_handed_ones():
    a = 0.3
    c, s = np.cos(a), np.sin(a)
    np.testing.assert_allclose(rx(a), [[1, 0, 0], [0, c, -s], [0, s, c]], atol=1e-15)
    np.testing.assert_allclose(ry(a), [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-15)
    np.testing.assert_allclose(rz(a), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
    # Right-handed: a positive rotation about z carries x towards y.
    np.testing.assert_allclose(rz(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_rotation_is_the_product_rx_ry_rz_and_orthonormal():
    rng = np.random.default_rng(1)
    a, b, g = rng.uniform(-1, 1, (3, 20))
    R = rotation_matrix(a, b, g)
    for k in range(20):
        np.testing.assert_allclose(R[k], rx(a[k]) @ ry(b[k]) @ rz(g[k]), atol=1e-15)
        np.testing.assert_allclose(R[k] @ R[k].T, np.eye(3), atol=1e-15)
        assert np.linalg.det(R[k]) == pytest.approx(1.0, abs=1e-14)
    # The engine's layout holds the same numbers with the matrix axes first.
    np.testing.assert_array_equal(np.transpose(rotation_soa(a, b, g), (2, 0, 1)), R)


def test_half_angle_sines_and_cosines_are_within_a_few_ulp():
    """The engine's rotation (half_angle=True) against numpy's sin and cos: for tilt-sized
    angles cos to 1 ulp and sin to 3 ulp (measured against mpmath: cos correctly rounded,
    sin ≤ 2 ulp); any angle to 2 ulp of 1 absolute (4.4e-16; against mpmath 3.6e-16).
    """
    rng = np.random.default_rng(3)
    small = rng.normal(0.0, 5e-5, 20000)
    c, s = _cos_sin(small)
    assert np.all(np.abs(c - np.cos(small)) <= np.spacing(np.cos(small)))
    assert np.all(np.abs(s - np.sin(small)) <= 3 * np.spacing(np.abs(np.sin(small))))
    assert 1 - c[np.argmax(np.abs(small))] > 0  # the second-order term is kept
    large = rng.uniform(-np.pi, np.pi, 20000)
    c, s = _cos_sin(large)
    assert np.abs(c - np.cos(large)).max() <= 2 * np.spacing(1.0)
    assert np.abs(s - np.sin(large)).max() <= 2 * np.spacing(1.0)
    a, b, g = rng.normal(0.0, 5e-5, (3, 100))
    np.testing.assert_allclose(
        rotation_soa(a, b, g, half_angle=True), rotation_soa(a, b, g), atol=2 * np.spacing(1.0)
    )


def test_paper_errata_element_31():
    """DESIGN §2.3: element (3,1) of eq. 16 is −sinβ cosα cosγ + sinα sinγ (paper prints +)."""
    a, b, g = 0.1, 0.2, 0.3
    expected = -np.sin(b) * np.cos(a) * np.cos(g) + np.sin(a) * np.sin(g)
    assert rotation_matrix(a, b, g)[2, 0] == pytest.approx(expected, abs=1e-16)
    printed = np.sin(b) * np.cos(a) * np.cos(g) + np.sin(a) * np.sin(g)
    assert abs(rotation_matrix(a, b, g)[2, 0] - printed) > 0.1


def test_tilt_magnitude_is_the_angle_of_the_tilted_z_axis():
    a, b = 3e-6, -4e-6
    z = rotation_matrix(a, b, 0.7) @ [0, 0, 1]
    assert tilt_magnitude(a, b) == pytest.approx(np.arccos(np.clip(z[2], -1, 1)), rel=1e-6)
    assert tilt_magnitude(a, b) == pytest.approx(np.hypot(a, b), rel=1e-10)


# --- positions and schemes -------------------------------------------------------------------


def test_there_are_24_right_handed_codes_each_a_proper_rotation():
    codes = all_right_handed()
    assert len(codes) == 24 == len(set(codes))
    for code in codes:
        C = position_matrix(code)
        np.testing.assert_allclose(C.T @ C, np.eye(3))
        assert np.linalg.det(C) == pytest.approx(1.0)


def test_position_code_meaning():
    # UNW: x up, y north, z west -> specific force +g on x.
    np.testing.assert_array_equal(position_matrix("UNW")[:, 0], [0, 0, 1])
    np.testing.assert_array_equal(position_matrix("UNW")[:, 2], [-1, 0, 0])
    np.testing.assert_array_equal(specific_force("UNW"), [1, 0, 0])
    np.testing.assert_array_equal(specific_force("ESD"), [0, 0, -1])


def test_left_handed_code_is_rejected_naming_right_handed_alternatives():
    with pytest.raises(SchemeError) as e:
        position_matrix("UNE")  # the paper's "天北东" read literally
    msg = str(e.value)
    assert "left-handed" in msg
    for alt in ("DNE", "USE", "UNW"):
        assert alt in msg
        assert np.linalg.det(position_matrix(alt)) > 0


@pytest.mark.parametrize("code", ["UUN", "XNW", "UN", "UNWE"])
def test_malformed_codes_are_rejected(code):
    with pytest.raises(SchemeError):
        position_matrix(code)


def test_xu2019_scheme_has_the_paper_G_matrix():
    """Paper eq. 7: +x,+x,−x,−x,+y,+y,−y,−y,+z,+z,−z,−z (in g)."""
    G = np.repeat(np.vstack([np.eye(3), -np.eye(3)])[[0, 3, 1, 4, 2, 5]], 2, axis=0)
    np.testing.assert_array_equal(build_scheme("xu2019").U, G)


@pytest.mark.parametrize("name", list(SCHEMES))
def test_named_schemes_have_full_rank_and_each_axis_up_and_down(name):
    s = build_scheme(name)
    assert np.linalg.matrix_rank(s.A) == 4
    for axis in range(3):
        assert (s.U[:, axis] == 1).any() and (s.U[:, axis] == -1).any()
    np.testing.assert_allclose(s.H @ s.A, np.eye(4), atol=1e-14)


def test_rank_deficient_scheme_names_what_it_cannot_identify():
    with pytest.raises(SchemeError) as e:
        build_scheme(["UNW", "DNE", "NUE", "NDW"])  # z never up or down
    msg = str(e.value)
    assert "rank 3" in msg and "k1_z" in msg and "E_xz" in msg and "E_yz" in msg
    assert "k0_x" not in msg
    with pytest.raises(SchemeError, match="no positions"):
        build_scheme([])


# --- coefficient forms -----------------------------------------------------------------------


def test_forms_round_trip_and_meaning():
    rng = np.random.default_rng(2)
    c = random_unit(rng)
    n = to_normalised(c)
    np.testing.assert_allclose(to_output(n), c, rtol=1e-15)
    i = COEFFICIENTS.index
    assert n[i("k0_y")] == pytest.approx(c[i("k0_y")] / c[i("k1_y")])
    assert n[i("E_zx")] == pytest.approx(c[i("E_zx")] / c[i("k1_z")])
    k0, K = to_matrices(c)
    assert K[0, 2] == c[i("E_xz")] and K[2, 2] == c[i("k1_z")]
    np.testing.assert_array_equal(from_matrices(k0, K), c)


# --- least squares and closed forms ----------------------------------------------------------


@pytest.mark.parametrize("name", list(SCHEMES))
def test_body_convention_closed_form(name):
    """DESIGN §2.4: in the body convention k̂0 = k0 and K̂ = K Rᵀ exactly, for any full-rank
    scheme. Checked through the per-position outputs and eq. 9, to 1e-12."""
    rng = np.random.default_rng(3)
    s = build_scheme(name)
    for _ in range(5):
        c = random_unit(rng)
        a, b, g = rng.normal(0, 0.01, 3)
        R = rotation_soa(a, b, g)
        est = lsq_estimate(s, outputs(c, specific_forces(s, R, "body")))
        k0, K = to_matrices(c)
        k0_hat, K_hat = to_matrices(est)
        np.testing.assert_allclose(k0_hat, k0, atol=1e-12, rtol=0)
        np.testing.assert_allclose(K_hat, K @ rotation_matrix(a, b, g).T, atol=1e-12, rtol=0)


@pytest.mark.parametrize("convention", list(CONVENTIONS))
@pytest.mark.parametrize("name", list(SCHEMES))
def test_projection_equals_per_position_least_squares(name, convention):
    """The engine's shortcut F = H f gives the same estimate as outputs + eq. 9."""
    rng = np.random.default_rng(4)
    s = build_scheme(name)
    c = np.stack([random_unit(rng) for _ in range(7)], axis=1)
    R = rotation_soa(*rng.normal(0, 0.01, (3, 7)))
    full = lsq_estimate(s, outputs(c, specific_forces(s, R, convention)))
    np.testing.assert_allclose(noise_free_estimate(c, s, R, convention), full, atol=1e-14)


def _first_order(name, convention):
    """d(estimate)/d(alpha, beta) at zero tilt, by central differences, ndarray[12, 2]."""
    rng = np.random.default_rng(5)
    c = random_unit(rng)
    s = build_scheme(name)
    h = 1e-6
    J = []
    for k in range(2):
        d = np.zeros(3)
        d[k] = h
        plus = noise_free_estimate(c, s, rotation_soa(*d), convention)
        minus = noise_free_estimate(c, s, rotation_soa(*-d), convention)
        J.append((plus - minus) / (2 * h))
    return np.array(J).T, c


def test_level_convention_180_degree_pairs_cancel_first_order_on_E_and_k0():
    """DESIGN §2.4: each up/down orientation at headings 180° apart cancels the first-order
    tilt effect on bias and misalignment. Central differences with h = 1e-6 rad are exact
    to ~1e-10 for these smooth functions of unit size."""
    J, _ = _first_order("twelve-180", "level")
    assert np.abs(J[0:3]).max() < 1e-9  # k0
    assert np.abs(J[6:12]).max() < 1e-9  # E
    # ... while a repeated heading (xu2019 read in the level convention) shifts the bias.
    J_rep, c = _first_order("xu2019", "level")
    assert np.abs(J_rep[0:3]).max() > 0.1 * c[3]


def test_level_convention_twelve_90_balances_bias_but_moves_misalignments():
    J, c = _first_order("twelve-90", "level")
    assert np.abs(J[0:3]).max() < 1e-9
    # Every misalignment moves by ±k1/2 per rad of α at first order (approximately: k1 and E
    # of the random unit perturb it at the 1 % level).
    np.testing.assert_allclose(np.abs(J[6:12, 0]), 0.5, rtol=0.05)


def test_body_convention_first_order_on_misalignment_is_the_rotation():
    """K̂ = K Rᵀ: to first order the misalignments move by ≈ ±k1 per rad of tilt, the bias not
    at all, the scale factor only through the (small) misalignments — the paper's finding."""
    J, c = _first_order("xu2019", "body")
    assert np.abs(J[0:3]).max() < 1e-9  # bias untouched
    assert np.abs(J[3:6]).max() < 0.05  # scale factor: second order (only via E)
    assert np.abs(J[6:12]).max() > 0.9  # misalignment: first order, ≈ k1


def test_specific_force_magnitude_is_one_g_in_both_conventions():
    s = build_scheme("twentyfour")
    R = rotation_soa(0.01, -0.02, 0.5)
    for conv in CONVENTIONS:
        f = specific_forces(s, R, conv)
        np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-15)


def test_conventions_differ_only_in_order_of_C_and_R():
    s = build_scheme("twelve-180")
    a, b, g = 0.001, -0.002, 0.003
    R = rotation_matrix(a, b, g)
    Rs = rotation_soa(a, b, g)
    up = np.array([0, 0, 1.0])
    for p, code in enumerate(s.codes):
        C = position_matrix(code)
        np.testing.assert_allclose(specific_forces(s, Rs, "body")[p], R.T @ C.T @ up, atol=1e-15)
        np.testing.assert_allclose(specific_forces(s, Rs, "level")[p], C.T @ R.T @ up, atol=1e-15)


def test_all_pairs_of_positions_in_twentyfour_are_distinct():
    codes = SCHEMES["twentyfour"].codes
    for a, b in itertools.combinations(codes, 2):
        assert not np.array_equal(position_matrix(a), position_matrix(b))


@pytest.mark.parametrize("convention", ["body", "level"])
@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_the_tests_independent_forward_model_is_mcals(convention, scheme):
    """tests/forward.py (the test suite's generator, written from the definitions with scipy's
    rotations) and mcal's physics give the same outputs, and mcal's measurement simulator
    (analysis.validation.simulate_measurement, used by the attribution tests) its
    least-squares image: at tilts of up to 5° (large enough that the order of the rotations
    and every sign shows), to 1e-12."""
    from dataclasses import replace

    from mcal.analysis.attribution.validation import simulate_measurement
    from mcal.config import load_config
    from mcal.engine.simulate import Noise

    from . import forward
    from .conftest import base_config

    rng = np.random.default_rng(5)
    s = build_scheme(scheme)
    for _ in range(5):
        c = np.r_[rng.normal(0, 1e-3, 3), 1 + rng.normal(0, 1e-2, 3), rng.normal(0, 1e-3, 6)]
        angles = rng.uniform(-5, 5, 3) * np.pi / 180
        want = forward.outputs(c, s.codes, convention, angles)
        R = rotation_soa(*angles)
        got = outputs(c, specific_forces(s, R, convention))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    cfg = base_config(scheme=scheme, tilt={"convention": convention, "alpha": 0})
    problem = inference_problem(load_config(cfg))
    problem = replace(problem, noise=Noise())
    arcsec = rng.uniform(-3000, 3000, 3)
    _, raw = simulate_measurement(problem, c, arcsec, rng, raw=True)
    want = forward.outputs(c, s.codes, convention, arcsec * np.pi / 648000)
    np.testing.assert_allclose(raw, want, rtol=0, atol=1e-12)
