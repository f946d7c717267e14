"""The attribution decision rule: a pure function of posterior numbers (DESIGN §2.8).

Two posterior probabilities answer the engineer's two questions:

- ``p_beyond`` — P(the table is beyond its levelling spec | data), over the tilt angles the
  data identify;
- ``p_any_out`` — P(any true coefficient, with the tilt removed, is outside its tolerance |
  data).

With the threshold t, a probability ≥ t is a *yes*, ≤ 1 − t a *no*, anything between
*undecided*. The table's answer must also be the data's: the likelihood ratio of the best
explanation beyond the spec against the best within it (the tilt prior left out; the
coefficients' spike and slab kept) must reach the same odds t/(1 − t) in the same direction.
Otherwise only the prior decided — in the body convention a tilt α with the partner
misalignment changed by −Δ fits exactly as well as a change Δ of one misalignment on a level
table. A *yes* that only the prior gives is not a verdict (inconclusive); a *no* that only the
prior gives still lets the unit be rejected when it is out of tolerance in every explanation,
with the qualifier ``table-prior-decided``: the report then says that the data cannot tell
whether the table is within spec. A unit that passes every tolerance is accepted only with the
confidence a reject needs — P(every coefficient within tolerance | data) ≥ t — since a tilt
can hide a change as well as cause one; otherwise it is inconclusive (``hidden-failure``). No
verdict but inconclusive comes from a sampler that did not converge or from data that fit no
explanation. Where the data identify no tilt angle (a 180°-pair scheme's coefficients), the
table's state is not observed: a unit out of tolerance in every explanation is still
rejected, with the qualifier ``table-not-observable``; otherwise it is inconclusive. Nor from
data that two pure explanations fit equally well by their fit alone — a
tilt with the unit unchanged, and a level table with at most two coefficients changed (in the
body convention a rotation of the unit about one axis is exactly a tilt) — whatever the priors
(``data_undecided``). A failing
unit gets the verdict of the first row of :data:`RULES` whose two answers match; otherwise,
or when a precondition fails (the sampler did not converge, the data fit no explanation, the
data carry no information on the tilt), it is *inconclusive*, with the reasons. The
report's wording of the rule is generated from :data:`RULES`, so the text cannot drift from
the code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VERDICTS = ("accept", "suspect-turntable", "reject-unit", "turntable-and-unit", "inconclusive")


@dataclass(frozen=True)
class Rule:
    """A verdict for a failing unit: the answers it needs (``'yes'`` or ``'no'``).

    Attributes
    ----------
    verdict : str
        The verdict.
    beyond : str
        Answer on p_beyond.
    out : str
        Answer on p_any_out.
    meaning : str
        What it means, in words.
    """

    verdict: str
    beyond: str  # answer on p_beyond
    out: str  # answer on p_any_out
    meaning: str


RULES = (
    Rule("suspect-turntable", "yes", "no", "the table is out of level and the unit is fine"),
    Rule("reject-unit", "no", "yes", "the table is within spec and the unit has changed"),
    Rule(
        "turntable-and-unit", "yes", "yes", "the table is out of level and the unit fails even so"
    ),
)

#: Qualifiers of a verdict that stands (codes; the report words them).
QUALIFIERS = {
    "table-not-observable": (
        "with this scheme and these data the tilt has no first-order effect on the "
        "coefficients, so the table's level is not observed — and a tilt within the prior "
        "cannot cause the failure either"
    ),
    "table-prior-decided": (
        "the data cannot tell whether the table is within its levelling spec: a tilt beyond "
        "it with another coefficient changed fits about as well, and only the prior prefers "
        "the level table"
    ),
}

#: Reasons a verdict is inconclusive, as codes (the report words them).
REASONS = {
    "not-converged": "the sampler did not converge",
    "misfit": "the measurement fits no explanation (posterior predictive check)",
    "no-tilt-information": "the data carry no information on the tilt",
    "table-undecided": "the data cannot tell whether the table is within its levelling spec",
    "prior-decided": (
        "the data fit a tilted table and a changed unit about equally well (a tilt alone "
        "against at most two changed coefficients on a level table, or a tilt beyond the spec "
        "against one within it): only the priors tell them apart"
    ),
    "unit-undecided": "the data cannot tell whether the unit is within tolerance",
    "hidden-failure": (
        "the measured coefficients pass, but once the tilt is removed the unit may be out of "
        "tolerance: a tilt may hide a change"
    ),
    "unit-within-tolerance": (
        "the table is within its levelling spec and the unit within tolerance once the tilt is "
        "removed: the failure comes from the measurement (the tilt the spec allows, the noise)"
    ),
}


def answer(p: float, threshold: float) -> str:
    """A probability's answer at a decision threshold.

    Parameters
    ----------
    p : float
        The probability.
    threshold : float
        The threshold t, in (0.5, 1).

    Returns
    -------
    str
        ``'yes'`` (p ≥ t), ``'no'`` (p ≤ 1 − t) or ``'undecided'``.
    """
    if p >= threshold:
        return "yes"
    if p <= 1.0 - threshold:
        return "no"
    return "undecided"


@dataclass(frozen=True)
class DecisionInput:
    """What the rule reads (all posterior numbers, no text).

    Attributes
    ----------
    measured_fails : bool
        A measured coefficient fails its tolerance.
    p_beyond : float
        P(table beyond spec | data).
    p_any_out : float
        P(some coefficient out of tolerance, the tilt removed | data).
    converged : bool
        The sampler converged.
    misfit : bool
        The fit check rejects every explanation.
    tilt_informative : bool
        The data identify some tilt angle.
    log_lr_beyond : float
        Log of the data's own likelihood ratio, best explanation beyond the spec against
        best within it (the tilt prior left out). The table's answer must have the data's
        support.
    data_undecided : bool
        The best tilt-only and the best change-only explanations fit equally well by their
        fit alone (no prior at all): the priors, not the data, would pick the cause.
    """

    measured_fails: bool
    p_beyond: float
    p_any_out: float
    converged: bool = True
    misfit: bool = False
    tilt_informative: bool = True
    #: log of the data's own likelihood ratio, best explanation beyond the spec against best
    #: within it (the tilt prior left out). The table's answer must have the data's support.
    log_lr_beyond: float = 0.0
    #: The best tilt-only and the best change-only explanations fit equally well by their fit
    #: alone (no prior at all): the priors, not the data, would pick the cause.
    data_undecided: bool = False


@dataclass(frozen=True)
class Decision:
    """A verdict with the reasons it is inconclusive and the qualifiers it does not claim.

    Attributes
    ----------
    verdict : str
        The verdict.
    reasons : tuple[str, ...]
        Why inconclusive.
    qualifiers : tuple[str, ...]
        What a standing verdict does not claim.
    """

    verdict: str
    reasons: tuple[str, ...] = ()  # why inconclusive
    qualifiers: tuple[str, ...] = ()  # what a standing verdict does not claim


def decide(x: DecisionInput, threshold: float = 0.95) -> Decision:
    """The verdict of a unit from its decision input.

    Parameters
    ----------
    x : DecisionInput
        What the verdict depends on: the probabilities, the checks (fit, convergence,
        identifiability, the data-alone comparison) and whether the measured values fail.
    threshold : float
        The decision threshold t.

    Returns
    -------
    Decision
        The verdict, its qualifiers and the reasons behind an inconclusive one (codes of
        :data:`REASONS`).
    """
    if not 0.5 < threshold < 1.0:
        raise ValueError(f"threshold {threshold} must be in (0.5, 1)")
    if x.misfit:
        return Decision("inconclusive", ("misfit",))
    if not x.converged:
        return Decision("inconclusive", ("not-converged",))
    if not x.measured_fails:
        if answer(x.p_any_out, threshold) == "no":
            return Decision("accept")
        return Decision("inconclusive", ("hidden-failure",))
    reasons = []
    if not x.tilt_informative:
        # The table's state is not observed, and so it cannot have caused the failure to
        # first order either: a unit out of tolerance in every explanation is rejected.
        if answer(x.p_any_out, threshold) == "yes":
            return Decision("reject-unit", (), ("table-not-observable",))
        return Decision("inconclusive", ("no-tilt-information",))
    if x.data_undecided:
        return Decision("inconclusive", ("prior-decided",))
    b, o = answer(x.p_beyond, threshold), answer(x.p_any_out, threshold)
    needed = np.log(threshold / (1.0 - threshold))  # the threshold's odds, in the likelihood
    qualifiers: tuple[str, ...] = ()
    if b == "yes" and x.log_lr_beyond < needed:
        return Decision("inconclusive", ("prior-decided",))
    if b == "no" and x.log_lr_beyond > -needed:
        if o != "yes":
            return Decision("inconclusive", ("prior-decided",))
        qualifiers = ("table-prior-decided",)
    for rule in RULES:
        if (rule.beyond, rule.out) == (b, o):
            return Decision(rule.verdict, (), qualifiers)
    if b == "undecided":
        reasons.append("table-undecided")
    if o == "undecided":
        reasons.append("unit-undecided")
    if (b, o) == ("no", "no"):
        reasons.append("unit-within-tolerance")
    return Decision("inconclusive", tuple(reasons))


__all__ = [
    "QUALIFIERS",
    "REASONS",
    "RULES",
    "VERDICTS",
    "Decision",
    "DecisionInput",
    "answer",
    "decide",
]
