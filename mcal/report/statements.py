"""The words of a certificate's statements, generated from the numbers: each coefficient's
statement of conformity in ILAC-G8:09/2019 §4.2's terms and the definition of g. The PDF
(:mod:`.certificate`) and the Digital Calibration Certificate (:mod:`.dcc`) print the same.
"""

from __future__ import annotations

from ..physics.coefficients import STANDARD_GRAVITY
from . import format as fmt

#: ILAC-G8:09/2019 §4.2 statement per coefficient: (rule, statement) -> (the term, the words).
_G8 = {
    ("simple", "accept"): ("Pass", "the measured value lies within the acceptance limits "
                           "AL = TL ({limits}), simple acceptance (§4.2.1)"),
    ("simple", "reject"): ("Fail", "the measured value lies outside the acceptance limits "
                           "AL = TL ({limits}), simple acceptance (§4.2.1)"),
    ("guarded", "accept"): ("Pass", "acceptance based on guard band: the measured value lies "
                            "within the acceptance limits AL = TL ∓ w ({accept}, w = {w}) "
                            "(§4.2.2)"),
    ("guarded", "reject"): ("Fail", "rejection based on guard band: the measured value lies "
                            "outside the acceptance limits AL = TL ∓ w ({accept}, w = {w}) "
                            "(§4.2.2)"),
    ("non-binary", "pass"): ("Pass", "the measured value lies within the acceptance limits "
                             "AL = TL ∓ w ({accept}, w = {w}) (§4.2.3)"),
    ("non-binary", "conditional pass"): (
        "Conditional pass", "the measured value lies within the tolerance limits ({limits}) "
        "but in the guard band, outside AL = TL ∓ w ({accept}, w = {w}) (§4.2.3)"),
    ("non-binary", "conditional fail"): (
        "Conditional fail", "the measured value lies outside the tolerance limits ({limits}) "
        "by at most the guard band w = {w} (§4.2.3)"),
    ("non-binary", "fail"): ("Fail", "the measured value lies outside the tolerance limits "
                             "({limits}) by more than the guard band w = {w} (§4.2.3)"),
}  # fmt: skip


def conformity_words(c, rule: str) -> str | None:
    """One coefficient's statement of conformity in the ILAC-G8:09/2019
    §4.2 wording, with its limits, guard band and specific conformance probability p_c. Under
    simple acceptance the specific risk of a false accept, 1 − p_c, is stated for a pass (it
    reaches 50 % at a limit, ILAC-G8 §4.2.1).

    Parameters
    ----------
    c : CoefficientResult
        The coefficient's record in calibration.json (value, limits, w, p_c, statement).
    rule : str
        The decision rule (``'simple'``, ``'guarded'``, …).

    Returns
    -------
    str or None
        The statement; None when the coefficient is unchecked.

    References
    ----------
    ILAC-G8:09/2019 §4.2.
    """
    if c.statement is None:
        return None
    term, words = _G8[(rule, c.statement)]

    lo, hi, w = c.lower, c.upper, c.w
    accept = fmt.limits(None if lo is None else lo + w, None if hi is None else hi - w, c.U)
    text = words.format(limits=fmt.limits(lo, hi, c.U), accept=accept, w=fmt.result(w, c.U)[0])
    value, U = fmt.result(c.value, c.U)
    tail = f"; p_c {fmt.bounded_relation(c.p_c)}" if c.p_c is not None else ""
    if rule == "simple" and c.statement == "accept" and c.p_c is not None:
        risk = fmt.bounded_relation(1.0 - c.p_c).replace("= ", "of ").replace("< ", "below ")
        tail += f", a specific false-accept risk {risk}"
    return f"{term}: {value} ± {U} {c.unit}; {text}{tail}."


def gravity_words(file) -> str:
    """What g is on the certificate: the standard gravity, or the local
    value and its source.

    Parameters
    ----------
    file : CalibrationFile
        calibration.json's content (its ``gravity`` record).

    Returns
    -------
    str
        "g is the standard acceleration of gravity, 9.80665 m/s²", or the local value with
        its standard uncertainty and source ("source not stated" where none is given).
    """
    g = file.gravity or {"value": STANDARD_GRAVITY, "u": 0.0, "source": None, "standard": True}
    if g.get("standard"):
        text = f"g is the standard acceleration of gravity, {STANDARD_GRAVITY:g} m/s²"
        if g.get("u"):
            text += f" (standard uncertainty {fmt.sig(g['u'], 2)} m/s² of the local g against it)"
        return text
    text = f"g is the local acceleration of gravity, {g['value']:.6g} m/s²"
    if g.get("u"):
        text += f" (standard uncertainty {fmt.sig(g['u'], 2)} m/s²)"
    return text + (f", from {g['source']}" if g.get("source") else ", source not stated")


__all__ = ["conformity_words", "gravity_words"]
