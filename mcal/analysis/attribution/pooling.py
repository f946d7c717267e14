"""Pooled attribution: the units measured on one turntable in one session share its tilt.

A table that drifts slowly out of level shows first as many units that are each a little odd
and each inconclusive. The evidence that decides "is it the table?" is spread over the units
the table measured in that session, so the units with the same values of the pooling columns
(``inference.pool_by``, ``mcal infer --pool-by table,session``) are fitted together:

- one tilt θ per pool, with the tilt's mixture prior (within the levelling spec / beyond it);
- each unit keeps its own spike-and-slab prior of its coefficients, integrated out in closed
  form, so the pool's likelihood is the product of the units' (:func:`.posterior.fit_closed_form`
  with one likelihood per unit);
- P(table beyond spec | every unit of the pool) is the posterior probability of that event
  under this joint model, and each unit's verdict is conditioned on the pooled tilt (its
  P(changed), P(out of tolerance) and the decision come from the same joint posterior).

A unit whose data the pooled model does not fit (the posterior predictive fit check,
:func:`.attribution.fit_check`) is taken out of the pool and attributed alone, and the pool
is refitted without it: a gross data error in one unit must not move the table's tilt that
the others share. A pool of one unit is the ordinary one-unit fit.

Random streams: a pool's fit is ``stream(seed, ATTRIBUTION, SHARED, crc32(label))`` (child 0
the fit, child (1, k) the k-th pooled unit's coefficient draws), so a pool's numbers depend on
the seed, its label and its units' data in input order, not on the other pools, the workers or
the backend. A unit alone keeps the stream of its input index, as without pooling.
"""

from __future__ import annotations

import dataclasses
import zlib

from ...parallel import pimap
from .attribute import UnitAttribution, _retried, _shared, attribute_task
from .likelihood import resolve_kernel
from .posterior import UnitData
from .problem import InferenceProblem
from .results import PoolRecord

#: How many times a pool is refitted without the units its fit check rejects.
MAX_EXCLUSION_ROUNDS = 3


def pool_label(pool: dict[str, str]) -> str:
    """A pool's name from its columns' values.

    Parameters
    ----------
    pool : dict of str to str
        Pooling column to value.

    Returns
    -------
    str
        'table T-01, session 2026-12-01'.
    """
    return ", ".join(f"{c} {v}" for c, v in pool.items())


def _pool_key(label: str) -> int:
    """The pool's random-stream key: a stable 32-bit hash of its label."""
    return zlib.crc32(label.encode("utf-8"))


def _fit_pool(problem: InferenceProblem, units: list[UnitData], key: int) -> list[UnitAttribution]:
    out = _shared(problem, units, key)
    # One posterior of the table's tilt: every unit reports the first unit's summary of it
    # (the units' own resamples of the same weighted draws differ by Monte Carlo noise only).
    told = [r for r in out if r.verdict.withheld is None]
    if not told:
        return out
    tilt = told[0].verdict.tilt
    return [
        r
        if r.verdict.withheld
        else dataclasses.replace(r, verdict=r.verdict.model_copy(update={"tilt": tilt}))
        for r in out
    ]


def _with_pool(r: UnitAttribution, pool: dict[str, str]) -> UnitAttribution:
    return dataclasses.replace(r, verdict=r.verdict.model_copy(update={"pool": dict(pool)}))


def _excluded(r: UnitAttribution) -> UnitAttribution:
    return dataclasses.replace(r, verdict=r.verdict.model_copy(update={"pool_excluded": True}))


def pool_task(task) -> list[UnitAttribution]:
    """One pool fitted and summarised (a picklable unit of work).

    Parameters
    ----------
    task : tuple
        ``(problem, units, indices)``: the problem, the pool's units in input order and their
        input indices.

    Returns
    -------
    list of UnitAttribution
        The pool's units' results, in that order.
    """
    problem, units, indices = task
    pool = units[0].pool
    if len(units) == 1:
        return [_with_pool(attribute_task((problem, units[0], indices[0])), pool)]
    key = _pool_key(pool_label(pool))
    members = list(range(len(units)))
    results: dict[int, UnitAttribution] = {}
    for round_ in range(MAX_EXCLUSION_ROUNDS + 1):
        if len(members) == 1:  # one unit left: its own fit is the pool's
            results[members[0]] = attribute_task((problem, units[members[0]], indices[members[0]]))
            break
        pooled = [units[i] for i in members]
        fitted = _retried(lambda p, us=pooled: _fit_pool(p, us, key), problem)
        results.update(zip(members, fitted, strict=True))
        bad = [i for i, r in zip(members, fitted, strict=True) if r.verdict.withheld]
        if not bad or len(bad) == len(members) or round_ == MAX_EXCLUSION_ROUNDS:
            break
        for i in bad:  # outside the pool: its own fit, its own verdict
            alone = attribute_task((problem, units[i], indices[i]))
            results[i] = _excluded(alone)
        members = [i for i in members if i not in bad]
    return [_with_pool(results[i], pool) for i in range(len(units))]


def pools_of(units: list[UnitData]) -> dict[str, list[int]]:
    """The pools of a list of units.

    Parameters
    ----------
    units : list of UnitData
        The units, each with its pool.

    Returns
    -------
    dict of str to list of int
        Pool label to the input indices of its units, pools in order of first appearance.
    """
    out: dict[str, list[int]] = {}
    for k, u in enumerate(units):
        if u.pool is None:
            raise ValueError(f"unit {u.serial!r} has no pool (UnitData.pool)")
        out.setdefault(pool_label(u.pool), []).append(k)
    return out


def attribute_pooled(
    problem: InferenceProblem, units: list[UnitData], progress=None, executor=None
) -> list[UnitAttribution]:
    """Attribution with the units pooled by their
    :attr:`~.posterior.UnitData.pool` (module docstring): one tilt per pool, each unit with its
    own changes, in input order.

    Parameters
    ----------
    problem : InferenceProblem
        The attribution's problem.
    units : list of UnitData
        The units, each with its pool (the values of its pooling columns).
    progress : callable, optional
        ``progress(done, total)``, counting units.
    executor : optional
        A :mod:`mcal.compute` executor (a Dask cluster); default ``sampler.workers``
        processes. The pools are the tasks.

    Returns
    -------
    list of UnitAttribution
        One per unit, in input order.
    """
    if problem.method == "full":
        raise ValueError("pooled units need the closed-form method")
    groups = pools_of(units)
    resolve_kernel(problem.sampler.kernel)  # loaded here, so forked workers inherit it
    tasks = [(problem, [units[k] for k in ks], ks) for ks in groups.values()]
    if executor is not None:
        results = executor.imap(pool_task, tasks)
    else:
        results = pimap(pool_task, tasks, problem.sampler.workers)
    out: list = [None] * len(units)
    done = 0
    for ks, rs in zip(groups.values(), results, strict=True):  # the pools in order
        for k, r in zip(ks, rs, strict=True):
            out[k] = r
        done += len(ks)
        if progress is not None:  # units whose pool has come back
            progress(done, len(units))
    return out


def pool_records(results: list[UnitAttribution], threshold: float) -> list[PoolRecord]:
    """verdict.json's ``pools``: one record per pool, with the table's state
    given every pooled unit.

    Parameters
    ----------
    results : list of UnitAttribution
        The pooled attributions (their verdicts carry the pool).
    threshold : float
        The decision threshold.

    Returns
    -------
    list of PoolRecord
        Per pool: its label and columns, the units pooled and those excluded (refitted alone
        when the fit check rejected them), P(some identified angle beyond spec | every pooled
        unit's data) with its standard error, the table's state, and that probability under the
        other reasonable priors.
    """
    groups: dict[str, list[UnitAttribution]] = {}
    for r in results:
        if r.verdict.pool is not None:
            groups.setdefault(pool_label(r.verdict.pool), []).append(r)

    def state_of(p: float | None) -> str:
        if p is None:
            return "not observed"
        if p >= threshold:
            return "beyond spec"
        return "within spec" if p <= 1 - threshold else "undetermined"

    out = []
    for label, rs in groups.items():
        pooled = [r.verdict for r in rs if not r.verdict.pool_excluded]
        excluded = [r.verdict.serial for r in rs if r.verdict.pool_excluded]
        told = [v for v in pooled if v.withheld is None]
        head = told[0] if told else None
        p = None if head is None else head.p_tilt_beyond_spec
        state = "not determined: the fit check rejects every explanation"
        under: dict[str, float | None] = {}
        if head is not None:
            state = state_of(p)
            under = {s.label: s.p_tilt_beyond_spec for s in head.prior_sensitivity}
        robust = None if head is None else all(state_of(q) == state for q in under.values())
        out.append(
            PoolRecord(
                label=label,
                columns=dict(rs[0].verdict.pool or {}),
                units=[v.serial for v in pooled],
                excluded=excluded,
                p_tilt_beyond_spec=p,
                p_tilt_beyond_spec_se=None if head is None else head.p_tilt_beyond_spec_se,
                beyond_spec_angles=[] if head is None else list(head.beyond_spec_angles),
                tilt={} if head is None else dict(head.tilt),
                table_state=state,
                threshold=threshold,
                p_tilt_beyond_spec_under=under,
                table_state_robust=robust,
            )
        )
    return out


__all__ = [
    "MAX_EXCLUSION_ROUNDS",
    "attribute_pooled",
    "pool_label",
    "pool_records",
    "pool_task",
    "pools_of",
]
