"""``mcal schemes``: every named position scheme with its positions, and with ``--terms`` what
each identifies of the IEEE 1293 terms (:func:`mcal.physics.ieee1293.observability`).
"""

from __future__ import annotations

from ..errors import McalError
from ..physics.ieee1293 import TERMS, observability
from ..physics.schemes import SCHEMES, build_scheme


def _force(v: float) -> str:
    r = round(float(v))
    return f"{r:+d}" if abs(v - r) < 1e-12 and r else (" 0" if abs(v) < 1e-12 else f"{v:+.3f}")


def terms_of(text: str | None) -> list[str]:
    """``--terms K2,K3`` as term names.

    Parameters
    ----------
    text : str or None
        The option's value.

    Returns
    -------
    list of str
        Keys of :data:`mcal.physics.ieee1293.TERMS` (empty for None).

    Raises
    ------
    McalError
        One line naming an unknown term and the known ones.
    """
    if not text:
        return []
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in TERMS]
    if bad:
        raise McalError(f"--terms {bad[0]}: unknown term; allowed {', '.join(TERMS)}")
    return names


def observability_lines(scheme, terms: list[str]) -> list[str]:
    """The observability of terms by a
    scheme in words, one line per finding.

    Parameters
    ----------
    scheme : Scheme
        The scheme.
    terms : list of str
        Keys of :data:`mcal.physics.ieee1293.TERMS`.

    Returns
    -------
    list of str
        What is identified, and where each left-out term goes in the linear fit.
    """
    o = observability(scheme, terms)
    ok = [n for n, v in o.identified.items() if v]
    lines = [f"  identified together: {', '.join(ok) or 'none'}"]
    for name, why in o.confounded.items():
        lines.append(f"  not identified: {name} — {why}")
    by_term: dict[str, list[str]] = {}
    for a in o.aliases:
        by_term.setdefault(a.term, []).append(f"{a.coefficient} × {a.factor:.4g}")
    for term, where in by_term.items():
        lines.append(f"  left out of the fit, {term} goes into {', '.join(where)}")
    silent = [n for n in o.identified if n not in by_term]
    if silent:
        lines.append(f"  left out of the fit, no coefficient sees: {', '.join(silent)}")
    return lines


def main(args) -> int:
    """``mcal schemes`` with the parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (:func:`mcal.cli.build_parser`).

    Returns
    -------
    int
        The exit status, 0; an error is raised as :class:`~mcal.errors.McalError` and reported
        in one line by :func:`mcal.cli.main` (exit status 1).
    """
    terms = terms_of(getattr(args, "terms", None))
    for name, info in SCHEMES.items():
        s = build_scheme(name)
        print(f"{name}: {s.n_positions} positions — {info.description}")
        if terms:
            print("\n".join(observability_lines(s, terms)))
            continue
        for k, (code, u) in enumerate(zip(s.codes, s.U, strict=True), 1):
            f = " ".join(_force(v) for v in u)
            print(f"  {k:2d}  {code}  u = [{f}] g")
    return 0
