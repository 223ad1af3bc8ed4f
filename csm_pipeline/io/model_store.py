"""The identified-model cache: the folder ``identify`` writes (``identify.json`` and ``robot/``), kept so that a
later command that meets the same world with the same identification settings reads it instead of identifying
the arm again (2–3 min per seed for the Stanford arm).

The cache lives beside the tables and plans (``$XDG_CACHE_HOME/csm-pipeline/models`` on Linux), one folder per
model, named by a digest of what the identification depends on (the caller's :func:`model_key`: the robot's
content, the world's configuration, the identification settings). A folder is identified into a private
staging folder beside it and renamed into place whole, so a reader sees either no model or a complete one; of two
processes that identify the same model at once, the first rename wins and the other's copy is dropped.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import platformdirs

from csm_pipeline.errors import OutputPathError


def default_cache_dir() -> Path:
    return Path(platformdirs.user_cache_dir("csm-pipeline")) / "models"


def model_key(**parts) -> str:
    """A digest of ``parts`` (JSON values): the name of a model's folder in the cache."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]


def load_or_identify(path: Path, marker: str, identify: Callable[[Path], None]) -> bool:
    """Make sure ``path`` holds a complete model (its file ``marker`` exists), by calling ``identify(folder)``
    to write one into a new ``folder`` and renaming it to ``path`` if it does not; True if this call identified
    it (False: it was cached, or another process put it there first)."""
    if (path / marker).exists():
        return False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    except OSError as exc:
        raise OutputPathError(path.parent, f"cannot write the model cache there: {exc.strerror}") from None
    try:
        identify(staging / "model")
        try:
            os.rename(staging / "model", path)  # a folder in place (another process's) refuses it
        except OSError as exc:
            if not (path / marker).exists():
                raise OutputPathError(path, f"cannot move the identified model there: {exc.strerror}") from None
            return False
        return True
    finally:
        shutil.rmtree(staging, ignore_errors=True)
