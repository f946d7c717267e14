"""The vectorised, chunked Monte Carlo of multi-position calibrations under tilt.

Each sample is one complete calibration: tilt angles and true coefficients are drawn, the
outputs of every position are formed (or, on the fast path, their least-squares image), the
coefficients are estimated by least squares and compared with the truth.

Random numbers
    Samples are generated in blocks of :data:`BLOCK` samples; block b of stream s has its own
    generator ``PCG64(SeedSequence(seed, spawn_key=(s, b)))`` and draws its inputs in a fixed
    order (tilt, coefficient spread, noise). A chunk is a whole number of blocks, so the
    samples — and, through :mod:`.stats`, the statistics — are identical whatever the chunk.

Paths
    ``full``: per-position outputs ``u_p = k0 + K f_p + noise``, optionally quantised, then
    ``M = H u`` (paper eq. 9). ``fast``: without quantisation the estimate is linear in the
    outputs, so the noise-free estimate is formed from ``F = H f`` and the Gaussian noise of
    the estimate is drawn directly with covariance ``σ²(AᵀA)⁻¹ + σ_d² (HD)(HD)ᵀ`` per
    accelerometer (white noise σ, bias drift σ_d; DESIGN §2.5). ``auto`` takes ``fast`` unless
    quantisation is on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..physics.coefficients import COEFFICIENTS, E_POSITIONS, INDEX, RAD_TO_ARCSEC, convert
from ..physics.model import CONVENTIONS
from ..physics.rotations import rotation_soa
from ..physics.schemes import Scheme
from .distributions import Distribution, Fixed
from .stats import ColumnStats, StreamingStats

BLOCK = 8192
PREVIEW = 5000
TILT_COLUMNS = ("tilt_alpha_arcsec", "tilt_beta_arcsec", "tilt_gamma_arcsec")

# Row of the flattened M[4, 3] (q * 3 + accelerometer) holding each coefficient.
_M_ROW = np.empty(12, dtype=np.intp)
for _i in range(3):
    _M_ROW[_i] = _i
    _M_ROW[3 + _i] = 3 * (1 + _i) + _i
for _name, (_i, _j) in E_POSITIONS.items():
    _M_ROW[INDEX[_name]] = 3 * (1 + _j) + _i


@dataclass(frozen=True)
class Tilt:
    """Tilt angle distributions [rad]; with ``equal`` the alpha draw is used for all three."""

    convention: str
    alpha: Distribution
    beta: Distribution
    gamma: Distribution
    equal: bool = False


@dataclass(frozen=True)
class Noise:
    """Output noise per position, in output units."""

    white: float = 0.0
    quantization: float = 0.0
    bias_drift: float = 0.0

    @property
    def is_zero(self) -> bool:
        return self.white == 0 and self.quantization == 0 and self.bias_drift == 0


@dataclass(frozen=True)
class SimulationModel:
    """Everything one Monte Carlo run needs, resolved to numbers.

    Attributes
    ----------
    scheme : Scheme
    tilt : Tilt
    form : {'output', 'normalised'}
        Form of ``nominal``, ``spread``, the limits and every reported coefficient.
    nominal : ndarray[12]
    spread : tuple of 12 (Distribution or None)
        Distribution of true − nominal per coefficient.
    noise : Noise
    lower, upper : ndarray[12]
        Acceptance limits on each estimated coefficient (±inf where none).
    path : {'auto', 'fast', 'full'}
    """

    scheme: Scheme
    tilt: Tilt
    form: str
    nominal: np.ndarray
    spread: tuple
    noise: Noise
    lower: np.ndarray
    upper: np.ndarray
    path: str = "auto"

    @property
    def resolved_path(self) -> str:
        if self.path != "auto":
            return self.path
        return "full" if self.noise.quantization > 0 else "fast"

    def estimate_noise_sqrt(self) -> np.ndarray | None:
        """Square root L (L Lᵀ = Σ) of the fast path's estimate covariance, ndarray[4, 4]."""
        s = self.scheme
        cov = self.noise.white**2 * s.AtA_inv
        if self.noise.bias_drift > 0:
            P = s.n_positions
            D = np.tril(np.ones((P, P - 1)), -1)  # b_p = sum of the steps before position p
            HD = s.H @ D
            cov = cov + self.noise.bias_drift**2 * HD @ HD.T
        if not np.any(cov):
            return None
        w, V = np.linalg.eigh(cov)
        return V * np.sqrt(np.clip(w, 0.0, None))


@dataclass(frozen=True)
class Conformity:
    """Counts of true-in-limits (good) against estimate-in-limits (pass), ndarray[13]."""

    good_pass: np.ndarray
    good_fail: np.ndarray
    bad_pass: np.ndarray
    bad_fail: np.ndarray


@dataclass(frozen=True)
class SimulationResult:
    """What one run produces (frozen; consumed by analysis and reports)."""

    n: int
    path: str
    errors: ColumnStats  # of err_<c>, in COEFFICIENTS order
    pass_count: np.ndarray  # [12]
    pass_all_count: int
    conformity: Conformity
    preview: pd.DataFrame = field(repr=False)
    samples: pd.DataFrame | None = field(repr=False, default=None)


def block_rng(seed: int, stream: int, block: int) -> np.random.Generator:
    """The generator of block ``block`` of stream ``stream`` (a sweep index)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(stream, block))))


def _draw_block(model: SimulationModel, rng: np.random.Generator, m: int, L) -> list:
    """Random inputs of one block, always in the same order."""
    tilt = model.tilt
    angles = (tilt.alpha,) if tilt.equal else (tilt.alpha, tilt.beta, tilt.gamma)
    out = [None if d.is_fixed else d.sample(rng, m) for d in angles]
    out += [None if (d is None or d.is_fixed) else d.sample(rng, m) for d in model.spread]
    if model.resolved_path == "fast":
        out.append(None if L is None else rng.standard_normal((4, 3, m)))
    else:
        P = model.scheme.n_positions
        n = model.noise
        out.append(rng.standard_normal((P, 3, m)) if n.white > 0 else None)
        out.append(rng.standard_normal((P - 1, 3, m)) if n.bias_drift > 0 else None)
    return out


def _join(parts: list, fixed: float | None = None):
    if parts[0] is None:
        return fixed
    return np.concatenate(parts, axis=-1) if len(parts) > 1 else parts[0]


def _chunk(model: SimulationModel, blocks: list[list], n: int, L):
    """Tilt [3, n] rad, true [12, n|1], estimate [12, n] in the model's form."""
    tilt = model.tilt
    cols = list(zip(*blocks, strict=True))
    k = 1 if tilt.equal else 3
    dists = (tilt.alpha,) * 3 if tilt.equal else (tilt.alpha, tilt.beta, tilt.gamma)
    ang = [_join(list(cols[min(a, k - 1)]), dists[a].value if dists[a].is_fixed else None)
           for a in range(3)]
    angles = np.empty((3, n))
    for a in range(3):
        angles[a] = ang[a]
    # True coefficients in the model's form, then in output form for the physics.
    spread_cols = cols[k : k + 12]
    if all(c[0] is None for c in spread_cols):
        true = (model.nominal + np.array([
            d.value if isinstance(d, Fixed) else 0.0 for d in _spread_or_zero(model)
        ]))[:, None]
    else:
        true = np.empty((12, n))
        for c, (d, parts) in enumerate(zip(_spread_or_zero(model), spread_cols, strict=True)):
            true[c] = model.nominal[c] + (_join(list(parts)) if parts[0] is not None else d.value)
    c_out = convert(true, model.form, "output")

    R = rotation_soa(angles[0], angles[1], angles[2])
    conv = CONVENTIONS[tilt.convention]
    s = model.scheme
    if model.resolved_path == "fast":
        F = conv.projection(s, R)  # [4, 3, n]
        M = _apply_K(c_out, F)
        M[0] += c_out[0:3]
        z = _join(list(cols[k + 12]))
        if z is not None:
            M += np.tensordot(L, z, axes=(1, 0))
    else:
        f = conv.forces(s, R)  # [P, 3, n]
        u = _apply_K(c_out, f)
        u += c_out[0:3][None]
        nz = model.noise
        white = _join(list(cols[k + 12]))
        if white is not None:
            u += nz.white * white
        drift = _join(list(cols[k + 13]))
        if drift is not None:
            u[1:] += nz.bias_drift * np.cumsum(drift, axis=0)
        if nz.quantization > 0:
            u = nz.quantization * np.rint(u / nz.quantization)
        M = np.tensordot(s.H, u, axes=(1, 0))
    est_out = M.reshape(12, n)[_M_ROW]
    est = convert(est_out, "output", model.form)
    return angles, true, est


def _spread_or_zero(model):
    return [Fixed(0.0) if d is None else d for d in model.spread]


def _apply_K(c_out: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``out[q, i] = Σ_j K[i, j] F[q, j]`` for K of c_out ([12, 1] or [12, n]); F[Q, 3, n]."""
    K = np.empty((3, 3) + c_out.shape[1:])
    for i in range(3):
        K[i, i] = c_out[3 + i]
    for name, (i, j) in E_POSITIONS.items():
        K[i, j] = c_out[INDEX[name]]
    if K.shape[2] == 1:
        return np.moveaxis(np.tensordot(K[:, :, 0], F, axes=(1, 1)), 0, 1).copy()
    out = F[:, 0:1] * K[None, :, 0]
    out += F[:, 1:2] * K[None, :, 1]
    out += F[:, 2:3] * K[None, :, 2]
    return out


def simulate(
    model: SimulationModel,
    n: int,
    seed: int,
    stream: int = 0,
    chunk: int = 65536,
    keep_samples: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run ``n`` calibrations of ``model`` and accumulate their statistics.

    Parameters
    ----------
    model : SimulationModel
    n : int
        Number of calibrations.
    seed : int
        Root seed (the config's ``seed``).
    stream : int
        Independent stream index (the sweep index).
    chunk : int
        Samples per chunk; rounded down to a whole number of blocks (at least one). Only the
        memory use depends on it, not the numbers.
    keep_samples : bool
        Keep the per-sample table (DESIGN §3 columns).
    progress : callable(done, total), optional

    Returns
    -------
    SimulationResult
    """
    L = model.estimate_noise_sqrt() if model.resolved_path == "fast" else None
    per_chunk = max(1, chunk // BLOCK)
    n_blocks = -(-n // BLOCK)
    err_stats = StreamingStats(12)
    counts = _ConformityCounter()
    frames, preview = [], None
    done = 0
    for b0 in range(0, n_blocks, per_chunk):
        last = min(b0 + per_chunk, n_blocks)
        sizes = np.array([min(BLOCK, n - b * BLOCK) for b in range(b0, last)])
        blocks = [
            _draw_block(model, block_rng(seed, stream, b0 + i), int(m), L)
            for i, m in enumerate(sizes)
        ]
        m = int(sizes.sum())
        angles, true, est = _chunk(model, blocks, m, L)
        err = est - true
        err_stats.update(err, sizes)
        passed, p_all = counts.update(model, true, est)
        if keep_samples or preview is None:
            frame = _frame(angles, true, est, err, passed, p_all)
            if preview is None:
                preview = frame.iloc[:PREVIEW].copy()
            if keep_samples:
                frames.append(frame)
        done += m
        if progress is not None:
            progress(done, n)
    samples = pd.concat(frames, ignore_index=True) if keep_samples else None
    return SimulationResult(
        n=n,
        path=model.resolved_path,
        errors=err_stats.result(),
        pass_count=counts.passed[:12].copy(),
        pass_all_count=int(counts.passed[12]),
        conformity=counts.result(),
        preview=preview,
        samples=samples,
    )


class _ConformityCounter:
    """Pass counts and the good/pass contingency per coefficient and for all (index 12)."""

    def __init__(self):
        self.passed = np.zeros(13, dtype=np.int64)
        self.good_pass = np.zeros(13, dtype=np.int64)
        self.good = np.zeros(13, dtype=np.int64)
        self.n = 0

    def update(self, model: SimulationModel, true: np.ndarray, est: np.ndarray):
        lo, hi = model.lower[:, None], model.upper[:, None]
        passed = (est >= lo) & (est <= hi)
        p_all = passed.all(axis=0)
        n = est.shape[1]
        good = (true >= lo) & (true <= hi)
        npass = np.append(passed.sum(axis=1), p_all.sum())
        self.passed += npass
        self.n += n
        if good.shape[1] == 1:  # fixed true coefficients: good is one flag per coefficient
            g = np.append(good[:, 0], good[:, 0].all())
            self.good_pass += np.where(g, npass, 0)
            self.good += np.where(g, n, 0)
        else:
            g_all = good.all(axis=0)
            self.good_pass += np.append((good & passed).sum(axis=1), (g_all & p_all).sum())
            self.good += np.append(good.sum(axis=1), g_all.sum())
        return passed, p_all

    def result(self) -> Conformity:
        gp = self.good_pass
        return Conformity(
            good_pass=gp.copy(),
            good_fail=self.good - gp,
            bad_pass=self.passed - gp,
            bad_fail=self.n - self.good - (self.passed - gp),
        )


def _frame(angles, true, est, err, passed, p_all) -> pd.DataFrame:
    data = {name: angles[a] * RAD_TO_ARCSEC for a, name in enumerate(TILT_COLUMNS)}
    true = np.broadcast_to(true, est.shape)
    for kind, arr in (("true", true), ("est", est), ("err", err)):
        for c, name in enumerate(COEFFICIENTS):
            data[f"{kind}_{name}"] = arr[c]
    for c, name in enumerate(COEFFICIENTS):
        data[f"pass_{name}"] = passed[c]
    data["pass_all"] = p_all
    return pd.DataFrame(data)
