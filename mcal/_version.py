"""mcal's version, from the installed distribution's metadata (one place: pyproject.toml).

A module of its own, importing nothing of mcal, so that every layer (the manifest writer, the
reports, the command line's ``--version``) can read it without loading the package root.
"""

import functools
import hashlib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

try:
    __version__ = version("mcal")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"


@functools.cache
def code_sha256() -> str:
    """SHA-256 of the code mcal runs: every file of the installed package (sources, templates,
    data, schemas; caches aside), by relative path in sorted order — the identity a lab's
    software validation record needs (ISO/IEC 17025:2017 §7.11.2).
    """
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if "__pycache__" in rel or rel.endswith((".pyc", ".nbi", ".nbc")):
            continue
        digest.update(rel.encode("utf-8") + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


__all__ = ["__version__", "code_sha256"]
