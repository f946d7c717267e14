"""Attribution: whether a unit's tolerance failure is the turntable's, the unit's, or both.

The model (DESIGN §2.8; :mod:`.priors`, :mod:`.likelihood`): the tilt has a mixture prior
(within the levelling spec / beyond it), each coefficient a spike-and-slab prior (unchanged /
changed). One posterior (:mod:`.posterior`) answers both questions — P(the table is beyond
its spec), P(each coefficient changed), P(each true coefficient out of tolerance once the tilt
is removed) — and :func:`.decision.decide` turns them into a verdict. Every unit also gets a
posterior predictive fit check, the identifiability of the cause, and the verdict recomputed
under other reasonable priors (``p_change`` and ``prior_beyond_spec`` halved and doubled in
odds, with common random numbers).

Units are independent (one fit each, on ``sampler.workers`` processes) unless the problem
says they share one table (``shared_tilt``): then one fit of all of them together.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...engine.allocator import keep_freed_memory
from ...parallel import pmap
from ...physics.coefficients import convert
from ...physics.model import lsq_estimate
from ...seeds import ATTRIBUTION, SHARED, child, stream
from .full import fit_full
from .likelihood import resolve_kernel
from .numbers import CommonNumbers
from .posterior import TiltFit, UnitData, fit_closed_form, likelihood_of
from .problem import InferenceProblem
from .verdict import UnitAttribution, summarise


def coefficients_from_raw(problem: InferenceProblem, raw: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of one unit's per-position
    outputs (paper eq. 9), in the config's form.

    Parameters
    ----------
    problem : InferenceProblem
        The attribution's problem (its scheme and form).
    raw : ndarray[P, 3]
        Each position's mean output of x, y, z [output units].

    Returns
    -------
    ndarray[12]
        The coefficients in the config's form.

    References
    ----------
    Xu et al. 2019, eq. 9.
    """
    return convert(
        lsq_estimate(problem.scheme, np.asarray(raw, dtype=float)), "output", problem.form
    )


# --- per unit and shared tilt --------------------------------------------------------------


def _fit(problem: InferenceProblem, liks: list, seed) -> TiltFit:
    if problem.method == "full":
        if len(liks) > 1:
            raise ValueError("the full-dimensional path fits one unit at a time")
        return fit_full(liks[0], problem.tilt, problem, seed)
    return fit_closed_form(liks, problem.tilt, problem, seed)


#: A fit that did not converge is rerun once with this many times the steps (chain minimum
#: and cap) and importance samples; still unconverged, the verdict is inconclusive.
RETRY_FACTOR = 4


def _more_steps(problem: InferenceProblem) -> InferenceProblem:
    s = problem.sampler
    more = dataclasses.replace(
        s,
        steps=RETRY_FACTOR * s.steps,
        max_steps=RETRY_FACTOR * s.max_steps,
        importance_samples=RETRY_FACTOR * s.importance_samples,
    )
    return dataclasses.replace(problem, sampler=more)


def _noted(result: UnitAttribution, note: str) -> UnitAttribution:
    v = result.verdict
    d = v.diagnostics.model_copy(update={"notes": [*v.diagnostics.notes, note]})
    return dataclasses.replace(result, verdict=v.model_copy(update={"diagnostics": d}))


def _retried(run, problem: InferenceProblem) -> list[UnitAttribution]:
    """``run(problem)`` (a list of results), rerun once with :data:`RETRY_FACTOR` times the
    sampler's effort if any result did not converge; the note says what happened.
    """
    first = run(problem)
    if all(r.verdict.diagnostics.converged for r in first):
        return first
    again = run(_more_steps(problem))
    ok = all(r.verdict.diagnostics.converged for r in again)
    note = (
        f"rerun with {RETRY_FACTOR}× the steps and importance samples after the first fit did "
        "not converge: " + ("converged" if ok else "still not converged, so inconclusive")
    )
    return [_noted(r, note) for r in again]


def _one_unit(problem: InferenceProblem, unit: UnitData, k: int) -> list[UnitAttribution]:
    ss = stream(problem.seed, ATTRIBUTION, k)
    keep_freed_memory()  # the fit's temporaries reuse the heap (engine.allocator)
    lik = likelihood_of(problem, unit)
    fit = _fit(problem, [lik], child(ss, 0))
    crn = CommonNumbers.draw(child(ss, 1), problem.sampler.coefficient_draws)
    return [summarise(problem, unit, 0, fit, [lik], crn)]


def attribute_task(task) -> UnitAttribution:
    """One unit, fitted and
    summarised (a picklable unit of work for :func:`mcal.parallel.pmap`); refitted once with
    more steps if it did not converge.

    Its random streams: ``stream(seed, ATTRIBUTION, k)`` with child 0 for the fit and child 1
    for the posterior draws of the coefficients.

    Parameters
    ----------
    task : tuple
        ``(problem, unit, k)``: the problem, the unit and its index in the input.

    Returns
    -------
    UnitAttribution
    """
    problem, unit, k = task
    return _retried(lambda p: _one_unit(p, unit, k), problem)[0]


def _shared(problem: InferenceProblem, units: list[UnitData], *key: int) -> list[UnitAttribution]:
    """One tilt fit of ``units`` together and each unit's summary of it; its streams are
    ``stream(seed, ATTRIBUTION, SHARED, *key)`` (``key``: a pool's, :mod:`.pooling`).
    """
    ss = stream(problem.seed, ATTRIBUTION, SHARED, *key)
    keep_freed_memory()
    liks = [likelihood_of(problem, u) for u in units]
    fit = fit_closed_form(liks, problem.tilt, problem, child(ss, 0))
    out = []
    for k, unit in enumerate(units):
        crn = CommonNumbers.draw(child(ss, 1, k), problem.sampler.coefficient_draws)
        out.append(summarise(problem, unit, k, fit, liks, crn, units_sharing=len(units)))
    return out


def attribute_shared(problem: InferenceProblem, units: list[UnitData]) -> list[UnitAttribution]:
    """Several units measured on one table at one levelling: one tilt
    posterior from all of them, each unit with its own change patterns (refitted once with more
    steps if it did not converge).

    Parameters
    ----------
    problem : InferenceProblem
        The attribution's problem.
    units : list of UnitData
        The units sharing the tilt.

    Returns
    -------
    list of UnitAttribution
        One per unit, in order; each verdict records the units it shared the tilt with.
    """
    return _retried(lambda p: _shared(p, units), problem)


def attribute(
    problem: InferenceProblem, units: list[UnitData], progress=None, executor=None
) -> list[UnitAttribution]:
    """Attribute every unit's tolerance failure: the tilt's posterior and each
    coefficient's P(changed), the verdict and the reasons.

    Unit k's numbers depend only on the seed, its index and its data, not on the number of
    workers, the backend or the other units.

    Parameters
    ----------
    problem : InferenceProblem
        The attribution's problem (:func:`mcal.workflow.pilot.inference_problem`).
    units : list of UnitData
        The units' measured coefficients (config form) and, where given, raw outputs.
    progress : callable, optional
        ``progress(done, total)``, called as units finish.
    executor : optional
        A :mod:`mcal.compute` executor; default this machine's ``inference.workers``
        processes.

    Returns
    -------
    list of UnitAttribution
        One per unit, in order: the verdict (probabilities conditional on the data, under the
        stated priors, with the other priors' answers), the posterior draws of the tilt [arcsec]
        and the corner plot's data.

    References
    ----------
    Foreman-Mackey et al. 2013, emcee (PASP 125, 306); JCGM 106:2012 §7 (conformance
    probability).
    """
    if problem.shared_tilt and len(units) > 1:
        if problem.method == "full":
            raise ValueError("shared_tilt needs the closed-form method")
        out = attribute_shared(problem, units)
        if progress is not None:
            progress(len(units), len(units))
        return out
    resolve_kernel(problem.sampler.kernel)  # loaded here, so forked workers inherit it
    tasks = [(problem, u, k) for k, u in enumerate(units)]
    if executor is not None:
        return list(executor.imap(attribute_task, tasks, progress))
    return pmap(attribute_task, tasks, problem.sampler.workers, progress)


__all__ = [
    "UnitAttribution",
    "UnitData",
    "attribute",
    "attribute_shared",
    "attribute_task",
    "coefficients_from_raw",
]
