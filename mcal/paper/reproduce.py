"""The reproduction of the seed paper's Table 1 as a run: the bundled campaign through the
workflow, compared by :func:`.xu2019.compare_table1` (the paper's data and fits sit below the
workflow; this sits above it).
"""

from __future__ import annotations

from ..config import load_config
from ..workflow import run
from .xu2019 import CONFIG_NAME, Reproduction, compare_table1, data_path


def reproduce_table1() -> Reproduction:
    """Run the bundled campaign (configs/xu2019-table1.yaml) and compare with Table 1."""
    return compare_table1(run(load_config(data_path(CONFIG_NAME))))


__all__ = ["reproduce_table1"]
