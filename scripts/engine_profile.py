"""Where a block's time goes on the benchmark's two paths, and the engine against an earlier
revision — the figures of docs/performance.md's "engine/bound" section.

    .venv/bin/python scripts/engine_profile.py                  # stage table, ms a block
    .venv/bin/python scripts/engine_profile.py --against REV    # + engine A/B with REV
    .venv/bin/python scripts/engine_profile.py --kernels        # + numpy against numba

Stages: one block of 16 384 samples of ``mcal.bench.bench_model()`` (fast path) and of its
full-path variant (quantum 1e-7), each stage timed alone on the block's own inputs, median of
``--repeats`` × 50 calls; the rotation both with the half-angle sines and cosines the engine
uses (``rotations._cos_sin``) and with numpy's sin and cos.

A/B: ``simulate(bench_model(), 2e6)`` and its full path, with their random-number bounds (best
of 3 each), in fresh processes alternating between this tree and a ``git worktree`` of REV,
``--repeats`` times; the table gives the medians and the engine/bound ratios. ``--kernels``:
the same runs on this tree, alternating ``MCAL_KERNEL=numpy`` and ``numba`` (mcal[fast]).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import timeit
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, time
from mcal import runtime
runtime.from_environment(os.environ)  # MCAL_KERNEL, as the mcal command line reads it
runtime.adopt(runtime.snapshot())  # a measurement process of mcal's own
from dataclasses import replace
from mcal.bench import bench_model, rng_bound
from mcal.engine.simulate import Noise, simulate
m = bench_model()
full = replace(m, noise=Noise(white=1e-5, quantization=1e-7), path="full")
simulate(m, 16384, seed=0); simulate(full, 16384, seed=0)
def best(fn):
    times = []
    for _ in range(3):
        t0 = time.perf_counter(); fn(); times.append(time.perf_counter() - t0)
    return min(times)
n = 2_000_000
out = {"fast": best(lambda: simulate(m, n, seed=0)), "bound": best(lambda: rng_bound(n)),
       "full": best(lambda: simulate(full, n, seed=0)),
       "full_bound": best(lambda: rng_bound(n, positions=12))}
print(json.dumps(out))
"""


def stage_times(model, repeats: int) -> dict[str, float]:
    """Milliseconds a block for each stage of ``model``'s path."""
    import functools

    import numpy as np

    from mcal.engine import kernel
    from mcal.engine import simulate as S
    from mcal.physics.model import CONVENTIONS, coefficients_from_M
    from mcal.physics.rotations import rotation_soa

    n = S.BLOCK
    noise = model.estimate_noise() if model.resolved_path == "fast" else None

    def ms(fn) -> float:
        return statistics.median(timeit.repeat(fn, number=50, repeat=repeats)) / 50 * 1e3

    def draw():
        sub = functools.partial(S._source_rng, 0, 0, 0)
        return S._draw_block(model, S.block_rng(0, 0, 0), n, noise, sub)

    a = draw().angles
    R = rotation_soa(*a)
    c = model.nominal[:, None]
    conv = CONVENTIONS[model.tilt.convention]
    _, true, est = S._chunk(model, draw(), n, noise)
    err = est - true
    st = S.StreamingStats(12)
    st.update(err, np.array([n]))
    counts = S._ConformityCounter()
    sizes = np.array([n])

    def numpy_post():
        st.update(est - true, sizes)
        counts.update(model, true, est)

    def numba_post():
        block_pass.update(counts, true, est)

    block_pass = kernel.BlockPass(st, model) if kernel.installed() else None

    if noise is not None:
        image = functools.partial(conv.image, c, model.scheme, R)
    else:
        image = functools.partial(conv.outputs, c / model.noise.quantization, model.scheme, R)
    return {
        "draws (the bound's work)": ms(draw),
        "rotation (half angle, the engine's)": ms(lambda: rotation_soa(*a, half_angle=True)),
        "rotation with numpy's sin, cos": ms(lambda: rotation_soa(*a)),
        "image (fast) / outputs (full)": ms(image),
        "whole chunk (draws excluded)": ms(lambda: S._chunk(model, draw(), n, noise)) - ms(draw),
        "coefficients from M": ms(lambda: coefficients_from_M(np.empty((4, 3, n)))),
        "statistics": ms(lambda: st.update(err, sizes)),
        "conformity counts": ms(lambda: counts.update(model, true, est)),
        "post-estimate in numpy (errors, statistics, counts)": ms(numpy_post),
        "post-estimate in the numba kernel": ms(numba_post) if kernel.installed() else np.nan,
    }


def stages(repeats: int) -> list[tuple[str, float, float]]:
    """(stage, fast ms, full ms) a block."""
    from mcal.bench import bench_model
    from mcal.engine.allocator import keep_freed_memory
    from mcal.engine.simulate import Noise

    keep_freed_memory()
    fast = bench_model()
    full = replace(fast, noise=Noise(white=1e-5, quantization=1e-7), path="full")
    f, g = stage_times(fast, repeats), stage_times(full, repeats)
    return [(k, f[k], g[k]) for k in f]


def _child(where: Path, **env: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD],
        env={**os.environ, "PYTHONPATH": str(where), **env},
        cwd=where,
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


def kernels(repeats: int) -> dict[str, list[dict]]:
    """The kernel A/B runs on this tree: {'numpy': [...], 'numba': [...]}."""
    runs: dict[str, list[dict]] = {"numpy": [], "numba": []}
    for _ in range(repeats):
        for name in runs:
            runs[name].append(_child(ROOT, MCAL_KERNEL=name))
    return runs


def against(rev: str, repeats: int) -> dict[str, list[dict]]:
    """The A/B runs: {'this tree': [...], rev: [...]}."""
    runs: dict[str, list[dict]] = {"this tree": [], rev: []}
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "rev"
        git = ["git", "-C", str(ROOT), "worktree"]
        subprocess.run([*git, "add", "-q", "--detach", str(tree), rev], check=True)
        try:
            for _ in range(repeats):
                for name, where in (("this tree", ROOT), (rev, tree)):
                    runs[name].append(_child(where))
        finally:
            subprocess.run([*git, "remove", "--force", str(tree)], check=True)
    return runs


def main() -> None:
    """Print the stage table and, with --against, the A/B table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REV", help="an earlier revision to compare with")
    ap.add_argument("--kernels", action="store_true", help="numpy against the numba kernel")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print("| stage, ms a block of 16 384 | fast path | full path |\n|---|---|---|")
    for name, f, g in stages(args.repeats):
        print(f"| {name} | {f:.3f} | {g:.3f} |")
    for runs in (
        against(args.against, args.repeats) if args.against else None,
        kernels(args.repeats) if args.kernels else None,
    ):
        if runs is None:
            continue
        print(
            "\n| run | fast s | bound s | fast/bound | full s | bound s | full/bound |"
            "\n|---|---|---|---|---|---|---|"
        )
        for name, rs in runs.items():
            med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
            ratios = [r["bound"] / r["fast"] for r in rs]
            full_ratios = [r["full_bound"] / r["full"] for r in rs]
            print(
                f"| {name} | {med['fast']:.3f} | {med['bound']:.3f} | "
                f"{min(ratios):.2f}-{max(ratios):.2f} | {med['full']:.3f} | "
                f"{med['full_bound']:.3f} | {min(full_ratios):.2f}-{max(full_ratios):.2f} |"
            )


if __name__ == "__main__":
    main()
