"""Summary statistics of a run, as plain numbers (the content of summary.json).

Monte Carlo standard errors (JCGM 101:2008 §7.9 reports results with the number of digits
their standard error supports):

- mean error: ``std / sqrt(n)``;
- a pass rate p: the binomial ``sqrt(p (1 − p) / n)``; when p is 0 or 1 the 95 % one-sided
  bound of the rule of three (3/n) is given as well.

Conformity (JCGM 106:2012 §9.5): a unit is *conforming* when its true coefficient lies within
the tolerance, *accepted* when its estimate lies within the decision rule's acceptance limits.
The global risks are joint probabilities — ``consumer_risk`` = P(non-conforming and accepted),
``producer_risk`` = P(conforming and rejected) — and the conditional rates carry their own
names: ``p_nonconforming_given_accepted``, ``p_rejected_given_conforming``. Every rate has its
binomial Monte Carlo standard error (on its own denominator).
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.acceptance import Tolerance
from ..conformity import mc_rate
from ..engine.simulate import SimulationResult
from ..physics.coefficients import COEFFICIENTS, UNITS, group_of
from .campaign_results import RunSummary


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _rate(k: int, n: int) -> dict:

    return mc_rate(k, n)


def mean_estimate(entry: dict, name: str) -> float:
    """A coefficient's mean estimate from a summary.json run entry.

    Parameters
    ----------
    entry : dict
        One run of summary.json's ``runs``.
    name : str
        A coefficient name of :data:`~mcal.physics.coefficients.COEFFICIENTS`.

    Returns
    -------
    float
        nominal + mean estimation error, in the coefficient's unit (the config's form).
    """
    c = entry["coefficients"][name]
    return c["nominal"] + c["mean_err"]


def display_histogram(stats, i: int, target_bins: int = 60) -> dict:
    """A coarse histogram of one column for plots: the occupied part
    of the engine's fine histogram, merged into about ``target_bins`` bins.

    Parameters
    ----------
    stats : ColumnStats
        The run's streamed statistics (:class:`mcal.engine.stats.ColumnStats`).
    i : int
        The column (a coefficient's index).
    target_bins : int
        About how many bins to keep.

    Returns
    -------
    dict
        ``lo``, ``hi`` (the bins' range, in the column's unit), ``counts``, ``underflow`` and
        ``overflow`` (samples outside the fine histogram's range).
    """
    h = stats.hist_counts[i]
    inner = h[1:-1]
    nz = np.nonzero(inner)[0]
    width = (stats.hist_hi[i] - stats.hist_lo[i]) / len(inner)
    if len(nz) == 0:
        return {
            "lo": float(stats.minimum[i]),
            "hi": float(stats.maximum[i]),
            "counts": [],
            "underflow": int(h[0]),
            "overflow": int(h[-1]),
        }
    a, b = int(nz[0]), int(nz[-1]) + 1
    group = max(1, math.ceil((b - a) / target_bins))
    n_groups = math.ceil((b - a) / group)
    padded = np.zeros(n_groups * group, dtype=np.int64)
    padded[: b - a] = inner[a:b]
    lo = stats.hist_lo[i] + a * width
    return {
        "lo": float(lo),
        "hi": float(lo + n_groups * group * width),
        "counts": padded.reshape(n_groups, group).sum(axis=1).tolist(),
        "underflow": int(h[0]),
        "overflow": int(h[-1]),
    }


def _conformity(res: SimulationResult, i: int, non_binary: bool) -> dict:
    c = res.conformity
    n = res.n
    good = int(c.good_pass[i] + c.good_fail[i])
    accepted = int(c.good_pass[i] + c.bad_pass[i])
    out = {
        "p_conforming": _rate(good, n),
        "p_accept": _rate(accepted, n),
        "consumer_risk": _rate(int(c.bad_pass[i]), n),
        "producer_risk": _rate(int(c.good_fail[i]), n),
        "p_nonconforming_given_accepted": _rate(int(c.bad_pass[i]), accepted) if accepted else None,
        "p_rejected_given_conforming": _rate(int(c.good_fail[i]), good) if good else None,
        "counts": {
            "conforming_accepted": int(c.good_pass[i]),
            "conforming_rejected": int(c.good_fail[i]),
            "nonconforming_accepted": int(c.bad_pass[i]),
            "nonconforming_rejected": int(c.bad_fail[i]),
        },
    }
    if non_binary:
        passed = accepted
        within_t, within_o = int(c.within_tolerance[i]), int(c.within_outer[i])
        out["statements"] = {
            "pass": _rate(passed, n),
            "conditional pass": _rate(within_t - passed, n),
            "conditional fail": _rate(within_o - within_t, n),
            "fail": _rate(n - within_o, n),
        }
    return out


def summarise_run(
    res: SimulationResult,
    nominal: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tolerances: dict[str, Tolerance],
    form: str,
    acceptance=None,
    sweep_value: float | None = None,
) -> RunSummary:
    """The summary of one run (one sweep value) as
    its typed record. The budget and the adaptive record are added by the workflow
    (:meth:`RunSummary.model_copy`).

    Parameters
    ----------
    res : SimulationResult
        The engine's run.
    nominal : ndarray[12]
        Nominal coefficients, config form.
    lower, upper : ndarray[12]
        Tolerance limits, ±inf where unchecked.
    tolerances : dict of str to Tolerance
        Per coefficient, for the words.
    form : {'output', 'normalised'}
        The config's form.
    acceptance : Acceptance, optional
        The decision rule applied: adds each coefficient's u, guard band and acceptance limits.
    sweep_value : float, optional
        The run's sweep value, in the tilt section's unit.

    Returns
    -------
    RunSummary
        Per coefficient its error statistics and rates, the joint rates, the tilt.
    """
    s = res.errors
    n = res.n
    non_binary = acceptance is not None and acceptance.rule.rule == "non-binary"
    decision = acceptance.record() if acceptance is not None else None
    coefficients: dict[str, dict] = {}
    for i, name in enumerate(COEFFICIENTS):
        unit = UNITS[form][group_of(name)]
        tol = tolerances.get(name)
        entry = {
            "unit": unit,
            "nominal": float(nominal[i]),
            "tolerance": tol.describe(unit, group_of(name)) if tol else None,
            "lower": _num(lower[i]),
            "upper": _num(upper[i]),
            "mean_err": float(s.mean[i]),
            "mean_err_se": float(s.std[i] / math.sqrt(n)),
            "std_err": float(s.std[i]),
            "rel_mean_err": float(s.mean[i] / abs(nominal[i])) if nominal[i] != 0 else None,
            "median_err": float(s.quantiles[0.5][i]),
            "ci95": [float(s.quantiles[0.025][i]), float(s.quantiles[0.975][i])],
            "min_err": float(s.minimum[i]),
            "max_err": float(s.maximum[i]),
            "max_abs_err": float(s.max_abs[i]),
            "checked": tol is not None,
            "pass": _rate(int(res.pass_count[i]), n),
            "conformity": _conformity(res, i, non_binary),
            "decision": decision[name] if decision else None,
            "histogram": display_histogram(s, i),
        }
        coefficients[name] = entry
    checked = [c for c in COEFFICIENTS if coefficients[c]["checked"]]
    failing = [c for c in checked if coefficients[c]["pass"]["count"] < n]
    # The coefficient that limits the pass rate: the one rejected most often (none at 100 %).
    limiting = min(failing, key=lambda c: coefficients[c]["pass"]["rate"]) if failing else None
    return RunSummary.model_validate(
        {
            "sweep_value": sweep_value,
            "samples": n,
            "path": res.path,
            "quantile_method": s.quantile_method,
            "coefficients": coefficients,
            "pass_all": {**_rate(res.pass_all_count, n), "limiting": limiting},
            "conformity_all": _conformity(res, 12, non_binary),
        }
    )
