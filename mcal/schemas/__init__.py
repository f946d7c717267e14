"""JSON Schemas of mcal's result files, generated from the typed models.

``summary.schema.json`` (:class:`mcal.analysis.campaign_results.CampaignSummary`) and
``verdict.schema.json`` (:class:`mcal.analysis.attribution.results.VerdictFile`) and
``calibration.schema.json`` (:class:`mcal.analysis.calibration.results.CalibrationFile`) and
``design.schema.json`` (:class:`mcal.analysis.design_results.DesignFile`) ship with the
package;
``python -m mcal.schemas`` regenerates them (a test checks that the shipped files equal the
models' schemas, so they cannot drift).
"""

from __future__ import annotations

import json
import re
from importlib import resources

FILES = {
    "summary.schema.json": ("mcal.analysis.campaign_results", "CampaignSummary"),
    "verdict.schema.json": ("mcal.analysis.attribution.results", "VerdictFile"),
    "calibration.schema.json": ("mcal.analysis.calibration.results", "CalibrationFile"),
    "design.schema.json": ("mcal.analysis.design_results", "DesignFile"),
}


def generate(name: str) -> dict:
    """The JSON Schema of a result file from its model.

    Parameters
    ----------
    name : str
        A key of :data:`FILES` (``'summary.schema.json'``, …).

    Returns
    -------
    dict
        The schema (draft 2020-12).
    """
    import importlib

    module, cls = FILES[name]
    model = getattr(importlib.import_module(module), cls)
    schema = model.model_json_schema(by_alias=True)
    for definition in [schema, *schema.get("$defs", {}).values()]:
        _fields_described(definition)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = f"mcal/{name}"
    return schema


_ATTRIBUTES = re.compile(r"\n\nAttributes\n-+\n")
_ENTRY = re.compile(r"^(\w+) : [^\n]*\n((?:    [^\n]*\n?)+)", re.M)


def _fields_described(definition: dict) -> None:
    """A model's numpydoc Attributes section as its properties' descriptions: the
    definition keeps the summary above the section, each field gets its entry's text.
    """
    text = definition.get("description")
    if not text:
        return
    parts = _ATTRIBUTES.split(text, maxsplit=1)
    if len(parts) != 2:
        return
    definition["description"] = parts[0].rstrip()
    properties = definition.get("properties", {})
    for m in _ENTRY.finditer(parts[1] + "\n"):
        if m.group(1) in properties:
            words = " ".join(line.strip() for line in m.group(2).splitlines())
            properties[m.group(1)].setdefault("description", words.strip())


def load(name: str) -> dict:
    """The shipped JSON Schema of a result file.

    Parameters
    ----------
    name : str
        A key of :data:`FILES`.

    Returns
    -------
    dict
    """
    return json.loads(resources.files(__package__).joinpath(name).read_text(encoding="utf-8"))


def main() -> None:
    """Regenerate the shipped schema files from the models."""
    from pathlib import Path

    folder = Path(__file__).parent
    for name in FILES:
        (folder / name).write_text(json.dumps(generate(name), indent=2) + "\n", encoding="utf-8")
        print(f"wrote {folder / name}")


if __name__ == "__main__":
    main()
