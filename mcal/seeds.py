"""Random streams: every stochastic piece of work gets its own SeedSequence by spawn key.

Streams are named by their position in a tree, never by arithmetic on seeds (``seed + k``
collided two units' streams in the first version). The root of a config is
``SeedSequence(seed)``; a piece of work is ``SeedSequence(seed, spawn_key=(purpose, ...))``
with a purpose tag from this module, so that, for one seed, the campaign engine, the
attribution of unit k and the validation units never share a stream, whatever the number of
workers or the order in which work finishes.

The campaign engine keeps its keys ``(sweep index, block)`` (they predate this module); the
tags below are large enough never to be a sweep index.
"""

from __future__ import annotations

import numpy as np

#: Purpose tags (first element of a spawn key).
ATTRIBUTION = 0x61747472  # 'attr': (ATTRIBUTION, unit index) or (ATTRIBUTION, SHARED, group)
VALIDATION = 0x76616C69  # 'vali': (VALIDATION, study, family, unit index)
SHARED = 0x73686172  # 'shar'
CALIBRATION = 0x63616C69  # 'cali': (CALIBRATION, 0) the levelling term's tilt draws
#: Engine stream of the pilot runs that measure u for the decision rule (+ sweep index).
UNCERTAINTY_STREAM = 1 << 24
#: Engine streams of the design study (+ scheme index; the same for every spec value).
DESIGN_STREAM = 2 << 24


def stream(seed: int, *key: int) -> np.random.SeedSequence:
    """The SeedSequence of one piece of work under the config's seed.

    Parameters
    ----------
    seed : int
        The config's ``seed``.
    *key : int
        The spawn key: a purpose tag of this module first (``ATTRIBUTION``, ``CALIBRATION``,
        …), then the piece's indices.

    Returns
    -------
    numpy.random.SeedSequence
        ``SeedSequence(seed, spawn_key=key)``: the same stream for the same key, whatever ran
        before.
    """
    return np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))


def child(ss: np.random.SeedSequence, *key: int) -> np.random.SeedSequence:
    """A child stream by explicit key; unlike ``ss.spawn`` it does not depend on
    how many children were spawned before.

    Parameters
    ----------
    ss : numpy.random.SeedSequence
        The parent stream.
    *key : int
        Appended to the parent's spawn key.

    Returns
    -------
    numpy.random.SeedSequence
    """
    return np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + tuple(key))


def generator(ss: np.random.SeedSequence) -> np.random.Generator:
    """A PCG64 generator of a seed sequence.

    Parameters
    ----------
    ss : numpy.random.SeedSequence
        The stream (:func:`stream`, :func:`child`).

    Returns
    -------
    numpy.random.Generator
    """
    return np.random.Generator(np.random.PCG64(ss))


__all__ = [
    "ATTRIBUTION",
    "CALIBRATION",
    "DESIGN_STREAM",
    "SHARED",
    "UNCERTAINTY_STREAM",
    "VALIDATION",
    "child",
    "generator",
    "stream",
]
