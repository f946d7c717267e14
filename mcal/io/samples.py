"""The per-sample table streamed to disk: ``samples.parquet`` written row group by row group
as the engine's chunks finish (pyarrow ``ParquetWriter``), never whole in memory.

A run writes into a temporary file in its output folder's staging area (``mcal run``: the
claimed folder's ``.mcal/staging-*``, removed on every exit; the API without a folder: the
system's temporary folder); saving the results moves it into place in the same atomic step
as the other files (:func:`mcal.io.results.write_results`).
``CampaignResult.samples`` reads it back on demand (the whole table, when asked for).
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from pathlib import Path
from typing import Any

import pandas as pd


class SampleStore:
    """A parquet file of samples being written, then read back lazily.

    Parameters
    ----------
    near : path, optional
        The folder to hold the temporary file (the claimed output folder's staging area, so
        that saving is a rename); the system's temporary folder if None.
    """

    def __init__(self, near: Path | None = None):
        self._dir = Path(tempfile.mkdtemp(prefix=".samples-", dir=near))
        self.path: Path = self._dir / "samples.parquet"
        self._writer: Any = None
        self._schema: Any = None
        self._frames: list[pd.DataFrame] | None = None  # without pyarrow: kept in memory
        self.rows = 0
        self._finalizer = weakref.finalize(self, shutil.rmtree, self._dir, True)

    def write(self, frame: pd.DataFrame) -> None:
        """Append one chunk's frame as a row group (kept in memory where pyarrow is not
        installed: the engine runs without it, only saving needs it).
        """
        self.rows += len(frame)
        if self._frames is not None:
            self._frames.append(frame)
            return
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            self._frames = [frame]
            return
        table = pa.Table.from_pandas(frame, preserve_index=False)
        if self._writer is None:
            self._schema = table.schema
            self._writer = pq.ParquetWriter(self.path, self._schema)
        self._writer.write_table(table.cast(self._schema))

    def close(self) -> None:
        """Finish the file (its footer)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def read(self) -> pd.DataFrame:
        """The whole table."""
        if self._frames is not None:
            return pd.concat(self._frames, ignore_index=True)
        self.close()
        return pd.read_parquet(self.path)

    @property
    def temporary(self) -> bool:
        """Whether the file is still in its temporary folder (not saved yet)."""
        return self.path.parent == self._dir

    def move_to(self, target: Path) -> None:
        """Move the file to ``target`` (a rename on one file system); the store then reads
        from the new place once the caller has renamed it into its folder.
        """
        if self._frames is not None:
            self.read().to_parquet(target, index=False)
            return
        self.close()
        shutil.move(str(self.path), str(target))

    def settle(self, final: Path) -> None:
        """After a save: the file now lives at ``final``."""
        self.path = Path(final)
        self._frames = None
        self._finalizer()  # the temporary folder is empty now: remove it


__all__ = ["SampleStore"]
