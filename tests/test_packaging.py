"""The installed package holds every subpackage of the source tree (a plain ``pip install .`` lists them)."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_source_package_is_listed_for_installation():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(path.parent.relative_to(ROOT).parts) for path in (ROOT / "csm_pipeline").rglob("__init__.py")}
    assert on_disk - listed == set(), "packages missing from pyproject.toml"
