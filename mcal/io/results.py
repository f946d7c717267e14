"""Saving a campaign's results (summary.json, samples.parquet, preview.parquet, config.yaml)
and reading them back for ``mcal report``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..analysis.campaign_results import SCHEMA_VERSION, CampaignSummary
from ..errors import InputError
from .atomic import atomic_outputs
from .folder import OutputFolder

SUMMARY = "summary.json"
SAMPLES = "samples.parquet"
PREVIEW = "preview.parquet"
CONFIG = "config.yaml"


def summary_json(summary) -> str:
    """summary.json's text.

    Parameters
    ----------
    summary : CampaignSummary or dict
        The typed summary (or a plain dict).

    Returns
    -------
    str
        Its JSON serialisation.
    """
    if hasattr(summary, "to_json"):
        return summary.to_json()
    return json.dumps(summary, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def identity(campaign, command: str) -> dict:
    """The run's identity for the manifest.

    Parameters
    ----------
    campaign : Campaign
        The validated config.
    command : str
        The command.

    Returns
    -------
    dict
        The command, the campaign's name, the config's SHA-256, its source and the seed.
    """
    return {
        "command": command,
        "name": campaign.name,
        "config_sha256": campaign.sha256,
        "source": campaign.source,
        "seed": campaign.spec.seed,
    }


def write_results(result, folder: OutputFolder | str | Path, extra=None):
    """Write a campaign run into a folder, atomically, with its manifest;
    files of the folder's previous run that this one does not write are removed.

    Parameters
    ----------
    result : CampaignResult
        The run (:func:`mcal.run`).
    folder : OutputFolder, str or Path
        The output folder (claimed by :func:`mcal.io.folder.claim`, or a path claimed here).
    extra : callable, optional
        ``extra(temp)`` writing more files (the report) in the same atomic step.

    Returns
    -------
    Outputs
        :class:`~mcal.io.atomic.Outputs`: written, removed and foreign files.
    """
    store = getattr(result, "store", None)
    with atomic_outputs(folder, identity(result.campaign, "run")) as temp:
        temp(SUMMARY).write_text(summary_json(result.record), encoding="utf-8")
        temp(CONFIG).write_text(result.campaign.resolved_yaml(), encoding="utf-8")
        result.preview.to_parquet(temp(PREVIEW), index=False)
        moved = False
        if store is not None:
            # the streamed file: moved into place on the first save, copied after that
            if store.temporary:
                store.move_to(temp(SAMPLES))
                moved = True
            else:
                import shutil

                shutil.copyfile(store.path, temp(SAMPLES))
        if extra is not None:
            extra(temp)
    if moved:
        assert store is not None
        store.settle(temp.folder / SAMPLES)
    return temp


def read_results(folder: str | Path):
    """Read a ``mcal run`` results folder back.

    Parameters
    ----------
    folder : str or Path
        The folder ``mcal run`` wrote.

    Returns
    -------
    summary : CampaignSummary
        summary.json, typed.
    preview : pandas.DataFrame
        The samples' preview (preview.parquet).
    config_yaml : str
        The resolved config (config.yaml).

    Raises
    ------
    InputError
        If the folder or one of its files is missing, summary.json is not valid JSON, has
        another schema version or is not a summary.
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
    from pydantic import ValidationError

    text = (folder / SUMMARY).read_text(encoding="utf-8")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{folder / SUMMARY}: not valid JSON (line {e.lineno}): {e.msg}") from None
    version = data.get("schema_version") if isinstance(data, dict) else None
    if version != SCHEMA_VERSION:
        raise InputError(
            f"{folder / SUMMARY}: schema version {version} (mcal {data.get('mcal_version', '?')}"
            f" if known); this mcal reads version {SCHEMA_VERSION}: run the campaign again"
        )
    try:
        summary = CampaignSummary.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(x) for x in first["loc"])
        msg = first["msg"]
        raise InputError(f"{folder / SUMMARY}: not a summary.json: {where}: {msg}") from None
    preview = pd.read_parquet(folder / PREVIEW)
    return summary, preview, (folder / CONFIG).read_text(encoding="utf-8")
