"""Experiment (not part of mcal): the fast path's post-estimate work — errors, quantile
histogram, min/max, pass flags and counts — as one numba pass instead of numpy's, with the
moments left to numpy. Needs numba (``.venv/bin/pip install numba``); mcal does not use it.

    .venv/bin/python scripts/numba_post_kernel.py [--repeats 2]

Prints (1) whether the kernel's errors, histogram, extremes and pass flags equal numpy's to
the bit on one block, (2) the kernel and the numpy steps it replaces, ms a block, and (3) the
engine (``simulate(bench_model(), 2e6)``, best of 4) and its random-number bound with numpy
and with the kernel patched into the engine's chunk loop, in alternating fresh processes.
Modes in (3): ``numpy``; ``numba`` (the conformity counts still in numpy); ``numba+counts``
(the bench campaign's counts — fixed true coefficients, simple acceptance — from the kernel's
pass flags).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap

KERNEL = textwrap.dedent(
    """
    import numba
    import numpy as np

    @numba.njit(cache=False, nogil=True)
    def post(est, true, scale, shift, first, last, alo, ahi, hist, err, mn, mx, passed, npass):
        ncol, n = est.shape
        for c in range(ncol):
            s, sh, f, l, lo, hi = scale[c], shift[c], first[c], last[c], alo[c], ahi[c]
            cmin, cmax, cnt = np.inf, -np.inf, 0
            for i in range(n):
                e = est[c, i]
                x = e - (true[c, 0] if true.shape[1] == 1 else true[c, i])
                err[c, i] = x
                cmin = min(cmin, x)
                cmax = max(cmax, x)
                v = x * s
                v = v + sh  # two roundings, as numpy's x*scale then += shift
                v = min(max(v, f), l)
                hist[np.intp(v)] += 1
                ok = (e >= lo) and (e <= hi)
                passed[c, i] = ok
                cnt += ok
            mn[c], mx[c], npass[c] = cmin, cmax, cnt
    """
)

CHECK = KERNEL + textwrap.dedent(
    """
    import json, timeit
    from mcal.engine.allocator import keep_freed_memory
    from mcal.engine.stats import StreamingStats
    keep_freed_memory()
    rng = np.random.default_rng(0)
    n = 16384
    est = rng.standard_normal((12, n)) * 1e-5 + 1.0
    true = np.ones((12, 1))
    st = StreamingStats(12)
    st.update(est - true, [n])
    args = (st._scale, st._shift[:, 0].copy(), st._first[:, 0].copy(), st._last[:, 0].copy(),
            np.full(12, 1 - 2e-5), np.full(12, 1 + 2e-5))
    hist = np.zeros(st._hist.size, np.int64)
    err, mn, mx = np.empty_like(est), np.empty(12), np.empty(12)
    passed, npass = np.empty((12, n), np.bool_), np.zeros(12, np.int64)
    post(est, true, *args, hist, err, mn, mx, passed, npass)
    e = est - true
    idx = e * st._scale[:, None]
    idx += st._shift
    np.clip(idx, st._first, st._last, out=idx)
    ref_hist = np.bincount(idx.astype(np.intp).ravel(), minlength=hist.size)
    ref_pass = (est >= args[4][:, None]) & (est <= args[5][:, None])
    same = (np.array_equal(err, e) and np.array_equal(hist, ref_hist)
            and np.array_equal(mn, e.min(1)) and np.array_equal(mx, e.max(1))
            and np.array_equal(passed, ref_pass) and np.array_equal(npass, ref_pass.sum(1)))
    def ms(fn):
        return min(timeit.repeat(fn, number=200, repeat=5)) / 200 * 1e3
    def numpy_steps():
        x = est - true
        x.min(1), x.max(1)
        st._bin(x, False)
        p = est >= args[4][:, None]
        p &= est <= args[5][:, None]
        [np.count_nonzero(r) for r in p]
    kernel = ms(lambda: post(est, true, *args, hist, err, mn, mx, passed, npass))
    print(json.dumps({"identical": bool(same), "kernel_ms": kernel, "numpy_ms": ms(numpy_steps)}))
    """
)

ENGINE = KERNEL + textwrap.dedent(
    """
    import functools, json, sys, time
    import mcal.engine.simulate as S
    from mcal.bench import bench_model, rng_bound
    plain = S._run_chunks

    def patched(model, n, seed, stream, noise, chunks, keep_samples, stats, counts, sink=None,
                preview=False):
        one = len(chunks) == 1 and chunks[0][1] - chunks[0][0] == 1
        if preview or keep_samples or not stats.binned or not one:
            return plain(model, n, seed, stream, noise, chunks, keep_samples, stats, counts,
                         sink, preview)
        b = chunks[0][0]
        m = min(S.BLOCK, n - b * S.BLOCK)
        sub = functools.partial(S._source_rng, seed, stream, b)
        d = S._draw_block(model, S.block_rng(seed, stream, b), m, noise, sub)
        _, true, est = S._chunk(model, d, m, noise)
        err, mn, mx = np.empty_like(est), np.empty(12), np.empty(12)
        passed, npass = np.empty(est.shape, np.bool_), np.zeros(12, np.int64)
        alo, ahi = model.limits_for("accept")
        post(est, np.ascontiguousarray(true), stats._scale, stats._shift[:, 0].copy(),
             stats._first[:, 0].copy(), stats._last[:, 0].copy(), alo, ahi, stats._hist,
             err, mn, mx, passed, npass)
        mean = err.sum(axis=1) / m
        dev = err - mean[:, None]
        stats._counts.append(np.array([float(m)]))
        stats._means.append(mean[:, None])
        stats._m2.append(np.einsum("ij,ij->i", dev, dev)[:, None])
        np.minimum(stats._min, mn, out=stats._min)
        np.maximum(stats._max, mx, out=stats._max)
        if COUNTS and true.shape[1] == 1 and model.accept_lower is None:
            # _ConformityCounter.update's fixed-true, simple-acceptance case, from the flags
            npass13 = np.append(npass, np.count_nonzero(passed.all(axis=0)))
            good = (true[:, 0] >= model.lower) & (true[:, 0] <= model.upper)
            g = np.append(good, good.all())
            counts.passed += npass13
            counts.n += m
            counts.good_pass += np.where(g, npass13, 0)
            counts.good += np.where(g, m, 0)
        else:
            counts.update(model, true, est)
        return [], None

    model = bench_model()
    S.simulate(model, 16384, seed=0)
    COUNTS = sys.argv[1] == "numba+counts"
    if sys.argv[1] != "numpy":
        S._run_chunks = patched
        S.simulate(model, 200_000, seed=0)  # compiles
    engine = bound = float("inf")
    for _ in range(4):
        t0 = time.perf_counter()
        r = S.simulate(model, 2_000_000, seed=0)
        t1 = time.perf_counter()
        rng_bound(2_000_000)
        t2 = time.perf_counter()
        engine, bound = min(engine, t1 - t0), min(bound, t2 - t1)
    print(json.dumps({"engine": engine, "bound": bound, "median": r.errors.quantiles[0.5].tolist(),
                      "std": r.errors.std.tolist(), "passed": r.pass_count.tolist()}))
    """
)


def main() -> None:
    """Run the check and the alternating engine runs; print both."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()

    def child(code: str, *argv: str) -> dict:
        out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True)
        if out.returncode:
            raise SystemExit(out.stderr)
        return json.loads(out.stdout)

    check = child(CHECK)
    print(
        f"one block: identical to numpy {check['identical']}; kernel {check['kernel_ms']:.2f} ms,"
        f" the numpy steps it replaces {check['numpy_ms']:.2f} ms"
    )
    runs: dict[str, list[dict]] = {"numpy": [], "numba": [], "numba+counts": []}
    for _ in range(args.repeats):
        for mode in runs:
            runs[mode].append(child(ENGINE, mode))
    same = all(
        r[k] == runs["numpy"][0][k]
        for rs in runs.values()
        for r in rs
        for k in ("median", "std", "passed")
    )
    print(f"engine summaries identical across modes and runs: {same}")
    for mode, rs in runs.items():
        cells = ", ".join(
            f"{r['engine']:.3f} s (bound {r['bound']:.3f}, ratio {r['bound'] / r['engine']:.2f})"
            for r in rs
        )
        print(f"{mode}: {cells}")


if __name__ == "__main__":
    main()
