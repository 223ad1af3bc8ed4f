"""Table files: exact round trip, model mismatch, truncated/corrupted files, and the cache rebuilding them."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from csm_pipeline.errors import TableFileError, TableModelMismatchError
from csm_pipeline.io.table_store import cache_path, load_or_build, load_table, save_table
from csm_pipeline.robots import load_robot
from csm_pipeline.table import TableRequest, build_table
from csm_pipeline.table.accounting import random_states


@pytest.fixture(scope="module")
def robot():
    return load_robot("stanford_arm")


@pytest.fixture(scope="module")
def table(robot):
    return build_table(robot, TableRequest(levels=3, prune_threshold=0.05), jobs=1)


@pytest.fixture
def saved(tmp_path, table):
    path = tmp_path / "stanford.npz"
    save_table(table, path, "stanford_arm")
    return path


def test_round_trip_is_exact(robot, table, saved):
    loaded = load_table(saved, robot)
    assert loaded.metadata == table.metadata
    for a, b in zip(table.tables, loaded.tables, strict=True):
        assert a.grid == b.grid and a.name == b.name and (a.slot_start, a.slot_stop) == (b.slot_start, b.slot_stop)
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.reduction.slot_source, b.reduction.slot_source)
        np.testing.assert_array_equal(a.reduction.slot_sign, b.reduction.slot_sign)
    q, v, a = random_states(robot, 50, seed=4)
    for mode in ("nearest", "multilinear"):
        np.testing.assert_array_equal(table.lookup(mode).torque_batch(q, v, a), loaded.lookup(mode).torque_batch(q, v, a))


def test_loading_against_another_model_names_both_hashes(tmp_path, robot, saved):
    folder = tmp_path / "stanford_copy"
    shutil.copytree(robot.description.description_path.parent, folder)
    (folder / "robot.yaml").write_text((folder / "robot.yaml").read_text() + "\n# edited\n")
    other = load_robot(folder / "robot.yaml")
    with pytest.raises(TableModelMismatchError) as caught:
        load_table(saved, other)
    assert caught.value.file_sha256 == robot.spec.content_sha256
    assert caught.value.model_sha256 == other.spec.content_sha256
    assert robot.spec.content_sha256[:16] in str(caught.value) and other.spec.content_sha256[:16] in str(caught.value)


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty", "garbage"])
def test_damaged_files_raise_table_file_error(saved, robot, damage):
    data = bytearray(saved.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        middle = len(data) // 2
        data[middle:middle + 8] = bytes(b ^ 0xFF for b in data[middle:middle + 8])
    elif damage == "empty":
        data = bytearray()
    else:
        data = bytearray(b"this is not a table" * 10)
    saved.write_bytes(bytes(data))
    with pytest.raises(TableFileError) as caught:
        load_table(saved, robot)
    assert str(saved) in str(caught.value)


def test_missing_file_raises_table_file_error(tmp_path, robot):
    with pytest.raises(TableFileError):
        load_table(tmp_path / "nope.npz", robot)


def test_cache_reuses_then_rebuilds_a_corrupted_file(tmp_path, robot):
    request = TableRequest(levels=3)
    first = load_or_build(robot, request, cache_dir=tmp_path, jobs=1)
    path = cache_path(robot, request, tmp_path)
    assert path.is_file()
    stamp = path.stat().st_mtime_ns
    again = load_or_build(robot, request, cache_dir=tmp_path, jobs=1)
    assert path.stat().st_mtime_ns == stamp  # reused, not rewritten
    np.testing.assert_array_equal(first.tables[0].values, again.tables[0].values)
    path.write_bytes(path.read_bytes()[:100])
    reasons = []
    rebuilt = load_or_build(robot, request, cache_dir=tmp_path, jobs=1, on_rebuild=reasons.append)
    assert len(reasons) == 1 and isinstance(reasons[0], TableFileError)
    np.testing.assert_array_equal(first.tables[0].values, rebuilt.tables[0].values)
    load_table(path, robot)  # the cache file is whole again


def test_no_cache_writes_nothing(tmp_path, robot):
    load_or_build(robot, TableRequest(levels=3), use_cache=False, cache_dir=tmp_path, jobs=1)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "edit", [lambda h: h.pop("robot_source"), lambda h: h.update(tables=5), lambda h: h.update(tables=[1]), None]
)
def test_damaged_metadata_raises_table_file_error(tmp_path, table, robot, edit):
    import json

    path = tmp_path / "t.npz"
    save_table(table, path, "stanford_arm")
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    header = json.loads(str(arrays["metadata"]))
    if edit is None:
        header = [header]  # a JSON list, not a mapping
    else:
        edit(header)
    arrays["metadata"] = np.array(json.dumps(header))
    np.savez(path, **arrays)
    with pytest.raises(TableFileError):
        load_table(path, robot)


def test_a_user_robot_reusing_a_shipped_name_reloads_from_its_own_file(tmp_path, robot):
    from csm_pipeline.io.table_store import read_table_header, robot_source

    folder = tmp_path / "my_stanford"
    shutil.copytree(robot.description.description_path.parent, folder)
    text = (folder / "robot.yaml").read_text().replace("title: Stanford (Scheinman) arm", "title: my copy")
    (folder / "robot.yaml").write_text(text)
    mine = load_robot(folder / "robot.yaml")
    assert mine.spec.name == "stanford_arm" and robot_source(mine) == str((folder / "robot.yaml").resolve())
    assert robot_source(robot) == "stanford_arm"
    path = tmp_path / "mine.npz"
    save_table(build_table(mine, TableRequest(levels=3), jobs=1), path, robot_source(mine))
    assert load_robot(read_table_header(path)["robot_source"]).spec.content_sha256 == mine.spec.content_sha256


def test_a_failed_write_is_an_output_path_error_and_leaves_no_temporary_file(tmp_path, table):
    from csm_pipeline.errors import OutputPathError

    target = tmp_path / "in_the_way.npz"
    target.mkdir()  # a directory where the file should go: os.replace fails
    with pytest.raises(OutputPathError) as caught:
        save_table(table, target, "stanford_arm")
    message = str(caught.value)
    assert "\n" not in message and str(target) in message and "cannot write" in message
    assert target.is_dir() and list(tmp_path.iterdir()) == [target]
