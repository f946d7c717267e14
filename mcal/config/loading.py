"""YAML loading and the one-line messages for schema errors."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from ..engine.distributions import DISTRIBUTIONS
from ..errors import ConfigError
from .schema import UNION_TAGS


class DuplicateKey(yaml.YAMLError):
    """A key given twice in one YAML mapping.

    Parameters
    ----------
    key : object
        The key.
    line : int
        The line of its second occurrence.
    first : int
        The line of its first.
    """

    def __init__(self, key, line, first):
        super().__init__(f"duplicate key {key!r} at line {line} (first at line {first})")
        self.key, self.line, self.first = key, line, first


#: The largest config file read [bytes]: configs are a few kilobytes.
MAX_BYTES = 10_000_000
#: The deepest nesting of mappings and lists in a config (mcal's own schema needs 4).
MAX_DEPTH = 50
#: The most values a config may hold once its aliases (``*name``) are expanded: a handful of
#: aliases for repeated distributions is fine; an alias bomb (each alias doubling the last)
#: is refused before Python builds it.
MAX_NODES = 100_000


class TooLarge(yaml.YAMLError):
    """A document nested too deep or too large once its aliases are expanded."""


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-5`` (no dot) as a float, as engineers write it,
    refuses a key given twice in one mapping (PyYAML keeps the last one silently), and bounds
    the nesting depth and the size with aliases expanded (:data:`MAX_DEPTH`,
    :data:`MAX_NODES`) before any Python object is built.
    """

    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise TooLarge(
                    f"nested more than {MAX_DEPTH} levels deep at line {mark.line + 1}; a "
                    "config needs a few"
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_document(self, node):
        expanded = _expanded_size(node)
        if expanded > MAX_NODES:
            raise TooLarge(
                f"its aliases (*name) expand to {expanded:.3g} values, more than "
                f"{MAX_NODES:,}; write the values out or use fewer aliases"
            )
        return super().construct_document(node)

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue  # the base class reports an unhashable key
            line = key_node.start_mark.line + 1
            if key in seen:
                raise DuplicateKey(key, line, seen[key])
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def _expanded_size(root) -> int:
    """The number of nodes of a composed YAML graph with its aliases expanded (shared nodes
    counted at each use), in time linear in the graph (memoised per node).
    """
    memo: dict[int, int] = {}
    # Iterative post-order over the graph (a node is finished when its children are).
    stack = [(root, False)]
    while stack:
        node, ready = stack.pop()
        if id(node) in memo:
            continue
        if isinstance(node, yaml.ScalarNode):
            memo[id(node)] = 1
            continue
        children = (
            [c for pair in node.value for c in pair]
            if isinstance(node, yaml.MappingNode)
            else list(node.value)
        )
        if ready:
            memo[id(node)] = 1 + sum(memo[id(c)] for c in children)
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in memo)
    return memo[id(root)]


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def read_yaml(path: str | Path) -> tuple[Any, str]:
    """Parse a YAML config file with ``safe_load`` semantics, bounded in size,
    depth and alias expansion, duplicate keys refused.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    data : object
        The parsed document.
    text : str
        The file's text.

    Raises
    ------
    ConfigError
        One line naming the file (and the line where there is one): a folder or no file,
        unreadable, too large, not YAML, a duplicate key, too deep or too many values.
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"config file {str(path)!r} is a folder; give the YAML file in it")
    if not p.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise ConfigError(
                f"{path}: {size / 1e6:.1f} MB; a config is a YAML file of a few kilobytes (at "
                f"most {MAX_BYTES / 1e6:g} MB)"
            )
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot be read ({e.strerror or e})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{path}: not UTF-8 text (byte {e.start}: {raw[e.start : e.start + 1]!r}); save the "
            "config as UTF-8"
        ) from None
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except TooLarge as e:
        raise ConfigError(f"{path}: not read: {e}") from None
    except DuplicateKey as e:
        raise ConfigError(
            f"{path}: key {e.key!r} is given twice, at line {e.first} and at line {e.line}; "
            "give each key once (YAML would silently keep only the last)"
        ) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: the config must be a mapping of keys (name, unit, scheme, tilt, ...), "
            f"not {type(data).__name__}"
        )
    return data, text


# Union fields whose branches pydantic reports separately: one message for the field instead.
_UNION_HINTS = {
    "scheme": "expected a scheme name or a list of position codes",
    "sweep.tilt": "expected a list of tilt values or a mapping {angle, values}",
}
_DIST_HINT = "expected a number or a distribution mapping with dist: " + " | ".join(DISTRIBUTIONS)
_TYPE_WORDS = {
    "float_type": "expected a number",
    "int_type": "expected an integer",
    "int_from_float": "expected an integer",
    "string_type": "expected a text string",
    "bool_type": "expected true or false",
    "list_type": "expected a list",
    "dict_type": "expected a mapping of keys",
    "model_type": "expected a mapping of keys",
    "finite_number": "must be a finite number (not NaN or infinite)",
    "missing": "missing required key",
}


_CLASS_NAME = re.compile(r"^[A-Z][A-Za-z]*Spec$")
_SCALARS = ("str", "int", "float", "bool")
# Errors that only say "this branch of a union has another type": less telling than a
# constraint error from the branch that matched the type.
_BRANCH_TYPE_ERRORS = {
    "string_type",
    "list_type",
    "dict_type",
    "model_type",
    "float_type",
    "int_type",
    "union_tag_not_found",
}


def _path(loc: tuple) -> list:
    parts = []
    for item in loc:
        if isinstance(item, str) and (
            item in UNION_TAGS or "[" in item or _CLASS_NAME.match(item) or item in _SCALARS
        ):
            continue
        parts.append(item)
    return parts


def format_path(parts: list) -> str:
    """A pydantic error location as a config key path.

    Parameters
    ----------
    parts : list
        The error's ``loc``.

    Returns
    -------
    str
        ``'tilt.alpha.sigma'``, list indices in brackets.
    """
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _show(value: Any) -> str:
    if isinstance(value, float) and value != value:
        return "nan"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def describe_error(err: Any) -> str:
    """One sentence for one pydantic error: the value and what is allowed.

    Parameters
    ----------
    err : dict
        One of ``ValidationError.errors()``.

    Returns
    -------
    str
    """
    kind, ctx = err["type"], err.get("ctx") or {}
    parts = _path(err["loc"])
    if kind == "unknown_key":
        parts = parts + [ctx["key"]]
        return f"{format_path(parts)}: unknown key; allowed here: {ctx['allowed']}"
    if kind == "renamed_key":
        return f"{format_path(parts + [ctx['key']])}: {ctx['message']}"
    path = format_path(parts)
    if kind == "missing":
        return f"{path}: missing required key"
    if kind == "union_tag_invalid":
        return f"{path}: unknown distribution {ctx.get('tag')!r}; allowed: " + ", ".join(
            DISTRIBUTIONS
        )
    hint = _UNION_HINTS.get(path)
    if hint and kind in ("string_type", "list_type", "dict_type", "model_type"):
        msg = hint
    elif kind == "union_tag_not_found" or (
        kind == "float_type" and "number" in err["loc"] and not isinstance(err["input"], bool)
    ):
        msg = _DIST_HINT
    elif kind in _TYPE_WORDS:
        msg = _TYPE_WORDS[kind]
    elif kind in ("greater_than_equal", "greater_than", "less_than", "less_than_equal"):
        sign = {
            "greater_than_equal": ">=",
            "greater_than": ">",
            "less_than": "<",
            "less_than_equal": "<=",
        }[kind]
        bound = next(iter(ctx.values()))
        msg = f"must be {sign} {bound:g}"
    elif kind == "literal_error":
        msg = f"allowed: {ctx.get('expected')}"
    elif kind in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        if lo is None:
            lo = 1 if kind == "too_short" else 0
        msg = (
            "must have 3 entries (x, y, z)"
            if path.endswith(("k0", "k1"))
            else (
                f"must have at least {lo} entries"
                if kind == "too_short"
                else f"must have at most {hi} entries"
            )
        )
    else:
        msg = err["msg"].removeprefix("Value error, ")
    if not parts:  # a check across sections: its message names the keys
        return msg
    return f"{path} = {_show(err['input'])}: {msg}"


def schema_error(source: str, e: ValidationError) -> ConfigError:
    """A one-line ConfigError from a pydantic ValidationError: the first
    error's key, value and what is allowed.

    Parameters
    ----------
    source : str
        The config's file (or ``'<mapping>'``).
    e : pydantic.ValidationError
        The error.

    Returns
    -------
    ConfigError
    """
    errors = e.errors()
    first = errors[0]
    root = _path(first["loc"])[:1]
    same_field = [x for x in errors if _path(x["loc"])[:1] == root]
    specific = [x for x in same_field if x["type"] not in _BRANCH_TYPE_ERRORS]
    if len(same_field) > 1 and specific:
        first = specific[0]
    others = len(errors) - len(same_field)
    more = f" (and {others} more)" if others else ""
    return ConfigError(f"config error in {source}: {describe_error(first)}{more}")
