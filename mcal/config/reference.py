"""The configuration reference, generated from the pydantic schema (so it cannot drift).

:func:`config_reference` walks :class:`~mcal.config.schema.CampaignSpec` and writes one
Markdown table per section: key, what is allowed, default and the field's description (its
attribute docstring in :mod:`mcal.config.schema`). The documentation site renders it; a test
checks that every field has a description.
"""

from __future__ import annotations

import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from ..engine.distributions import DISTRIBUTIONS
from .schema import CampaignSpec

_DIST = "number or distribution (" + ", ".join(f"`{n}`" for n in DISTRIBUTIONS) + ")"


def _is_dist_union(args) -> bool:
    specs = {cls.Spec for cls in DISTRIBUTIONS.values()}
    return any(isinstance(a, type) and a in specs for a in args)


def _strip(annotation: Any) -> Any:
    """The annotation without Annotated metadata."""
    while get_origin(annotation) is typing.Annotated:
        annotation = get_args(annotation)[0]
    return annotation


def type_words(annotation: Any) -> str:
    """What a config field allows, in words.

    Parameters
    ----------
    annotation : object
        The field's type annotation.

    Returns
    -------
    str
        The allowed values or types for the configuration reference ("`a` or `b`", "list of
        …", "section (below)").
    """
    a = _strip(annotation)
    origin = get_origin(a)
    if origin is Literal:
        return " \\| ".join(f"`{v}`" for v in get_args(a))
    if origin in (Union, types.UnionType):
        args = [x for x in get_args(a) if x is not type(None)]
        stripped = [_strip(x) for x in args]
        if _is_dist_union(stripped):
            rest = [x for x in stripped if x is not float and not _is_spec(x)]
            return " or ".join([_DIST, *(type_words(x) for x in rest)])
        words = [type_words(x) for x in args]
        return " or ".join(dict.fromkeys(words))
    if origin is list:
        (item,) = get_args(a) or (Any,)
        return f"list of {type_words(item)}"
    if origin is dict:
        _, value = get_args(a)
        value_words = type_words(value)
        if value_words == "section (below)":
            value_words = "section (below, under each name)"
        return f"mapping: group or coefficient name → {value_words}"
    if isinstance(a, type) and issubclass(a, BaseModel):
        if _is_spec(a):
            return _DIST
        return "section (below)"
    return {float: "number", int: "integer", str: "text", bool: "`true` \\| `false`"}.get(
        a, getattr(a, "__name__", str(a))
    )


def _is_spec(a) -> bool:
    return isinstance(a, type) and a in {cls.Spec for cls in DISTRIBUTIONS.values()}


def _field_words(field) -> str:
    """:func:`type_words` with a fixed list length from the field's constraints."""
    words = type_words(field.annotation)
    lo = [getattr(m, "min_length", None) for m in field.metadata]
    hi = [getattr(m, "max_length", None) for m in field.metadata]
    n = next((x for x in lo if x is not None), None)
    if n is not None and n in hi and words.startswith("list of "):
        return f"list of {n} " + words[len("list of ") :].replace("number", "numbers")
    return words


def _default(field) -> str:
    if field.is_required():
        return "required"
    d = field.default
    if d is PydanticUndefined or d is None:
        return "—"
    if isinstance(d, BaseModel):
        dumped = d.model_dump(exclude_none=True)
        if "dist" in dumped:
            return "`" + _flow(dumped) + "`"
        return "(section defaults)"
    if isinstance(d, bool):
        return f"`{str(d).lower()}`"
    if d == {} or d == "":
        return "—"
    return f"`{_flow(d)}`"


def _flow(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_flow(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_flow(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _sections(model: type[BaseModel], path: str, out: list) -> None:
    rows = []
    nested = []
    for name, field in model.model_fields.items():
        key = f"{path}.{name}" if path else name
        desc = " ".join((field.description or "").split()).replace("|", "\\|")
        rows.append(f"| `{key}` | {_field_words(field)} | {_default(field)} | {desc} |")
        for suffix, sub in _models(field.annotation):
            nested.append((key + suffix, sub))
    doc = " ".join((model.__doc__ or "").split()).replace("|", "\\|")
    out.append(f"## `{path}`" if path else "## Top level")
    out.append("")
    out.append(doc)
    out.append("")
    out.append("| key | allowed | default | meaning |")
    out.append("| --- | --- | --- | --- |")
    out.extend(rows)
    out.append("")
    for key, sub in nested:
        _sections(sub, key, out)


def _models(annotation) -> list[tuple[str, type[BaseModel]]]:
    """Section models inside a field's annotation (not the distributions'), each with the
    key-path suffix it sits under ('' or '.<name>' for a mapping of sections).
    """
    a = _strip(annotation)
    if isinstance(a, type) and issubclass(a, BaseModel):
        return [] if _is_spec(a) else [("", a)]
    found: list[tuple[str, type[BaseModel]]] = []
    if get_origin(a) in (Union, types.UnionType):
        for x in get_args(a):
            found.extend(_models(x))
    if get_origin(a) is dict:  # tolerances: name -> section
        found.extend((".<name>" + suffix, m) for suffix, m in _models(get_args(a)[1]))
    return found


def distribution_reference() -> str:
    """A table of the tilt and spread distributions, from their registry."""
    lines = ["| `dist` | keys | meaning |", "| --- | --- | --- |"]
    for name, cls in DISTRIBUTIONS.items():
        keys = ", ".join(
            f"`{k}`" + ("" if f.is_required() else f" ({_flow(f.default)})")
            for k, f in cls.Spec.model_fields.items()
            if k != "dist"
        )
        doc = " ".join((cls.__doc__ or "").split())
        lines.append(f"| `{name}` | {keys} | {doc} |")
    return "\n".join(lines)


def config_reference() -> str:
    """The whole configuration reference as Markdown."""
    out: list[str] = []
    _sections(CampaignSpec, "", out)
    out.append("## Distributions")
    out.append("")
    out.append(
        "A number where a distribution may stand is a fixed value; a mapping names its `dist`:"
    )
    out.append("")
    out.append(distribution_reference())
    out.append("")
    return "\n".join(out)


def undocumented_fields() -> list[str]:
    """Key paths of config fields without a description (a test keeps this empty)."""
    missing: list[str] = []

    def walk(model, path):
        for name, field in model.model_fields.items():
            key = f"{path}.{name}" if path else name
            if not field.description:
                missing.append(key)
            for suffix, sub in _models(field.annotation):
                walk(sub, key + suffix)

    walk(CampaignSpec, "")
    return missing


__all__ = ["config_reference", "distribution_reference", "type_words", "undocumented_fields"]
