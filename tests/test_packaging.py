"""The installed package holds every subpackage of the source tree (a plain ``pip install .`` lists them)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


def test_every_source_package_is_listed_for_installation():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(path.parent.relative_to(ROOT).parts) for path in (ROOT / "csm_pipeline").rglob("__init__.py")}
    assert on_disk - listed == set(), "packages missing from pyproject.toml"


@pytest.mark.parametrize("args", [("--help",), ("run", "--help"), ("--version",), ("frobnicate",)])
def test_python_m_runs_the_console_script(args, tmp_path):
    """``python -m csm_pipeline`` prints what ``csm-pipeline`` prints, and exits with its code."""
    script = run_cli(*args, cwd=tmp_path)
    # away from the source tree (-m puts the working directory first on the path): the installed package, whose
    # compiled kernels a plain install builds only there
    module = subprocess.run(
        [sys.executable, "-m", "csm_pipeline", *args],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=tmp_path,
    )
    assert (module.returncode, module.stdout, module.stderr) == (script.returncode, script.stdout, script.stderr)
