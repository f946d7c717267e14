"""Writing the results of ``mcal infer``: verdict.json, posterior_<unit>.parquet and
acceptance_<unit>.pdf, all in one atomic step.
"""

from __future__ import annotations

import json
from pathlib import Path

from .atomic import atomic_outputs
from .folder import OutputFolder
from .text import file_stem


def write_inference(
    result, folder: OutputFolder | str | Path, pdfs: dict[str, bytes] | None = None
):
    """Write an attribution's folder atomically, with
    its manifest (the serials were checked as they were read: one file name each,
    :mod:`mcal.io.text`).

    Parameters
    ----------
    result : InferenceResult
        The attribution (:func:`mcal.infer`).
    folder : OutputFolder, str or Path
        The output folder (claimed, or a path claimed here).
    pdfs : dict of str to bytes, optional
        Serial to its acceptance PDF.

    Returns
    -------
    Outputs
        :class:`~mcal.io.atomic.Outputs`.
    """
    run = {"command": "infer", "name": result.file.name, "config_sha256": result.file.config_sha256}
    with atomic_outputs(folder, run) as temp:
        temp("verdict.json").write_text(
            json.dumps(result.summary, indent=2, ensure_ascii=False, allow_nan=False) + "\n",
            encoding="utf-8",
        )
        for v in result.units:
            stem = file_stem(v.verdict.serial)
            v.posterior.to_parquet(temp(f"posterior_{stem}.parquet"), index=False)
            if pdfs is not None:
                temp(f"acceptance_{stem}.pdf").write_bytes(pdfs[v.verdict.serial])
    return temp
