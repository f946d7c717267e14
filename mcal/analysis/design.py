"""Turntable and scheme design against target risks (``mcal design``).

The question a lab manager asks before buying or re-levelling a turntable: how level must the
table be, and which scheme should we use, so that the producer's and consumer's risks stay
under their targets?

For each scheme (in the config's tilt convention):

- the exact first-order sensitivity of every estimated coefficient to α, β, γ at zero tilt
  (:func:`sensitivity`: the noise-free estimate is linear in R, so its derivative is the
  estimate with R replaced by the generator of each rotation), and which coefficients tilt
  cannot move at first order;
- the global risks of the unit (JCGM 106 §9.5, joint) as functions of the levelling spec s:
  the tilt uniform on ±s per angle (α, β, and γ in the body convention), the config's noise,
  unit spread and decision rule (u measured at each s from the same calibrations). Every s of
  every scheme uses the same random stream (common random numbers), so the curves are smooth
  and their differences are the spec's, not Monte Carlo noise;
- the largest spec on the grid below which both risks stay under their targets (none: "no
  spec is level enough", even a level table exceeds a target), refined by bisection (in log
  spec, same random stream) between that grid value and the next, and the scheme that allows
  the loosest table (the first of equals: in the body convention every full-rank scheme gives
  the same coefficients, K̂ = K Rᵀ).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .._version import __version__
from ..conformity import mc_rate
from ..engine.distributions import Uniform
from ..engine.simulate import simulate_arrays
from ..model.sources import require_honoured
from ..parallel import pmap
from ..physics.coefficients import COEFFICIENTS, convert
from ..physics.model import CONVENTIONS, coefficients_from_M
from ..physics.schemes import build_scheme
from ..seeds import DESIGN_STREAM
from .acceptance import apply_rule
from .attribution.priors import ANGLES, output_jacobian
from .design_levers import binding_constraint, largest_spec, rank_schemes, term_effects, terms_lever
from .design_results import DesignFile
from .setup import CampaignSetup

ARCSEC = np.pi / 648000.0
#: The default grid of levelling specs [arcsec]: 0 (the noise alone) and 19 values from 0.5″
#: to 7200″ (2°), evenly spaced in log — navigation-grade tables to the seed paper's tilts.
DEFAULT_SPECS = (0.0, *np.round(np.geomspace(0.5, 7200.0, 19), 3).tolist())
#: A first-order sensitivity below this (relative to the coefficient's scale) is zero.
ZERO = 1e-12

_GENERATORS = np.array(
    [
        [[0, 0, 0], [0, 0, -1], [0, 1, 0]],  # d Rx/dα at 0
        [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],  # d Ry/dβ
        [[0, -1, 0], [1, 0, 0], [0, 0, 0]],  # d Rz/dγ
    ],
    dtype=float,
)


def sensitivity(scheme, convention: str, nominal: np.ndarray, form: str) -> np.ndarray:
    """The first-order sensitivity of each estimated coefficient to the tilt
    angles at zero tilt.

    The noise-free estimate M(R) is affine in R in both conventions (body: M = [k0; K R];
    level: M = [k0; K T Rᵀe_U] with T the scheme's projection), so its derivative along a
    rotation generator G is exactly M(G) − M(0).

    Parameters
    ----------
    scheme : Scheme
        The calibration scheme.
    convention : {'body', 'level'}
        The tilt convention (DESIGN §2.4).
    nominal : ndarray[12]
        Nominal coefficients, in the form ``form``.
    form : {'output', 'normalised'}
        The coefficients' form.

    Returns
    -------
    ndarray[12, 3]
        d(estimated coefficient)/d(α, β, γ), in the coefficient's unit per arcsec.
    """
    c_out = convert(np.asarray(nominal, dtype=float), form, "output")
    image = CONVENTIONS[convention].image
    zero = coefficients_from_M(image(c_out, scheme, np.zeros((3, 3, 1))))[:, 0]
    d_out = np.column_stack(
        [coefficients_from_M(image(c_out, scheme, G[:, :, None]))[:, 0] - zero for G in _GENERATORS]
    )  # [12, 3] output form per rad
    J = output_jacobian(np.asarray(nominal, dtype=float), form)  # d out / d form
    return np.linalg.solve(J, d_out) * ARCSEC


#: Bisection steps (in log spec) that refine the largest spec between two grid values.
REFINE = 8


@dataclass(frozen=True)
class DesignTask:
    """One scheme's risk curves (a picklable unit of work).

    Attributes
    ----------
    setup : CampaignSetup
        The campaign's config resolved for the analysis
        (:func:`mcal.config.resolve.campaign_setup`).
    scheme : str
        The scheme's name.
    specs : tuple
        The levelling specs [arcsec].
    samples : int
        Calibrations per spec.
    index : int
        The scheme's index (its random stream).
    producer : float
        The joint R_P target.
    consumer : float
        The joint R_C target.
    """

    setup: CampaignSetup
    scheme: str
    specs: tuple
    samples: int
    index: int
    producer: float = 0.01
    consumer: float = 0.001


def _scheme(setup: CampaignSetup, name: str):
    """The scheme ``name``, or the config's own for ``'config'``."""
    return setup.scheme if name == "config" else build_scheme(name)


def _tilt_within(setup: CampaignSetup, spec: float):
    """The campaign's tilt with α, β (and γ in the body convention) uniform on ±spec."""
    t = setup.model.tilt
    s = spec * ARCSEC
    u = Uniform(-s, s)
    gamma = u if t.convention == "body" else t.gamma
    return replace(t, alpha=u, beta=u, gamma=gamma, equal=False)


def scheme_curves(task: DesignTask) -> dict:
    """One scheme's joint risks against the levelling spec: at each spec of
    the task, ``task.samples`` calibrations with α, β (and γ in the body convention) uniform
    on ±spec, the rule applied with u from their own error spread; then the largest spec that
    meets both targets, refined between grid points by bisection on the same random stream.

    Parameters
    ----------
    task : DesignTask
        The setup, the scheme, the specs [arcsec], the samples and the risk targets.

    Returns
    -------
    dict
        ``scheme``, ``codes``, ``curve`` (per spec: the joint consumer's and producer's risks,
        the pass and conforming rates as :func:`mcal.conformity.mc_rate` records, the smallest
        TUR and its coefficient), ``max_spec_grid`` and ``max_spec`` [arcsec] (None when even
        the smallest spec misses a target).

    References
    ----------
    JCGM 106:2012 §9 (global risks, here joint over the checked coefficients).
    """
    setup = task.setup
    scheme = _scheme(setup, task.scheme)
    lower, upper = setup.limits
    rule = setup.decision_rule
    priors = setup.priors()  # used by a risk-based guard band only
    checked = np.isfinite(lower) | np.isfinite(upper)

    def row(spec):
        true, est = _calibrations(setup, task.scheme, spec, task.samples)
        err = est - true
        u = err.std(axis=1, ddof=1)
        n = task.samples
        acc = apply_rule(rule, u, u / np.sqrt(2 * (n - 1)), n, lower, upper, priors, "design")
        good = ((true >= lower[:, None]) & (true <= upper[:, None]))[checked].all(axis=0)
        passed = ((est >= acc.accept_lower[:, None]) & (est <= acc.accept_upper[:, None]))[
            checked
        ].all(axis=0)
        two_sided = np.isfinite(lower) & np.isfinite(upper) & (u > 0)
        tur = np.where(
            two_sided, 0.5 * (upper - lower) / (rule.k * np.where(u > 0, u, 1.0)), np.inf
        )
        worst = int(np.argmin(tur))
        return {
            "spec_arcsec": float(spec),
            "consumer_risk": mc_rate(int((~good & passed).sum()), n),
            "producer_risk": mc_rate(int((good & ~passed).sum()), n),
            "pass": mc_rate(int(passed.sum()), n),
            "p_conforming": mc_rate(int(good.sum()), n),
            "tur_min": float(tur[worst]) if np.isfinite(tur[worst]) else None,
            "tur_min_coefficient": COEFFICIENTS[worst] if np.isfinite(tur[worst]) else None,
        }

    rows = [row(spec) for spec in task.specs]
    grid = largest_spec(rows, task.producer, task.consumer)
    refined = grid
    nxt = [r["spec_arcsec"] for r in rows if grid is not None and r["spec_arcsec"] > grid]
    if grid is not None and grid > 0 and nxt:
        lo, hi = grid, nxt[0]  # within targets at lo, not at hi (same random stream)
        for _ in range(REFINE):
            mid = float(np.sqrt(lo * hi))
            r = row(mid)
            ok = r["producer_risk"]["rate"] <= task.producer
            ok &= r["consumer_risk"]["rate"] <= task.consumer
            lo, hi = (mid, hi) if ok else (lo, mid)
        refined = lo
    return {
        "scheme": task.scheme,
        "codes": list(scheme.codes),
        "curve": rows,
        "max_spec_grid": grid,
        "max_spec": refined,
    }


def _calibrations(setup, scheme_name: str, spec: float, samples: int):
    """(true, est) [12, n] of ``samples`` calibrations of one scheme with the tilt uniform on
    ±spec, on the design's random stream (the same numbers as its risk curve at that spec).
    """
    scheme = _scheme(setup, scheme_name)
    base = replace(setup.model, scheme=scheme)
    model = replace(base, tilt=_tilt_within(setup, spec))
    return simulate_arrays(model, samples, setup.seed, DESIGN_STREAM)


def guard_lever(setup, scheme_name: str, spec: float, samples: int, consumer: float) -> dict:
    """The smallest guard band w = r·U (U = k·u per coefficient, u the
    coefficient's error spread at this spec) of a guarded binary rule (ILAC-G8 §4.2.2) that
    brings the joint consumer's risk to its target, and the producer's risk it costs, on the
    design's own calibrations of one scheme at one spec.

    A unit is accepted under r when every checked coefficient is at least r·U inside its limits:
    when its smallest margin m = min_i (distance to the nearer limit)/U_i is ≥ r. So R_C(r) =
    P(non-conforming, m ≥ r) falls stepwise in r, and the smallest r with at most
    ⌊target·n⌋ accepted non-conforming units is just above the (⌊target·n⌋ + 1)-th largest
    margin among them (exact on these samples; r = 0 where simple acceptance already meets the
    target).

    Parameters
    ----------
    setup : CampaignSetup
        The campaign's config resolved for the analysis (its lot, noise, tolerances and
        coverage factor).
    scheme_name : str
        A scheme name, or ``'config'`` for the config's own scheme.
    spec : float
        The levelling spec [arcsec].
    samples : int
        Calibrations simulated.
    consumer : float
        The joint consumer's risk target, a probability.

    Returns
    -------
    dict
        ``r``, whether it leaves an acceptance interval (``feasible``), the consumer's and
        producer's risks under it and the producer's risk under simple acceptance
        (:func:`mcal.conformity.mc_rate` records).

    References
    ----------
    ILAC-G8:09/2019 §4.2.2; JCGM 106:2012 §8.
    """
    lower, upper = setup.limits
    true, est = _calibrations(setup, scheme_name, spec, samples)
    n = est.shape[1]
    u = (est - true).std(axis=1, ddof=1)
    U = setup.decision_rule.k * u
    checked = np.isfinite(lower) | np.isfinite(upper)
    distance = np.minimum(est - lower[:, None], upper[:, None] - est)  # > 0 inside the limits
    with np.errstate(divide="ignore", invalid="ignore"):  # U = 0: w = r·U = 0 for every r
        margin = np.where(
            U[:, None] > 0, distance / U[:, None], np.where(distance >= 0, np.inf, -np.inf)
        )
    m = margin[checked].min(axis=0)
    good = ((true >= lower[:, None]) & (true <= upper[:, None]))[checked].all(axis=0)
    allowed = int(np.floor(consumer * n))
    bad = np.sort(m[~good])[::-1]
    r = 0.0
    if len(bad) > allowed and bad[allowed] >= 0:
        r = float(np.nextafter(bad[allowed], np.inf))
    accepted = m >= r
    with np.errstate(divide="ignore"):
        half = 0.5 * (upper - lower)[checked] / U[checked]
    return {
        "scheme": scheme_name,
        "spec_arcsec": float(spec),
        "r": r,
        "feasible": bool(np.all(r < half)),
        "consumer_risk": mc_rate(int((~good & accepted).sum()), n),
        "producer_risk": mc_rate(int((good & ~accepted).sum()), n),
        "producer_risk_simple": mc_rate(int((good & (m < 0)).sum()), n),
    }


def design(
    setup,
    schemes,
    specs=DEFAULT_SPECS,
    samples=100_000,
    producer=0.01,
    consumer=0.001,
    workers: int = 1,
    executor=None,
    progress=None,
) -> DesignFile:
    """The design study (module docstring): per scheme, the joint risks against
    the levelling spec, the largest spec that meets the targets, the ranking at the table's
    spec, the binding constraint and the levers (guard band, levelling spec, TUR, IEEE 1293
    terms).

    Parameters
    ----------
    setup : CampaignSetup
        The campaign's config resolved for the analysis
        (:func:`mcal.config.resolve.campaign_setup`).
    schemes : sequence of str
        Scheme names (``'config'`` for the config's own).
    specs : sequence of float
        The levelling specs of the curves [arcsec].
    samples : int
        Calibrations per scheme and spec.
    producer, consumer : float
        The joint producer's and consumer's risk targets, probabilities.
    workers : int
        Processes for the schemes' curves (the numbers do not depend on it).
    executor : optional
        A :mod:`mcal.compute` executor (a Dask cluster), used in place of ``workers``.
    progress : callable, optional
        ``progress(done, total)``, called as schemes finish.

    Returns
    -------
    DesignFile
        The typed design.json (:class:`~.design_results.DesignFile`).

    References
    ----------
    JCGM 106:2012 §9; ILAC-G8:09/2019 §4.
    """
    require_honoured("design", setup.model)
    reference = setup.levelling_spec  # the table's own spec, where stated
    specs = tuple(sorted({float(s) for s in specs} | ({float(reference)} if reference else set())))
    tasks = [
        DesignTask(setup, s, specs, samples, k, producer, consumer) for k, s in enumerate(schemes)
    ]
    if executor is not None:
        curves = list(executor.imap(scheme_curves, tasks, progress))
    else:
        curves = pmap(scheme_curves, tasks, workers, progress)
    convention = setup.convention
    out = {}
    for name, c in zip(schemes, curves, strict=True):
        scheme = _scheme(setup, name)
        S = sensitivity(scheme, convention, setup.nominal, setup.form)
        scale = np.maximum(np.abs(setup.nominal), 1.0)
        free = [COEFFICIENTS[i] for i in range(12) if np.all(np.abs(S[i]) <= ZERO * scale[i])]
        out[name] = {
            "codes": c["codes"],
            "sensitivity": {
                COEFFICIENTS[i]: {ANGLES[a]: float(S[i, a]) for a in range(3)} for i in range(12)
            },
            "first_order_free": free,
            "max_spec_arcsec": c["max_spec"],
            "max_spec_grid_arcsec": c["max_spec_grid"],
            "risks": c["curve"],
            "terms": term_effects(setup, scheme),
        }
    feasible = {k: v["max_spec_arcsec"] for k, v in out.items() if v["max_spec_arcsec"] is not None}
    recommended = max(feasible, key=lambda k: feasible[k]) if feasible else None
    ref = float(reference) if reference else specs[0]
    ranking = rank_schemes(out, ref, producer, consumer)
    guard = guard_lever(setup, ranking[0]["scheme"], ref, samples, consumer)
    binding, levers = binding_constraint(out, ranking, ref, producer, consumer, setup, guard)
    lever = terms_lever(out, ranking[0]["scheme"], setup)
    if lever is not None:
        levers = [*levers, lever]
    return DesignFile.model_validate(
        {
            "mcal_version": __version__,
            "name": setup.name,
            "config_sha256": setup.config_sha256,
            "convention": convention,
            "form": setup.form,
            "samples": samples,
            "targets": {"producer_risk": producer, "consumer_risk": consumer},
            "specs_arcsec": list(specs),
            "decision_rule": setup.decision_rule.describe(),
            "tilt_model": (
                "α, β"
                + (", γ" if convention == "body" else "")
                + " uniform on ±spec; everything else (noise, unit spread, tolerances, rule) from "
                "the config; the same random stream at every spec (common random numbers)"
            ),
            "risk_definitions": {
                "consumer_risk": "P(the unit is non-conforming and accepted), joint, JCGM 106 §9.5",
                "producer_risk": "P(the unit is conforming and rejected), joint, JCGM 106 §9.5",
            },
            "schemes": out,
            "recommended": recommended,
            "reference_spec_arcsec": ref,
            "ranking": ranking,
            "binding": binding,
            "levers": levers,
            "guard_band": guard,
        }
    )


__all__ = [
    "DEFAULT_SPECS",
    "design",
    "guard_lever",
    "largest_spec",
    "scheme_curves",
    "sensitivity",
]
