"""Summary statistics of a run, as plain numbers (the content of summary.json).

Monte Carlo standard errors (JCGM 101:2008 §7.9 reports results with the number of digits
their standard error supports):

- mean error: ``std / sqrt(n)``;
- a pass rate p: the binomial ``sqrt(p (1 − p) / n)``; when p is 0 or 1 the 95 % one-sided
  bound of the rule of three (3/n) is given as well.

Conformity (JCGM 106:2012): a *good* unit has its true coefficient within the limits; the
*false reject* rate is P(estimate fails | good) — how often a good unit fails — and the
*false accept* rate is P(estimate passes | not good).
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.acceptance import Tolerance
from ..engine.simulate import SimulationResult
from ..physics.coefficients import COEFFICIENTS, UNITS, group_of


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _rate(k: int, n: int) -> dict:
    p = k / n if n else float("nan")
    out = {"rate": p, "se": math.sqrt(p * (1 - p) / n) if n else None, "count": int(k), "n": n}
    if n and k in (0, n):
        out["rule_of_three_95"] = 3.0 / n
    return out


def mean_estimate(entry: dict, name: str) -> float:
    """A coefficient's mean estimate from a summary.json run entry: nominal + mean error."""
    c = entry["coefficients"][name]
    return c["nominal"] + c["mean_err"]


def display_histogram(stats, i: int, target_bins: int = 60) -> dict:
    """A coarse histogram of column i for plots: the occupied part of the fine histogram,
    merged into about ``target_bins`` bins. Keys: lo, hi, counts, underflow, overflow."""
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


def _conformity(res: SimulationResult, i: int) -> dict:
    c = res.conformity
    good = int(c.good_pass[i] + c.good_fail[i])
    bad = int(c.bad_pass[i] + c.bad_fail[i])
    return {
        "p_true_within": good / res.n,
        "false_reject_rate": (int(c.good_fail[i]) / good) if good else None,
        "false_accept_rate": (int(c.bad_pass[i]) / bad) if bad else None,
        "counts": {
            "good_pass": int(c.good_pass[i]),
            "good_fail": int(c.good_fail[i]),
            "bad_pass": int(c.bad_pass[i]),
            "bad_fail": int(c.bad_fail[i]),
        },
    }


def summarise_run(
    res: SimulationResult,
    nominal: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tolerances: dict[str, Tolerance],
    form: str,
) -> dict:
    """The summary of one run (one sweep value) as a JSON-ready dict."""
    s = res.errors
    n = res.n
    coefficients = {}
    for i, name in enumerate(COEFFICIENTS):
        unit = UNITS[form][group_of(name)]
        tol = tolerances.get(name)
        entry = {
            "unit": unit,
            "nominal": float(nominal[i]),
            "tolerance": tol.describe(unit) if tol else None,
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
            "conformity": _conformity(res, i),
            "histogram": display_histogram(s, i),
        }
        coefficients[name] = entry
    checked = [c for c in COEFFICIENTS if coefficients[c]["checked"]]
    limiting = min(checked, key=lambda c: coefficients[c]["pass"]["rate"]) if checked else None
    return {
        "samples": n,
        "path": res.path,
        "quantile_method": s.quantile_method,
        "coefficients": coefficients,
        "pass_all": {**_rate(res.pass_all_count, n), "limiting": limiting},
        "conformity_all": _conformity(res, 12),
    }
