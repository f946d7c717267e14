"""Saving a campaign's results (summary.json, samples.parquet, preview.parquet, config.yaml)
and reading them back for ``mcal report``."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..errors import InputError
from .atomic import atomic_outputs

SUMMARY = "summary.json"
SAMPLES = "samples.parquet"
PREVIEW = "preview.parquet"
CONFIG = "config.yaml"


def summary_json(summary: dict) -> str:
    return json.dumps(summary, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def write_results(result, folder: str | Path, extra=None) -> list[Path]:
    """Write a :class:`mcal.workflow.CampaignResult` into ``folder``, atomically.

    ``extra`` is an optional callable ``extra(temp)`` writing more files (the report) in the
    same atomic step.
    """
    folder = Path(folder)
    with atomic_outputs(folder) as temp:
        temp(SUMMARY).write_text(summary_json(result.summary), encoding="utf-8")
        temp(CONFIG).write_text(result.campaign.resolved_yaml(), encoding="utf-8")
        result.preview.to_parquet(temp(PREVIEW), index=False)
        if result.samples is not None:
            result.samples.to_parquet(temp(SAMPLES), index=False)
        if extra is not None:
            extra(temp)
    names = [SUMMARY, CONFIG, PREVIEW] + ([SAMPLES] if result.samples is not None else [])
    return [folder / n for n in names]


def read_results(folder: str | Path) -> tuple[dict, pd.DataFrame, str]:
    """summary, preview and resolved config YAML of a results folder.

    Raises
    ------
    InputError
        If the folder or one of its files is missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder; run 'mcal run CONFIG -o {folder}' first")
    missing = [n for n in (SUMMARY, PREVIEW, CONFIG) if not (folder / n).is_file()]
    if missing:
        raise InputError(
            f"{folder}: no saved results ({', '.join(missing)} missing); "
            f"run 'mcal run CONFIG -o {folder}' first"
        )
    try:
        summary = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(f"{folder / SUMMARY}: not valid JSON (line {e.lineno}): {e.msg}") from None
    preview = pd.read_parquet(folder / PREVIEW)
    return summary, preview, (folder / CONFIG).read_text(encoding="utf-8")
