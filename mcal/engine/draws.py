"""One block of the Monte Carlo: its random draws in their fixed order (:func:`block_rng`,
one generator per block and stream; a source's own stream where the registry gives one) and
the calibrations of its samples (the outputs of every position or, on the fast path, their
least-squares image, then the estimate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.sources import SOURCES, force_draws
from ..physics import turntable
from ..physics.coefficients import convert
from ..physics.ieee1293 import term_outputs
from ..physics.model import (
    CONVENTIONS,
    apply_response,
    coefficients_from_M,
    response_outputs,
    specific_forces,
)
from ..physics.rotations import rotation_soa
from .inputs import EstimateNoise, Noise, SimulationModel, Tilt


def add_output_noise(
    u: np.ndarray, noise: Noise, white=None, drift=None, in_quanta: bool = False
) -> np.ndarray:
    """The full path's output noise on per-position outputs, in place:
    white noise σ per position, a bias random walk of step σ_d from the second position on,
    then quantisation to the resolution q.

    With ``in_quanta`` (quantisation on) u is given in quanta, u/q, and the result is the
    integer pulse counts ``rint(u/q)``: the caller multiplies by q (the engine folds it into the
    estimator); otherwise the result is in output units, ``q·rint(u/q)``.

    Parameters
    ----------
    u : ndarray[P, 3, ...]
        Noise-free outputs [output units, or quanta with ``in_quanta``]; overwritten.
    noise : Noise
        The ``noise`` section (white σ, drift σ_d, quantisation q, in output units).
    white : ndarray[P, 3, ...], optional
        Standard normal draws for the white noise (overwritten); None where it is off.
    drift : ndarray[P - 1, 3, ...], optional
        Standard normal draws for the random walk's steps; None where it is off.
    in_quanta : bool
        Whether ``u`` is in quanta.

    Returns
    -------
    ndarray[P, 3, ...]
        ``u``, noisy.
    """
    q = noise.quantization
    unit = 1.0 / q if in_quanta else 1.0
    if white is not None:
        white *= noise.white * unit
        u += white
    if drift is not None:
        u[1:] += (noise.bias_drift * unit) * np.cumsum(drift, axis=0)
    if q > 0:
        if not in_quanta:
            u /= q
        np.rint(u, out=u)
        if not in_quanta:
            u *= q
    return u


def block_rng(seed: int, stream: int, block: int) -> np.random.Generator:
    """The generator of one engine block: the campaign engine's streams are
    keyed (stream, block), so a block's numbers do not depend on the chunk size or the workers.

    Parameters
    ----------
    seed : int
        The config's ``seed``.
    stream : int
        The run's stream: its sweep index (or ``UNCERTAINTY_STREAM``/``DESIGN_STREAM`` plus
        one for the pilots and the design).
    block : int
        The block's index in the run (:data:`BLOCK` samples each).

    Returns
    -------
    numpy.random.Generator
        PCG64 of ``SeedSequence(seed, spawn_key=(stream, block))``.
    """
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(stream, block)))
    )


@dataclass
class _Draws:
    """The random inputs of one block (or of a chunk of blocks joined), None where fixed."""

    angles: list  # 1 (equal) or 3 arrays [n]
    spread: list  # 12 arrays [n]
    z: np.ndarray | None = None  # fast path: [4, 3, n]
    white: np.ndarray | None = None  # full path: [P, 3, n]
    drift: np.ndarray | None = None  # full path: [P - 1, 3, n]
    #: each present force source's draws (mcal.model.sources), by name
    table: dict = field(default_factory=dict)
    zdrift: np.ndarray | None = None  # fast path with CRN: the drift's own estimate draw

    @classmethod
    def join(cls, blocks: list[_Draws]) -> _Draws:
        if len(blocks) == 1:
            return blocks[0]

        def cat(parts):
            return None if parts[0] is None else np.concatenate(parts, axis=-1)

        return cls(
            angles=[cat(p) for p in zip(*(b.angles for b in blocks), strict=True)],
            spread=[cat(p) for p in zip(*(b.spread for b in blocks), strict=True)],
            z=cat([b.z for b in blocks]),
            white=cat([b.white for b in blocks]),
            drift=cat([b.drift for b in blocks]),
            table={
                name: turntable.TableDraws.concatenate([b.table[name] for b in blocks])
                for name in blocks[0].table
            },
            zdrift=cat([b.zdrift for b in blocks]),
        )


def _angle_distributions(tilt: Tilt) -> tuple:
    return (tilt.alpha,) if tilt.equal else (tilt.alpha, tilt.beta, tilt.gamma)


def _source_rng(seed: int, stream: int, block: int, source: str) -> np.random.Generator:
    """The generator of one budget source in one block (its own stream: common random
    numbers across the budget's runs).
    """
    ss = np.random.SeedSequence(seed, spawn_key=(stream, block, SOURCES[source].tag))
    return np.random.Generator(np.random.PCG64(ss))


def _draw_block(model: SimulationModel, rng, m: int, noise, sub=None) -> _Draws:
    """Random inputs of one block, always in the same order: tilt, spread, noise; then the
    turntable errors, each from its own stream (``sub(source)``), so that adding them leaves
    the other numbers unchanged. With ``model.crn`` every source has its own stream.
    """
    crn = model.crn is not None

    def gen(source):
        return sub(source) if (crn and sub is not None) else rng

    def draw(d, source):
        return None if (d is None or d.is_fixed) else d.sample(gen(source), m)

    dists = _angle_distributions(model.tilt)
    names = ("alpha",) if model.tilt.equal else ("alpha", "beta", "gamma")
    d = _Draws(
        angles=[draw(a, n) for a, n in zip(dists, names, strict=True)],
        spread=[draw(s, "spread") for s in model.spread],
    )
    P = model.scheme.n_positions
    if model.resolved_path == "fast":
        if crn:
            if model.noise.white > 0:
                d.z = gen("white").standard_normal((4, 3, m))
            if model.noise.bias_drift > 0:
                d.zdrift = gen("bias_drift").standard_normal((P - 1, 3, m))
        else:
            d.z = None if noise is None else rng.standard_normal((4, 3, m))
    else:
        if model.noise.white > 0:
            d.white = gen("white").standard_normal((P, 3, m))
        if model.noise.bias_drift > 0:
            d.drift = gen("bias_drift").standard_normal((P - 1, 3, m))
    if sub is not None:  # each force source from its own stream (mcal.model.sources)
        d.table = force_draws(model.table, P, m, sub)
    return d


def _table_draws(model: SimulationModel, d: _Draws):
    """The chunk's active turntable errors as :class:`~mcal.physics.turntable.TableDraws`,
    or None when there are none.
    """
    t = turntable.TableDraws()
    for name, draws in d.table.items():
        if model.active(name):
            t = t.combined(draws)
    return None if t.empty else t


def _chunk(model: SimulationModel, d: _Draws, n: int, noise: EstimateNoise | None):
    """Tilt [3, n] rad, true [12, n|1] and estimate [12, n] (model's form) of one chunk."""
    dists = _angle_distributions(model.tilt)
    angles = np.empty((3, n))
    names = ("alpha", "beta", "gamma")
    for a in range(3):
        k = 0 if model.tilt.equal else a
        if not model.active(names[k]):
            angles[a] = 0.0
            continue
        angles[a] = dists[k].value if d.angles[k] is None else d.angles[k]
    # True coefficients in the model's form ([12, 1] when nothing is drawn).
    offsets = [s.value if (s is not None and s.is_fixed) else 0.0 for s in model.spread]
    if not model.active("spread"):
        offsets = [0.0] * 12
    if all(x is None for x in d.spread) or not model.active("spread"):
        true = (model.nominal + np.array(offsets))[:, None]
    else:
        true = np.empty((12, n))
        for c, x in enumerate(d.spread):
            true[c] = model.nominal[c] + (offsets[c] if x is None else x)
    c_out = convert(true, model.form, "output")

    R = rotation_soa(angles[0], angles[1], angles[2], half_angle=True)
    conv = CONVENTIONS[model.tilt.convention]
    table = _table_draws(model, d)
    if model.resolved_path == "fast":
        f = None
        if table is None:
            M = conv.image(c_out, model.scheme, R)  # noise-free estimates [4, 3, n]
        else:
            f = turntable.forces(model.scheme, R, model.tilt.convention, table)
            M = apply_response(c_out, np.tensordot(model.scheme.H, f, axes=(1, 0)))
            M[0] += c_out[0:3]
        extra = _term_outputs(model, c_out, R, f) if model.terms else None
        if extra is not None:
            M = M + np.tensordot(model.scheme.H, extra, axes=(1, 0))
        if d.z is not None and model.active("white"):
            assert noise is not None  # drawn only when the model has estimate noise
            noise.add_to(M, d.z)
        if d.zdrift is not None and model.active("bias_drift"):
            # the bias random walk's image through H: Σ_p H[q, p] Σ_{m<p} s_m
            walk = np.cumsum(d.zdrift, axis=0) * model.noise.bias_drift
            M += np.tensordot(model.scheme.H[:, 1:], walk, axes=(1, 0))
    else:
        noise_model = model.noise
        if model.crn is not None and not model.active("quantization"):
            noise_model = Noise(noise_model.white, 0.0, noise_model.bias_drift)
        q = noise_model.quantization
        # Quantised, the outputs are formed in quanta (of coefficients scaled by 1/q, a
        # [12]-vector) and the estimator takes q: M = (q H) rint(u/q) — no pass to scale u.
        c_u = c_out / q if q > 0 else c_out
        f = None
        if table is None:
            u = conv.outputs(c_u, model.scheme, R)  # [P, 3, n]
        else:
            f = turntable.forces(model.scheme, R, model.tilt.convention, table)
            u = response_outputs(c_u, f)
        extra = _term_outputs(model, c_u, R, f) if model.terms else None
        if extra is not None:
            u = u + extra
        u = add_output_noise(
            u,
            noise_model,
            d.white if model.active("white") else None,
            d.drift if model.active("bias_drift") else None,
            in_quanta=q > 0,
        )
        M = np.tensordot(model.scheme.H * q if q > 0 else model.scheme.H, u, axes=(1, 0))
    est = convert(coefficients_from_M(M), "output", model.form)
    return angles, true, est


def _term_outputs(model: SimulationModel, c_out: np.ndarray, R, f) -> np.ndarray | None:
    """The outputs the active IEEE 1293 terms add [P, 3, n] (scale factors from ``c_out``),
    or None when none acts; ``f`` the positions' forces where the chunk has formed them (the
    turntable's errors), else they are formed from R.
    """
    values = {
        name: v
        for term, coefficients in model.terms
        if model.active(term)
        for name, v in coefficients
        if v
    }
    if not values:
        return None
    if f is None:
        f = specific_forces(model.scheme, R, model.tilt.convention)
    return term_outputs(c_out[3:6], f, values)
