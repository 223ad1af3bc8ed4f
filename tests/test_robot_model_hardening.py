"""Hostile robot model files: each is refused before Drake parses or simulates it, with one line naming the
file, the link or joint, the value and what is allowed (and no traceback through the CLI)."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import assert_usage_error, run_cli
from csm_pipeline.config import MAX_INPUT_BYTES
from csm_pipeline.errors import ModelFileError
from csm_pipeline.robots import load_robot

MAX_MESSAGE_CHARS = 400


def _refused(path: Path, *fragments: str) -> ModelFileError:
    """``load_robot(path)`` raises a one-line, bounded ModelFileError naming the file and every fragment."""
    with pytest.raises(ModelFileError) as caught:
        load_robot(path)
    message = str(caught.value)
    assert "\n" not in message and len(message) < MAX_MESSAGE_CHARS, message
    for fragment in (str(path), *fragments):
        assert fragment in message, (fragment, message)
    return caught.value


# --- unreadable files -------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".urdf", ".sdf", ".yaml"])
def test_a_file_that_is_not_utf8_is_refused(tmp_path, suffix):
    path = tmp_path / f"latin1{suffix}"
    path.write_bytes('<?xml version="1.0"?><robot name="Gelenkarm für Säulen"/>'.encode("latin-1"))
    _refused(path, "not UTF-8", "0xfc")


def test_an_oversized_model_file_is_refused_unparsed(tmp_path):
    path = tmp_path / "huge.urdf"
    with path.open("wb") as stream:
        stream.truncate(MAX_INPUT_BYTES + 1)  # sparse: no disk, and parsing it would take long
    _refused(path, "larger than 50 MiB")


def test_an_entity_bomb_is_refused(tmp_path):
    entities = "".join(f'<!ENTITY e{k + 1} "{f"&e{k};" * 10}">' for k in range(9))
    path = tmp_path / "bomb.urdf"
    path.write_text(f'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY e0 "lol">{entities}]><robot name="&e9;"/>')
    _refused(path, "not well-formed XML")
