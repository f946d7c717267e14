"""The strict pydantic base of every config model, and the number types they share.

Neutral ground: the engine's distribution registry (:mod:`mcal.engine.distributions`) and the
config schema (:mod:`mcal.config.schema`) both build on it, so a distribution's config spec
lives in its registry entry without the engine importing the config layer. Every model forbids
unknown keys (one message naming the allowed ones), refuses renamed keys with what replaced
them, is strict about types and frozen.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, ClassVar

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    model_validator,
)
from pydantic_core import PydanticCustomError

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(allow_inf_nan=False, ge=0)]
Positive = Annotated[float, Field(allow_inf_nan=False, gt=0)]


def file_stem(serial: str) -> str:
    """A serial as a safe file-name part.

    Parameters
    ----------
    serial : str
        The serial.

    Returns
    -------
    str
        Letters, digits, '.', '-' and '_' kept, every other character replaced by '_'.
    """
    return re.sub(r"[^A-Za-z0-9_.-]", "_", serial) or "_"


#: The longest serial mcal accepts (it names files: acceptance_<serial>.pdf, …).
SERIAL_MAX = 64
#: The longest one-line text field (a lab's name, address, …).
LINE_MAX = 500


#: Names of the control characters that have none in the Unicode database.
_CONTROL_NAMES = {
    "\0": "a NUL",
    "\t": "a TAB",
    "\n": "a LINE FEED (newline)",
    "\r": "a CARRIAGE RETURN",
    "\x1b": "an ESC",
    "\x7f": "a DELETE",
}


def text_problem(value: str, multiline: bool = False, max_length: int | None = None) -> str:
    """What is wrong with a user-supplied text that reaches
    the reports and files.

    Parameters
    ----------
    value : str
        The text.
    multiline : bool
        Whether newlines are allowed.
    max_length : int, optional
        The most characters allowed.

    Returns
    -------
    str
        '' when nothing; else what: a control character (a newline too, unless
        ``multiline``; the Unicode format characters such as the right-to-left override), or
        more than ``max_length`` characters.
    """
    import unicodedata

    for k, ch in enumerate(value):
        if multiline and ch in "\n\t":
            continue
        cat = unicodedata.category(ch)
        if cat in ("Cc", "Cf", "Zl", "Zp"):
            name = _CONTROL_NAMES.get(ch) or unicodedata.name(ch, "a control character")
            return f"holds {name} (U+{ord(ch):04X}) at position {k + 1}; " + (
                "give text, newlines and tabs only" if multiline else "give one line of text"
            )
    if max_length is not None and len(value) > max_length:
        return f"is {len(value)} characters long; at most {max_length} are allowed"
    return ""


def _text_check(multiline: bool, max_length: int | None):
    def check(v: str) -> str:
        problem = text_problem(v, multiline, max_length)
        if problem:
            raise PydanticCustomError("bad_text", problem)
        return v

    return AfterValidator(check)


#: One line of user text (lab fields, serials, prefixes): no control characters.
Line = Annotated[str, _text_check(False, LINE_MAX)]
#: A unit's serial: one line of at most :data:`SERIAL_MAX` characters.
Serial = Annotated[str, _text_check(False, SERIAL_MAX)]
#: Free text over several lines (a description): newlines and tabs, no other control character.
Text = Annotated[str, _text_check(True, 20 * LINE_MAX)]


def integral(v: Any) -> Any:
    """Accept 1e6 (a float with an integral value) where an
    integer is expected (a pydantic before-validator).

    Parameters
    ----------
    v : object
        The config's value.

    Returns
    -------
    object
        ``int(v)`` for a float with an integral value, else ``v`` unchanged (pydantic then
        checks it).
    """
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


Count = Annotated[int, BeforeValidator(integral), Field(ge=1)]
Probability = Annotated[float, Field(allow_inf_nan=False, gt=0.0, lt=1.0)]


class StrictModel(BaseModel):
    """Base of the config models: strict types, frozen, unknown and renamed keys refused."""

    model_config = ConfigDict(
        extra="forbid", strict=True, frozen=True, use_attribute_docstrings=True
    )
    #: Keys that existed once, with what replaced them (refused with this message).
    _renamed: ClassVar[dict[str, str]] = {}

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            allowed = list(cls.model_fields)
            for key in data:
                if key in cls._renamed:
                    raise PydanticCustomError(
                        "renamed_key", "{message}", {"key": str(key), "message": cls._renamed[key]}
                    )
                if key not in cls.model_fields:
                    raise PydanticCustomError(
                        "unknown_key",
                        "unknown key; allowed here: {allowed}",
                        {"key": str(key), "allowed": ", ".join(allowed)},
                    )
        return data


__all__ = [
    "LINE_MAX",
    "SERIAL_MAX",
    "Count",
    "Finite",
    "Line",
    "NonNegative",
    "Positive",
    "Probability",
    "Serial",
    "StrictModel",
    "Text",
    "integral",
    "text_problem",
]
