"""Short ``repr`` for mcal's result objects: one line that says what the object is.

A result holds thousands of numbers (a unit's verdict: every coefficient's posterior, the
diagnostics, the prior variants); printing it in a notebook or a log must not dump them.
Every result type's ``__repr__`` is one line of at most :data:`WIDTH` characters built here;
the full content stays in the attributes, ``to_json()`` and the files.
"""

from __future__ import annotations

from typing import Any

#: The longest repr line.
WIDTH = 160


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, str):
        return repr(v if len(v) <= 40 else v[:37] + "...")
    if isinstance(v, list | tuple | dict):
        return f"<{len(v)} {'items' if not isinstance(v, dict) else 'keys'}>"
    return repr(v)


def compact(kind: str, /, *positional: Any, **items: Any) -> str:
    """A one-line repr, ``kind(a, b, key=value, …)``, cut to :data:`WIDTH` characters.

    Parameters
    ----------
    kind : str
        The type's name.
    *positional
        Values shown first.
    **items
        Values shown as ``key=value``.

    Returns
    -------
    str
    """
    parts = [_value(p) for p in positional] + [f"{k}={_value(v)}" for k, v in items.items()]
    text = f"{kind}({', '.join(parts)})"
    return text if len(text) <= WIDTH else text[: WIDTH - 4] + "...)"


def scalar_fields(obj, limit: int = 4) -> dict:
    """The first fields of a pydantic record whose values are
    short scalars, for a one-line repr.

    Parameters
    ----------
    obj : pydantic.BaseModel
        The record.
    limit : int
        How many fields at most.

    Returns
    -------
    dict
        Field name to value.
    """
    out = {}
    for key in type(obj).model_fields:
        v = getattr(obj, key)
        if isinstance(v, str | int | float | bool) or v is None:
            out[key] = v
        if len(out) >= limit:
            break
    return out


__all__ = ["WIDTH", "compact", "scalar_fields"]
