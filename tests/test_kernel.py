"""The engine's post-estimate kernel (mcal.engine.kernel): numba's compiled pass gives numpy's
numbers to the bit, and the choice between them follows its rule.

numba is in the test extras; without it the comparisons are skipped, the choice tests run.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mcal import errors
from mcal.engine import kernel
from mcal.engine.distributions import Normal, Uniform
from mcal.engine.simulate import BLOCK, Noise, TableErrors, _ConformityCounter, simulate
from mcal.engine.stats import PILOT, StreamingStats, tree_sum
from mcal.errors import ConfigError, MissingExtra

from .conftest import limit_edge_case
from .test_engine import ARCSEC, model

needs_numba = pytest.mark.skipif(not kernel.installed(), reason="numba is not installed")


def _tree_sum_by_the_docstring(row: list[float]) -> float:
    """stats.tree_sum's order of additions, one Python float at a time."""
    t = list(row)
    m = len(t)
    while m > 1:
        h = m // 2
        for j in range(h):
            t[j] = t[j] + t[j + h]
        if m % 2:
            t[h - 1] = t[h - 1] + t[2 * h]
        m = h
    return t[0]


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 9, 127, 128, 1000, 4097])
def test_tree_sum_follows_its_written_order_and_is_accurate(n):
    """tree_sum equals its documented order to the bit (Python floats are IEEE doubles) and is
    within the pairwise bound ⌈log₂ n⌉·ε·Σ|x| of the exactly rounded sum (math.fsum)."""
    rng = np.random.default_rng(n)
    x = rng.standard_normal((3, n)) * np.array([[1.0], [1e-6], [1e6]]) + np.array([[0], [1], [0]])
    got = tree_sum(x)
    for r in range(3):
        assert got[r] == _tree_sum_by_the_docstring(x[r].tolist())
        bound = max(math.ceil(math.log2(n)), 1) * np.finfo(float).eps * np.abs(x[r]).sum()
        assert abs(got[r] - math.fsum(x[r])) <= bound


def _same_result(a, b) -> None:
    """Every number of two SimulationResults equal, bit for bit."""
    for name in ("mean", "std", "minimum", "maximum", "max_abs", "hist_lo", "hist_hi"):
        np.testing.assert_array_equal(getattr(a.errors, name), getattr(b.errors, name), name)
    np.testing.assert_array_equal(a.errors.hist_counts, b.errors.hist_counts)
    for q in a.errors.quantiles:
        np.testing.assert_array_equal(a.errors.quantiles[q], b.errors.quantiles[q])
    np.testing.assert_array_equal(a.pass_count, b.pass_count)
    assert a.pass_all_count == b.pass_all_count
    for name in ("good_pass", "good_fail", "bad_pass", "bad_fail"):
        np.testing.assert_array_equal(getattr(a.conformity, name), getattr(b.conformity, name))
    np.testing.assert_array_equal(a.conformity.within_tolerance, b.conformity.within_tolerance)
    np.testing.assert_array_equal(a.conformity.within_outer, b.conformity.within_outer)


def _guarded(m):
    w = 0.2 * (m.upper - m.lower)
    return replace(
        m,
        accept_lower=m.lower + w,
        accept_upper=m.upper - w,
        outer_lower=m.lower - w,
        outer_upper=m.upper + w,
    )


CASES = {
    "fast, fixed true": model(Noise(white=1e-5)),
    "full, quantised": model(Noise(white=1e-5, quantization=1e-7), path="full"),
    "fast, drawn true, guarded": _guarded(
        model(Noise(white=2e-5), spread=(Uniform(-1e-4, 1e-4),) * 3 + (Normal(0, 4e-5),) * 9)
    ),
    "full, drift, drawn, normalised, table": replace(
        model(
            Noise(white=1e-5, quantization=1e-7, bias_drift=2e-6),
            path="full",
            spread=(Normal(0, 5e-5),) * 12,
            form="normalised",
            convention="level",
        ),
        table=TableErrors(setting=Normal(0, 3 * ARCSEC), gravity_u=1e-5),
    ),
}


@needs_numba
@pytest.mark.parametrize("case", list(CASES))
def test_numba_kernel_gives_numpy_numbers_to_the_bit(case):
    """simulate with kernel='numba' against 'numpy': every statistic, quantile, histogram
    count and conformity count identical (not close: equal), on both paths, fixed and drawn
    true values, simple and guarded rules; a short last block and chunks of several blocks
    (the kernel takes each block on its own)."""
    m = CASES[case]
    n = 5 * BLOCK + 1234
    ref = simulate(m, n, seed=3, kernel="numpy")
    assert ref.errors.quantile_method.startswith("histogram")
    _same_result(ref, simulate(m, n, seed=3, kernel="numba"))
    _same_result(ref, simulate(m, n, seed=3, kernel="numba", chunk=2 * BLOCK))
    if case.endswith("guarded"):  # the guarded statements are counted (within T ⊋ within T − w)
        within = ref.conformity.within_tolerance[:12]
        assert (within >= ref.pass_count).all() and (within > ref.pass_count).any()


@needs_numba
def test_numba_kernel_on_workers_gives_the_single_process_numbers():
    """Two worker processes with the kernel, against one process in numpy (merged exactly)."""
    m = CASES["fast, drawn true, guarded"]
    n = 40 * BLOCK
    _same_result(
        simulate(m, n, seed=5, kernel="numpy"), simulate(m, n, seed=5, kernel="numba", workers=2)
    )


@needs_numba
@pytest.mark.parametrize("drawn_true", [False, True])
def test_numba_kernel_counts_on_the_limits_are_numpys(drawn_true):
    """kernel.BlockPass on estimates and true values exactly on every limit and one ulp
    beyond (tests/conftest.limit_edge_case; numpy's counts there are checked against their
    definitions in test_engine) and, for the histogram's clipping, outside the pilot's range:
    the same counts, moments, extremes and histogram as numpy's update."""
    m, true, est = limit_edge_case(drawn_true)
    rng = np.random.default_rng(1)
    pilot = StreamingStats(12)
    pilot.update(rng.standard_normal((12, PILOT)) * 1e-6, np.array([PILOT]))  # narrow bins
    a, b = pilot.empty_like(), pilot.empty_like()
    ca, cb = _ConformityCounter(), _ConformityCounter()
    a.update(est - true, np.array([est.shape[1]]))
    ca.update(m, true, est)
    kernel.BlockPass(b, m).update(cb, true, est)
    ra, rb = a.result(), b.result()
    assert ra.hist_counts[:, 0].sum() > 0 and ra.hist_counts[:, -1].sum() > 0  # clipped
    for name in ("mean", "std", "minimum", "maximum"):
        np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name))
    np.testing.assert_array_equal(ra.hist_counts, rb.hist_counts)
    for name in ("passed", "good", "good_pass", "within_t", "within_outer"):
        np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name), name)
    assert ca.n == cb.n


@needs_numba
def test_kept_samples_run_in_numpy_with_the_same_numbers():
    """With the per-sample table kept the engine uses numpy (per-sample flags), whatever asked."""
    m = CASES["fast, fixed true"]
    a = simulate(m, 3 * BLOCK, seed=2, kernel="numba", keep_samples=True)
    _same_result(simulate(m, 3 * BLOCK, seed=2, kernel="numpy"), a)
    assert a.samples is not None and len(a.samples) == 3 * BLOCK


def test_the_kernel_choice_follows_its_rule(monkeypatch):
    """auto: numba when installed and loaded or at least MIN_BLOCKS blocks a worker;
    mcal.options(kernel) — MCAL_KERNEL for the command line — when the config says auto; a
    one-line error for an unknown kernel or numba missing."""
    from mcal import runtime

    monkeypatch.setattr(kernel, "_post", None)
    assert kernel.resolve("numpy", 10**6) == "numpy"
    assert kernel.resolve(None, 10) == "numpy"
    assert kernel.resolve("auto", kernel.MIN_BLOCKS - 1) == "numpy"
    expect = "numba" if kernel.installed() else "numpy"
    assert kernel.resolve("auto", kernel.MIN_BLOCKS) == expect  # (loads it)
    monkeypatch.setattr(kernel, "_post", None)
    assert kernel.resolve("auto", 2 * kernel.MIN_BLOCKS - 1, workers=2) == "numpy"
    assert kernel.resolve("auto", 2 * kernel.MIN_BLOCKS, workers=2) == expect
    monkeypatch.setattr(kernel, "_post", object())  # loaded in this process: any size
    assert kernel.resolve("auto", 1) == expect
    with runtime.options(kernel="numpy"):
        assert kernel.resolve("auto", kernel.MIN_BLOCKS) == "numpy"
        if kernel.installed():
            assert kernel.resolve("numba", 1) == "numba"  # the config's explicit choice wins
    monkeypatch.setenv("MCAL_KERNEL", "numpy")  # the API does not read the environment
    assert kernel.resolve("auto", 1) == expect
    with runtime.from_environment({"MCAL_KERNEL": "numpy"}):  # the command line's entry does
        assert kernel.resolve("auto", kernel.MIN_BLOCKS) == "numpy"
    allowed = "allowed: 'auto', 'numpy' or 'numba'$"
    with pytest.raises(ConfigError, match=r"^MCAL_KERNEL = 'fortran': " + allowed):
        runtime.from_environment({"MCAL_KERNEL": "fortran"})
    with pytest.raises(ConfigError, match=r"^mcal.options\(kernel\) = 'gpu': " + allowed):
        runtime.options(kernel="gpu")
    assert runtime.get("kernel") is None  # a refused option changes nothing
    monkeypatch.setitem(errors.EXTRAS, "fast", ("no_such_module_x",))
    with pytest.raises(MissingExtra, match=r"compute.kernel: numba needs no_such_module_x.*"):
        kernel.resolve("numba", 1)


def test_an_unknown_kernel_in_the_config_is_a_one_line_error():
    """compute.kernel is checked with the config: the key, the value and what is allowed."""
    from mcal.config import load_config

    from .conftest import base_config

    cfg = base_config()
    cfg["compute"] = {"kernel": "fortran"}
    allowed = "allowed: 'auto', 'numpy' or 'numba'$"
    with pytest.raises(ConfigError, match=r"compute\.kernel = 'fortran': " + allowed):
        load_config(cfg)


@needs_numba
def test_a_campaign_with_the_kernel_writes_the_numpy_summary(tmp_path):
    """mcal.run of a two-value sweep with its budgets under compute.kernel: numba against
    numpy: the summaries equal except the run's timing and the hash of the config's text
    (every statistic, risk and budget term to the bit, and the config's SHA-256)."""
    import mcal

    from .conftest import base_config

    def run(kernel):
        cfg = base_config(
            monte_carlo={"samples": 3 * BLOCK + 10, "budget_samples": 2 * BLOCK},
            sweep={"tilt": {"angle": "alpha", "values": [5, 40]}},
            compute={"kernel": kernel},
        )
        cfg["output"] = {"dir": str(tmp_path / "out"), "samples": False}
        del cfg["tilt"]["alpha"]
        summary = mcal.run(cfg).summary
        # the source's hash covers the compute section; the config's leaves it out
        return {k: v for k, v in summary.items() if k not in ("run_info", "source_sha256")}

    a, b = run("numpy"), run("numba")
    assert a == b
    assert len(a["results"]) == 2 and "budget" in a["results"][0]["coefficients"]["k1_x"]


def numba_installed_not_loaded(monkeypatch, load) -> None:
    """This process as a fresh one where numba is installed and its kernel not yet loaded,
    ``load`` standing for kernel.load (no MCAL_KERNEL, no earlier failure)."""
    monkeypatch.delenv("MCAL_KERNEL", raising=False)
    monkeypatch.setattr(kernel, "_post", None)
    monkeypatch.setattr(kernel, "_broken", False)
    monkeypatch.setattr(kernel, "installed", lambda: True)
    monkeypatch.setattr(kernel, "load", load)


def test_an_installed_numba_that_does_not_load_is_said_once_and_numpy_runs(monkeypatch):
    """numba importable but its kernel failing to load (a numpy it does not support, say):
    'auto' warns once and runs numpy (the same numbers); an explicit 'numba' is one line."""

    def broken():
        raise ImportError("Numba needs NumPy 2.3 or less")

    numba_installed_not_loaded(monkeypatch, broken)
    with pytest.warns(UserWarning, match=r"numba's kernel does not load \(ImportError: Numba"):
        assert kernel.resolve("auto", kernel.MIN_BLOCKS) == "numpy"
    assert kernel.resolve("auto", kernel.MIN_BLOCKS) == "numpy"  # no second attempt, no warning
    monkeypatch.setitem(errors.EXTRAS, "fast", ("numpy",))
    with pytest.raises(MissingExtra, match=r"^compute.kernel: numba is installed but its kernel"):
        kernel.resolve("numba", 1)
