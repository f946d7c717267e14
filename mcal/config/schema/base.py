"""The config schema's building blocks: the distribution union (one registry entry each,
:mod:`mcal.engine.distributions`) and the name and unit checks the sections share.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Annotated, Any, TypeAlias, Union

from pydantic import (
    BaseModel,
    Discriminator,
    Tag,
)
from pydantic_core import PydanticCustomError

from ...engine.distributions import DISTRIBUTIONS, Fixed, Normal, TruncNormal, Uniform
from ...physics.coefficients import COEFFICIENTS, GROUPS
from ...specbase import (
    Finite,
)

# --- distributions: one registry entry each (mcal.engine.distributions) --------------------

FixedSpec = Fixed.Spec
NormalSpec = Normal.Spec
UniformSpec = Uniform.Spec
TruncNormalSpec = TruncNormal.Spec
DIST_SPECS = {name: cls.Spec for name, cls in DISTRIBUTIONS.items()}


def _dist_tag(v: Any) -> str | None:
    if isinstance(v, BaseModel):  # serialising a validated spec
        return getattr(v, "dist", None)
    if isinstance(v, int | float):
        return "number"
    if isinstance(v, dict):
        return v.get("dist") if isinstance(v.get("dist"), str) else None
    return None


if TYPE_CHECKING:  # the registry's union is built at run time; statically a number or a spec
    DistSpec: TypeAlias = float | BaseModel
else:
    DistSpec = Annotated[
        Union[  # noqa: UP007 - built from the registry
            (Annotated[Finite, Tag("number")],)
            + tuple(Annotated[spec, Tag(name)] for name, spec in DIST_SPECS.items())
        ],
        Discriminator(_dist_tag),
    ]
#: The loc entries pydantic adds for the branches of DistSpec (stripped from error paths).
UNION_TAGS = frozenset({"number", *DIST_SPECS})


# --- sections ------------------------------------------------------------------------------


_NAMES = (*GROUPS, *COEFFICIENTS)


def _check_names(value: dict, what: str) -> dict:
    for key in value:
        if key not in _NAMES:
            raise PydanticCustomError(
                "unknown_name",
                "unknown {what} '{key}'; use a group (k0, k1, E) or a coefficient name "
                "(k0_x ... E_zy)",
                {"what": what, "key": key},
            )
    return value


_OUTPUT_UNIT = re.compile(r"^[A-Za-z0-9 /·.^_µΩ%-]{1,24}$")


def _output_unit(v: str) -> str:
    if not _OUTPUT_UNIT.match(v) or not v.strip():
        raise PydanticCustomError(
            "output_unit",
            "not a unit: letters, digits, spaces and / · . ^ - _ µ Ω %, at most 24 characters "
            "(e.g. 'pulse/s', 'mA')",
        )
    return v.strip()
