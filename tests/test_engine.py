"""Engine: the vectorised, chunked Monte Carlo against plain loops and closed forms.

Tolerances: exact identities to 1e-12; Monte Carlo comparisons to 4 standard errors (a false
alarm rate of 6e-5 per comparison); the standard error of a sample variance s² is
s² √(2/(n−1)) for normal data.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

import mcal
from mcal.config import resolve
from mcal.engine.distributions import Fixed, Normal, TruncNormal, Uniform
from mcal.engine.simulate import BLOCK, Noise, SimulationModel, Tilt, simulate
from mcal.engine.stats import N_BINS, PILOT, StreamingStats
from mcal.physics.coefficients import COEFFICIENTS, convert
from mcal.physics.model import lsq_estimate
from mcal.physics.schemes import SCHEMES, build_scheme

from . import forward
from .conftest import base_config, limit_edge_case

ARCSEC = np.pi / 648000
NOMINAL = np.array([1e-3, -2e-3, 5e-4, 1.0, 1.01, 0.99, 2e-5, -1e-5, 1.5e-5, 5e-6, -2e-5, 1e-5])


def model(
    noise=Noise(),
    scheme="xu2019",
    convention="body",
    path="auto",
    spread=(None,) * 12,
    form="output",
    tilt=None,
):
    tilt = tilt or Tilt(
        convention,
        Normal(0, 20 * ARCSEC),
        Uniform(-30 * ARCSEC, 30 * ARCSEC),
        Normal(0, 5 * ARCSEC),
    )
    tol = np.array([1e-4] * 3 + [5e-5] * 3 + [6e-5] * 6)
    return SimulationModel(
        build_scheme(scheme),
        tilt,
        form,
        NOMINAL,
        spread,
        noise,
        np.r_[NOMINAL[:6] - tol[:6], -tol[6:]],
        np.r_[NOMINAL[:6] + tol[:6], tol[6:]],
        path,
    )


def naive_estimates(samples, m: SimulationModel) -> np.ndarray:
    """A plain loop: one calibration at a time from the sample table's tilt and truth,
    per-position outputs and numpy.linalg.lstsq (paper eq. 8-9). Returns [n, 12]."""
    s = m.scheme
    out = np.empty((len(samples), 12))
    for r, row in enumerate(samples.itertuples(index=False)):
        d = row._asdict()
        ang = [d[f"tilt_{a}_arcsec"] * ARCSEC for a in ("alpha", "beta", "gamma")]
        true = np.array([d[f"true_{c}"] for c in COEFFICIENTS])
        c_out = convert(true, m.form, "output")
        u = forward.outputs(c_out, s.codes, m.tilt.convention, ang)  # [P, 3], tests/forward.py
        M, *_ = np.linalg.lstsq(s.A, u, rcond=None)
        est_out = lsq_estimate(s, u)
        np.testing.assert_allclose(
            M[1:].T,
            np.array(
                [
                    [est_out[3], est_out[6], est_out[7]],
                    [est_out[8], est_out[4], est_out[9]],
                    [est_out[10], est_out[11], est_out[5]],
                ]
            ),
            atol=1e-13,
        )
        out[r] = convert(est_out, "output", m.form)
    return out


@pytest.mark.parametrize("case", range(6))
def test_vectorised_engine_matches_a_per_calibration_loop_on_random_configs(case):
    """Random scheme, convention, form, tilt and spread; noise-free so that every sample can
    be recomputed exactly by the loop (to 1e-12)."""
    rng = np.random.default_rng(100 + case)
    scheme = list(SCHEMES)[case % len(SCHEMES)]
    convention = ("body", "level")[case % 2]
    form = ("output", "normalised")[(case // 2) % 2]
    dists = [
        Normal(0, rng.uniform(1, 100) * ARCSEC),
        Uniform(-50 * ARCSEC, 80 * ARCSEC),
        TruncNormal(0, 30 * ARCSEC, -20 * ARCSEC, 40 * ARCSEC),
        Fixed(12 * ARCSEC),
    ]
    tilt = Tilt(convention, *(dists[k] for k in rng.permutation(4)[:3]))
    spread = tuple(Normal(0, 1e-4) if rng.random() < 0.5 else None for _ in range(12))
    m = model(scheme=scheme, convention=convention, form=form, tilt=tilt, spread=spread)
    res = simulate(m, 300, seed=case, keep_samples=True)
    est = res.samples[[f"est_{c}" for c in COEFFICIENTS]].to_numpy()
    np.testing.assert_allclose(est, naive_estimates(res.samples, m), atol=1e-12, rtol=0)
    err = res.samples[[f"err_{c}" for c in COEFFICIENTS]].to_numpy()
    true = res.samples[[f"true_{c}" for c in COEFFICIENTS]].to_numpy()
    np.testing.assert_array_equal(err, est - true)


def test_fast_path_agrees_with_full_per_position_path():
    """White noise + bias drift: the fast path draws the estimate noise with covariance
    σ²(AᵀA)⁻¹ + σ_d²(HD)(HD)ᵀ; the full path forms 12 noisy outputs and solves eq. 9.
    Means and standard deviations agree within 4 Monte Carlo standard errors."""
    noise = Noise(white=2e-5, bias_drift=1e-5)
    n = 40000
    fast = simulate(model(noise, path="fast"), n, seed=1).errors
    full = simulate(model(noise, path="full"), n, seed=2).errors
    se_mean = np.hypot(fast.std, full.std) / np.sqrt(n)
    assert np.all(np.abs(fast.mean - full.mean) < 4 * se_mean)
    se_std = np.hypot(fast.std, full.std) / np.sqrt(2 * (n - 1))
    assert np.all(np.abs(fast.std - full.std) < 4 * se_std)


def test_noise_covariance_is_sigma2_AtA_inv():
    """DESIGN §2.5 oracle: with white noise only and no tilt, the estimate errors of each
    accelerometer have covariance σ²(AᵀA)⁻¹ (4×4: bias and the three responses). Checked on
    the full per-position path, entry by entry within 4 standard errors."""
    sigma, n = 3e-5, 40000
    tilt = Tilt("body", Fixed(0), Fixed(0), Fixed(0))
    m = model(Noise(white=sigma), scheme="twelve-90", tilt=tilt, path="full")
    res = simulate(m, n, seed=3, keep_samples=True)
    theory = sigma**2 * m.scheme.AtA_inv
    for acc, names in {
        "x": ["k0_x", "k1_x", "E_xy", "E_xz"],
        "y": ["k0_y", "E_yx", "k1_y", "E_yz"],
        "z": ["k0_z", "E_zx", "E_zy", "k1_z"],
    }.items():
        e = res.samples[[f"err_{c}" for c in names]].to_numpy()
        cov = np.cov(e.T)
        # SE of a covariance entry: sqrt((Σ_ii Σ_jj + Σ_ij²) / n)
        se = np.sqrt((np.outer(np.diag(theory), np.diag(theory)) + theory**2) / n)
        assert np.all(np.abs(cov - theory) < 4 * se), acc


def test_quantisation_adds_sheppard_variance():
    """Rounding to a resolution q with white noise σ ≫ q adds q²/12 per output (Sheppard), so
    the bias std becomes sqrt((σ² + q²/12)(AᵀA)⁻¹[0,0]); within 4 standard errors."""
    sigma, q, n = 2e-5, 3e-5, 40000
    tilt = Tilt("body", Fixed(0), Fixed(0), Fixed(0))
    m = model(Noise(white=sigma, quantization=q), tilt=tilt)
    assert m.resolved_path == "full"
    res = simulate(m, n, seed=4)
    expected = np.sqrt((sigma**2 + q**2 / 12) * m.scheme.AtA_inv[0, 0])
    assert np.all(np.abs(res.errors.std[:3] - expected) < 4 * expected / np.sqrt(2 * n))


@pytest.mark.parametrize("path", ["fast", "full"])
def test_same_seed_same_numbers_whatever_the_chunk(path):
    m = model(
        Noise(white=1e-5, bias_drift=2e-6), path=path, spread=(Normal(0, 1e-5),) * 3 + (None,) * 9
    )
    n = 3 * BLOCK + 123  # a partial last block
    runs = [simulate(m, n, seed=11, chunk=c, keep_samples=True) for c in (BLOCK, 2 * BLOCK, 10**6)]
    for r in runs[1:]:
        for field in ("mean", "std", "minimum", "maximum", "max_abs"):
            np.testing.assert_array_equal(getattr(r.errors, field), getattr(runs[0].errors, field))
        for p in runs[0].errors.quantiles:
            np.testing.assert_array_equal(r.errors.quantiles[p], runs[0].errors.quantiles[p])
        np.testing.assert_array_equal(r.pass_count, runs[0].pass_count)
        assert r.samples.equals(runs[0].samples)
    other = simulate(m, n, seed=12)
    assert not np.array_equal(other.errors.mean, runs[0].errors.mean)


def test_streaming_statistics_match_numpy_on_the_samples():
    """Mean and std from the block merge equal numpy's on the kept samples (to 1e-12
    relative); the histogram quantiles are within one bin of numpy's exact quantiles."""
    m = model(Noise(white=1e-5), spread=(Uniform(-1e-5, 1e-5),) * 12)
    res = simulate(m, 5 * BLOCK + 7, seed=5, keep_samples=True)
    err = res.samples[[f"err_{c}" for c in COEFFICIENTS]].to_numpy()
    np.testing.assert_allclose(res.errors.mean, err.mean(axis=0), rtol=1e-10, atol=1e-20)
    np.testing.assert_allclose(res.errors.std, err.std(axis=0, ddof=1), rtol=1e-12)
    np.testing.assert_array_equal(res.errors.max_abs, np.abs(err).max(axis=0))
    width = (res.errors.hist_hi - res.errors.hist_lo) / N_BINS
    for p, q in res.errors.quantiles.items():
        assert np.all(np.abs(q - np.quantile(err, p, axis=0)) <= width)
    # Pass counts and the conformity table agree with the per-sample flags.
    np.testing.assert_array_equal(
        res.pass_count, res.samples[[f"pass_{c}" for c in COEFFICIENTS]].sum().to_numpy()
    )
    assert res.pass_all_count == res.samples["pass_all"].sum()
    c = res.conformity
    np.testing.assert_array_equal(c.good_pass + c.good_fail + c.bad_pass + c.bad_fail, res.n)


def test_an_empty_accumulator_travels_small_and_unpickles_equal():
    """An engine task's empty accumulator (empty_like, all-zero histogram) pickles to a few kB
    (its histogram as a shape; 200 kB before) and comes back with the same bins and a zero
    histogram of the same dtype; a filled one round-trips unchanged."""
    import pickle

    rng = np.random.default_rng(3)
    full = StreamingStats(12)
    x = rng.normal(size=(12, 2 * PILOT))
    full.update(x, np.array([PILOT, PILOT]))
    empty = full.empty_like()
    assert len(pickle.dumps(empty)) < 10_000 < len(pickle.dumps(full))
    back = pickle.loads(pickle.dumps(empty))
    assert back._hist.dtype == full._hist.dtype and not back._hist.any()
    assert back._hist.shape == full._hist.shape
    assert np.array_equal(back._lo, full._lo) and np.array_equal(back._scale, full._scale)
    again = pickle.loads(pickle.dumps(full))
    assert np.array_equal(again._hist, full._hist)


def test_small_runs_use_exact_quantiles():
    s = StreamingStats(2)
    x = np.random.default_rng(0).normal(size=(2, PILOT - 1))
    s.update(x, np.array([PILOT - 1]))
    r = s.result()
    assert r.quantile_method == "exact"
    np.testing.assert_array_equal(r.quantiles[0.025], np.quantile(x, 0.025, axis=1))


def test_equal_tilt_draws_one_angle_for_all_three():
    tilt = Tilt(
        "body", Normal(0, 10 * ARCSEC), Normal(0, 10 * ARCSEC), Normal(0, 10 * ARCSEC), equal=True
    )
    res = simulate(model(tilt=tilt), 100, seed=0, keep_samples=True)
    s = res.samples
    assert s["tilt_alpha_arcsec"].std() > 1
    np.testing.assert_array_equal(s["tilt_alpha_arcsec"], s["tilt_beta_arcsec"])
    np.testing.assert_array_equal(s["tilt_alpha_arcsec"], s["tilt_gamma_arcsec"])


def test_distributions_sample_what_they_say():
    rng = np.random.default_rng(9)
    n = 200000
    x = TruncNormal(1.0, 2.0, 0.0, 3.0).sample(rng, n)
    assert x.min() >= 0 and x.max() <= 3
    # Mean of N(1, 2) truncated to [0, 3]: μ + σ(φ(a) − φ(b))/(Φ(b) − Φ(a)), a=−0.5, b=1.
    from scipy.stats import truncnorm

    assert x.mean() == pytest.approx(
        truncnorm(-0.5, 1.0, loc=1, scale=2).mean(), abs=4 * 0.9 / n**0.5
    )
    u = Uniform(-2, 5).sample(rng, n)
    assert u.min() >= -2 and u.max() <= 5
    assert u.mean() == pytest.approx(1.5, abs=4 * 7 / np.sqrt(12 * n))
    assert Normal(3, 0.5).sample(rng, n).std() == pytest.approx(0.5, rel=4 / np.sqrt(2 * n))


def test_api_result_has_the_design_columns():
    result = mcal.run(mcal.load_config(base_config()))
    cols = list(result.samples.columns)
    assert cols[:3] == ["tilt_alpha_arcsec", "tilt_beta_arcsec", "tilt_gamma_arcsec"]
    for c in COEFFICIENTS:
        for kind in ("true", "est", "err", "pass"):
            assert f"{kind}_{c}" in cols
    assert cols[-1] == "pass_all"
    assert result.samples["pass_all"].dtype == bool
    assert len(result.samples) == 2000


def test_samples_off_keeps_no_table_and_same_summary():
    on = mcal.run(mcal.load_config(base_config()))
    off_cfg = base_config()
    off_cfg["output"] = {"samples": False}
    off = mcal.run(mcal.load_config(off_cfg))
    assert off.samples is None
    assert on.summary["results"] == off.summary["results"]


def test_sweep_gives_one_entry_per_value_in_order():
    cfg = base_config(
        tilt={"convention": "body", "equal": 0}, sweep={"tilt": [100, 1, 10]}, noise={"white": 0.0}
    )
    cfg["monte_carlo"] = {"samples": 3}
    result = mcal.run(mcal.load_config(cfg))
    entries = result.summary["results"]
    assert [e["sweep_value"] for e in entries] == [100, 1, 10]
    assert result.samples["sweep_value"].tolist() == [100] * 3 + [1] * 3 + [10] * 3
    np.testing.assert_allclose(result.samples["tilt_beta_arcsec"], result.samples["sweep_value"])
    # Larger tilt, larger misalignment error (first order in θ).
    e = [abs(x["coefficients"]["E_xy"]["mean_err"]) for x in entries]
    assert e[1] < e[2] < e[0]


@pytest.mark.parametrize("path", ["fast", "full"])
def test_workers_give_bit_identical_numbers(path):
    """The same run on 1 and 2 worker processes (and with another chunk): every statistic and
    count identical to the bit.
    """
    from mcal.config import load_config
    from mcal.engine.simulate import BLOCK, MIN_BLOCKS_PER_WORKER, simulate

    from .conftest import base_config

    cfg = base_config(
        noise={"white": 1e-5, "quantization": 1e-6 if path == "full" else 0.0},
        monte_carlo={"path": path},
        unit={**base_config()["unit"], "spread": {"E": {"dist": "normal", "sigma": 1e-5}}},
    )
    m = resolve.engine_model(load_config(cfg))
    n = (2 * MIN_BLOCKS_PER_WORKER + 3) * BLOCK - 77
    a = simulate(m, n, 3, workers=1)
    b = simulate(m, n, 3, workers=2)
    c = simulate(m, n, 3, workers=2, chunk=3 * BLOCK, keep_samples=True)
    for r in (b, c):
        for k in ("mean", "std", "minimum", "maximum", "hist_counts"):
            assert np.array_equal(getattr(a.errors, k), getattr(r.errors, k)), k
        for q in a.errors.quantiles:
            assert np.array_equal(a.errors.quantiles[q], r.errors.quantiles[q])
        assert np.array_equal(a.pass_count, r.pass_count)
        assert np.array_equal(a.conformity.good_pass, r.conformity.good_pass)
    assert len(c.samples) == n


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc")
def test_finding_glibcs_mallopt_starts_no_process(monkeypatch):
    """glibc is opened by its soname: ctypes.util.find_library('c') runs `ldconfig -p` in a
    subprocess, which cost each pool worker 10 ms of its first task."""
    import subprocess

    from mcal.engine import allocator

    def refuse(*args, **kwargs):
        raise AssertionError(f"a subprocess was started: {args}")

    monkeypatch.setattr(subprocess.Popen, "__init__", refuse)
    allocator._mallopt.cache_clear()
    try:
        assert allocator._mallopt() is not None
    finally:
        allocator._mallopt.cache_clear()


def test_the_allocator_is_tuned_only_in_mcals_own_processes_unless_asked(monkeypatch):
    """mallopt is called in a process mcal owns (the command line, a pool or Dask worker),
    never in an API user's interpreter unless mcal.options(malloc_tuning=True) asks, and
    nowhere with malloc_tuning=False — also not in a pool worker, which takes the caller's
    options. (That the thresholds keep the heap is tests/test_inference.py's page-fault test.)
    """
    import mcal
    from mcal import runtime
    from mcal.engine import allocator
    from mcal.parallel import pmap

    calls = []
    monkeypatch.setattr(allocator, "_mallopt", lambda: lambda p, v: calls.append(p) or 1)

    def tuned(fn) -> bool:
        calls.clear()
        fn()
        return bool(calls)

    assert not runtime.owned()  # the test process is an API user's
    assert not tuned(allocator.keep_freed_memory)
    assert not tuned(lambda: simulate(model(), 100, seed=1))
    with mcal.options(malloc_tuning=True):
        assert tuned(lambda: simulate(model(), 100, seed=1))
    assert not tuned(allocator.keep_freed_memory)  # the block ended
    with runtime.owning():
        assert tuned(allocator.keep_freed_memory)
        with mcal.options(malloc_tuning=False):
            assert not tuned(allocator.keep_freed_memory)
    assert not runtime.owned()
    # a pool worker is mcal's own and takes the caller's options
    assert pmap(_worker_tunes, [0, 1], 2) == [True, True]
    with mcal.options(malloc_tuning=False):
        assert pmap(_worker_tunes, [0, 1], 2) == [False, False]


def _worker_tunes(_) -> bool:
    from mcal import runtime

    return runtime.owned() and runtime.tune_allocator()


def test_worker_tasks_are_sized_by_count_and_by_a_minimum_of_blocks():
    """simulate.task_chunks: about TASKS_PER_WORKER tasks a worker, none under
    MIN_TASK_BLOCKS blocks (~0.1 s), at most four blocks when the samples travel back."""
    from mcal.engine.simulate import MIN_TASK_BLOCKS, TASKS_PER_WORKER, task_chunks

    # the rule's properties over a grid of runs, whatever the two constants are tuned to
    for n_chunks in (1, 3, 15, 60, 243, 977, 4000):
        for workers in (1, 2, 3, 8):
            for per_chunk in (1, 2, 4, 16):
                k = task_chunks(n_chunks, workers, per_chunk, False)
                tasks = -(-n_chunks // k)
                assert k * per_chunk >= MIN_TASK_BLOCKS or k == 1 and per_chunk >= MIN_TASK_BLOCKS
                assert tasks <= TASKS_PER_WORKER * workers  # never more than that many
                if k > 1 and k * per_chunk > MIN_TASK_BLOCKS:  # and no fewer, where it binds
                    assert -(-n_chunks // (k - 1)) > TASKS_PER_WORKER * workers
                kept = task_chunks(n_chunks, workers, per_chunk, True)
                assert kept * per_chunk <= max(4, per_chunk)  # kept samples: ≤ 4 blocks a task
    # the measured choices (module comments of mcal.engine.simulate)
    assert task_chunks(60, 2, 1, False) == 16  # 10⁶ samples: 4 tasks, not 8 of 7.5 blocks
    assert task_chunks(243, 2, 1, False) == 31  # 4·10⁶ samples: 8 tasks of ~31 blocks
    assert task_chunks(15, 2, 4, False) == 4  # 60 blocks in chunks of 4: 16 blocks a task
    assert task_chunks(243, 2, 1, True) == 4
    assert task_chunks(3, 2, 1, False) == 16  # fewer blocks than one task: one task


def test_a_runs_last_tasks_shrink_so_that_the_workers_end_together():
    """simulate.task_sizes: every chunk once, in order; tasks of task_chunks' size first, and
    where those are at least twice MIN_TASK_BLOCKS, shrinking at the end to what is left over
    2·workers, down to MIN_TASK_BLOCKS (only the last one under it). Smaller tasks, equal ones
    as before (4·10⁶ samples: 8 of ~31 blocks), and kept samples' tasks of four blocks."""
    from mcal.engine.simulate import MIN_TASK_BLOCKS, task_chunks, task_sizes

    for n_chunks in (1, 3, 15, 60, 243, 487, 977, 4000):
        for workers in (1, 2, 3, 8):
            for per_chunk in (1, 2, 4, 16):
                sizes = task_sizes(n_chunks, workers, per_chunk, False)
                k = task_chunks(n_chunks, workers, per_chunk, False)
                small = -(-MIN_TASK_BLOCKS // per_chunk)
                assert sum(sizes) == n_chunks and min(sizes) >= 1
                assert sizes == sorted(sizes, reverse=True) and sizes[0] == min(k, n_chunks)
                assert all(x >= small for x in sizes[:-1])
                if k < 2 * small:  # equal tasks, the last one what is left
                    assert sizes[:-1] == [k] * (len(sizes) - 1)
                    continue
                left = n_chunks
                for x in sizes:
                    assert min(small, left) <= x <= k  # none under the minimum but the rest
                    # a shrunk task is at most half a worker's share of what is left (so the
                    # others never wait long for it), and at least nearly that (no more
                    # tasks than it takes)
                    if x < k:
                        assert x <= max(small, math.ceil(left / (2 * workers)))
                    assert x >= min(k, left // (2 * workers), left)
                    left -= x
                assert sizes[-1] <= small  # the workers end within a small task
    assert task_sizes(243, 2, 1, False) == [31] * 7 + [26]  # 4·10⁶ samples: as before
    assert task_sizes(927, 2, 1, False)[:5] == [116] * 5  # 1.6·10⁷: ~1 s tasks first
    assert task_sizes(927, 2, 1, False)[-4:] == [16, 16, 16, 12]
    assert set(task_sizes(243, 2, 1, True)[:-1]) == {4}


def test_shrinking_tasks_give_the_one_process_numbers(monkeypatch):
    """The run split into shrinking tasks (MIN_TASK_BLOCKS made 2 blocks so that 45 blocks
    shrink) gives one process's numbers to the bit, on the fast path."""
    from mcal.config import load_config
    from mcal.engine import simulate as sim

    from .conftest import base_config

    cfg = base_config(
        noise={"white": 1e-5},
        unit={**base_config()["unit"], "spread": {"E": {"dist": "normal", "sigma": 1e-5}}},
    )
    m = resolve.engine_model(load_config(cfg))
    n = 45 * sim.BLOCK - 5
    a = sim.simulate(m, n, 4, workers=1)
    monkeypatch.setattr(sim, "MIN_TASK_BLOCKS", 2)
    assert len(set(sim.task_sizes(44, 2, 1, False))) > 2  # shrinking here
    b = sim.simulate(m, n, 4, workers=2)
    for k in ("mean", "std", "minimum", "maximum", "hist_counts"):
        assert np.array_equal(getattr(a.errors, k), getattr(b.errors, k)), k
    assert np.array_equal(a.pass_count, b.pass_count)
    for name in ("good_pass", "good_fail", "bad_pass", "bad_fail"):
        assert np.array_equal(getattr(a.conformity, name), getattr(b.conformity, name))


@pytest.mark.parametrize("drawn_true", [False, True])
def test_conformity_counts_at_the_limits_follow_their_definitions(drawn_true):
    """The engine's counts (simulate._ConformityCounter) on estimates and true values placed
    exactly on every limit and one ulp beyond it, under a guarded rule (acceptance T ∓ w,
    outer T ± w), against each count's definition evaluated sample by sample in Python:
    passed = estimate within the acceptance limits (inclusive); good = true value within the
    tolerance (inclusive); good_pass = the joint event good ∧ passed; index 12 the same events
    jointly over all 12 coefficients; within_tolerance / within_outer = estimate within T / T ± w.
    Exact integer counts: nothing to tolerate."""
    from mcal.engine.simulate import _ConformityCounter

    m, true, est = limit_edge_case(drawn_true)
    lo, hi = m.lower, m.upper
    alo, ahi, olo, ohi = m.accept_lower, m.accept_upper, m.outer_lower, m.outer_upper
    n = est.shape[1]
    counter = _ConformityCounter()
    passed, p_all = counter.update(m, true, est)
    res = counter.result(m)

    def inside(x, a, b):
        return a <= x <= b

    t = np.broadcast_to(true, est.shape)
    ok_pass = [[inside(est[c, j], alo[c], ahi[c]) for j in range(n)] for c in range(12)]
    ok_good = [[inside(t[c, j], lo[c], hi[c]) for j in range(n)] for c in range(12)]
    ok_tol = [[inside(est[c, j], lo[c], hi[c]) for j in range(n)] for c in range(12)]
    ok_out = [[inside(est[c, j], olo[c], ohi[c]) for j in range(n)] for c in range(12)]

    def count(rows):
        per = [sum(r) for r in rows]
        return np.array(per + [sum(all(r[j] for r in rows) for j in range(n))])

    joint = [
        [a and b for a, b in zip(p, g, strict=True)] for p, g in zip(ok_pass, ok_good, strict=True)
    ]
    np.testing.assert_array_equal(counter.passed, count(ok_pass))
    np.testing.assert_array_equal(counter.good, count(ok_good))
    np.testing.assert_array_equal(res.good_pass, count(joint))
    # index 12: good on every coefficient ∧ passed on every coefficient, counted directly
    g_all = [all(ok_good[c][j] for c in range(12)) for j in range(n)]
    p_all_ref = [all(ok_pass[c][j] for c in range(12)) for j in range(n)]
    assert res.good_pass[12] == sum(a and b for a, b in zip(g_all, p_all_ref, strict=True))
    np.testing.assert_array_equal(res.within_tolerance, count(ok_tol))
    np.testing.assert_array_equal(res.within_outer, count(ok_out))
    np.testing.assert_array_equal(res.bad_pass, count(ok_pass) - count(joint))
    np.testing.assert_array_equal(passed, np.array(ok_pass))
    np.testing.assert_array_equal(p_all, np.array(p_all_ref))
    assert 0 < counter.passed[12] < n  # the edges bite: neither every sample nor none
    if drawn_true:  # and both wrong decisions occur
        assert res.bad_pass[:12].sum() > 0 and res.good_fail[:12].sum() > 0


def test_a_pool_worker_keeps_to_one_blas_thread_and_the_caller_keeps_its_own():
    """Each pool worker has a core; OpenBLAS's threads on top contended with the other
    worker (docs/performance.md). A worker's BLAS libraries report one thread; the calling
    process's are as they were."""
    from threadpoolctl import threadpool_info

    from mcal.parallel import pmap

    before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert before, "numpy's BLAS is loaded in this process"
    assert pmap(_blas_threads, [0, 1], 2) == [[1] * len(before)] * 2
    assert [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"] == before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers and /proc: Linux")
def test_a_forked_worker_starts_no_blas_threads_and_the_caller_gets_its_own_back():
    """OpenBLAS restarts its thread pool after a fork on the next openblas_set_num_threads,
    even one that sets the count it has, and the new threads spin for ~0.1 s: in a fresh
    worker, every task's threadpool_limits(1) did that (3 threads, the first block 0.12 s
    instead of 0.035 s; scripts/first_blocks.py). The parent holds its BLAS to one thread while
    the pool lives, the worker inherits it and sets nothing: after tasks that limit BLAS
    as the engine's does and multiply matrices, the worker is one thread. The caller's BLAS is
    at one thread while the pool lives and as it was after."""
    from threadpoolctl import threadpool_limits

    from mcal.parallel import WorkerPool

    with threadpool_limits(limits=2, user_api="blas"):  # the caller: two threads
        before = _blas_threads(None)
        assert before and max(before) == 2
        pool = WorkerPool(2)
        try:
            during = _blas_threads(None)
            seen = list(pool.imap(_threads_after_blas_work, range(2)))
            again = _blas_threads(None)
            seen += list(pool.imap(_threads_after_blas_work, range(2)))
        finally:
            pool.close()
        assert during == [1] * len(before) and again == during
        assert _blas_threads(None) == before
    assert seen == [(1, [1] * len(before))] * 4, seen


def test_a_one_process_run_keeps_its_blocks_to_one_blas_thread_and_the_caller_its_own(
    monkeypatch,
):
    """`workers: 1` is one core: the blocks this process runs (the first chunk, which every
    run has, and the rest of a one-worker run) see one BLAS thread, as a pool worker's do.
    With OpenBLAS's default two, the one-worker `mcal run` of 1.6e7 samples took the same time
    and spun on the other core (CPU 20.6 s against 11.5 s; docs/performance.md). The
    caller's threads are as they were after the run."""
    from threadpoolctl import threadpool_limits

    import mcal.engine.simulate as sim

    seen = []
    run_chunks = sim._run_chunks

    def recorded(*args, **kwargs):
        seen.append(_blas_threads(None))
        return run_chunks(*args, **kwargs)

    monkeypatch.setattr(sim, "_run_chunks", recorded)
    with threadpool_limits(limits=2, user_api="blas"):  # the caller: two threads
        before = _blas_threads(None)
        assert before and max(before) == 2
        m = model(Noise(white=1e-5))
        res = sim.simulate(m, 5 * BLOCK, seed=3, chunk=BLOCK, workers=1, kernel="numpy")
        after = _blas_threads(None)
    assert res.n == 5 * BLOCK and len(seen) == 5  # the first chunk and the four after it
    assert seen == [[1] * len(before)] * 5
    assert after == before


def _threads_after_blas_work(_) -> tuple[int, list[int]]:
    import os

    import numpy as np

    from mcal.parallel import one_blas_thread

    a = np.ones((400, 400))
    with one_blas_thread():  # what every engine task does
        a @ a
    a @ a
    return len(os.listdir("/proc/self/task")), _blas_threads(None)


def test_a_pool_worker_does_not_look_up_its_libraries_for_every_task(monkeypatch):
    """A pool worker is held to one BLAS thread for its life (its start, and the environment
    for what it loads later), so the engine task's one_blas_thread() does nothing there; it
    looked the libraries up with threadpoolctl in every task (~4 ms). In the caller it still
    does."""
    import mcal.parallel as par

    assert par.pmap(_one_blas_thread_without_lookup, [0, 1], 2) == [True, True]
    monkeypatch.setattr(par, "ThreadpoolController", _refuse_lookup)
    with pytest.raises(AssertionError, match="looked up"), par.one_blas_thread():
        pass


def _refuse_lookup():
    raise AssertionError("the BLAS libraries were looked up")


def _one_blas_thread_without_lookup(_) -> bool:
    import mcal.parallel as par

    found = par.ThreadpoolController
    par.ThreadpoolController = _refuse_lookup
    try:
        with par.one_blas_thread():
            pass
    finally:
        par.ThreadpoolController = found
    return True


def test_a_pool_worker_keeps_what_it_inherited_out_of_the_garbage_collectors_way():
    """A worker freezes the objects it inherited (gc.freeze): its full collections scan only
    what its tasks made (scripts/acceptance_parts.py: eight acceptance PDFs' full collections
    1.0-1.5 s, frozen 0.26 s; docs/performance.md). The caller's collector is as it was."""
    import gc

    from mcal.parallel import pmap

    before = gc.get_freeze_count()
    frozen = pmap(_frozen, [0, 1], 2)
    assert min(frozen) > max(before, 10_000), frozen  # the test session's modules, at least
    assert gc.get_freeze_count() == before


def _frozen(_) -> int:
    import gc

    return gc.get_freeze_count()


def test_a_pool_worker_freezes_what_its_first_task_loaded():
    """After its first task a worker collects once and freezes what is left (the modules and
    caches a report's first PDF loads stay for the worker's life): the objects a task keeps
    (here a module-level list of 50 000 of them) are frozen by its second task; those of a
    later task are not frozen again."""
    from mcal.parallel import WorkerPool

    pool = WorkerPool(1)
    try:
        counts = list(pool.imap(_keep_objects, [50_000, 0, 50_000, 0]))
    finally:
        pool.close()
    (f0, _), (f1, _), (f2, _), (f3, _) = counts
    assert f1 >= f0 + 50_000  # the first task's objects, frozen after it
    assert f2 == f1 and f3 == f1  # no freeze after later tasks
    assert [kept for _, kept in counts] == [50_000, 50_000, 100_000, 100_000]


_KEPT: list = []


def _keep_objects(n: int) -> tuple[int, int]:
    import gc

    frozen = gc.get_freeze_count()
    _KEPT.extend([] for _ in range(n))  # empty lists: tracked by the collector
    return frozen, len(_KEPT)


def _blas_threads(_) -> list[int]:
    from threadpoolctl import threadpool_info

    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_an_interrupt_between_two_results_stops_the_kept_pools_busy_workers_at_once():
    """Ctrl-C reaching `mcal run` while it merges one task's result, with the other tasks still
    running on the kept pool: leaving the executor's context stops the workers at once. It
    closed the pool instead, which waits for each worker's task (up to 5 s each): the run
    took 10 s to stop (tests/test_signals.py's run-SIGINT case, seen on a slow machine). The
    results' iterator is held in a variable, as the engine holds it: the interrupt's traceback
    keeps it alive, so nothing closes it before the executor's exit."""
    import multiprocessing
    import time

    from mcal.compute import executor

    t0 = None
    with pytest.raises(KeyboardInterrupt), executor("local", 2) as ex:
        results = ex.imap(time.sleep, [0.05, 30.0, 30.0])  # kept, as the engine keeps it
        for _ in results:  # the second worker busy
            t0 = time.monotonic()
            raise KeyboardInterrupt  # the interrupt, in the caller's own work between results
    assert t0 is not None and time.monotonic() - t0 < 2.0
    assert not multiprocessing.active_children()
