"""Table files: exact round trip, model mismatch, truncated/corrupted files or bad contents, the cache rebuilding
them, and a failed write."""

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
        np.testing.assert_array_equal(
            table.lookup(mode).torque_batch(q, v, a), loaded.lookup(mode).torque_batch(q, v, a)
        )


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
        data[middle : middle + 8] = bytes(b ^ 0xFF for b in data[middle : middle + 8])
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


def _rewrite(path, damage) -> None:
    """Re-save the table file at ``path`` with ``damage(header, arrays)`` applied to its parsed metadata and
    its arrays (every other member as it was)."""
    import json

    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    header = json.loads(str(arrays["metadata"]))
    damage(header, arrays)
    arrays["metadata"] = np.array(json.dumps(header))
    np.savez(path, **arrays)


def _set(name, index, value):
    """A damage writing ``value`` at ``index`` of array ``name``."""

    def damage(header, arrays):
        arrays[name] = arrays[name].copy()
        arrays[name][index] = value

    return damage


def _replace(name, change):
    """A damage replacing array ``name`` by ``change(array)``."""

    def damage(header, arrays):
        arrays[name] = change(arrays[name])

    return damage


def _edit_part(key, change):
    """A damage replacing the first arm table's metadata entry ``key`` by ``change(entry)``."""

    def damage(header, arrays):
        header["tables"][0][key] = change(header["tables"][0][key])

    return damage


BAD_CONTENTS = {
    "nan lower bound": (_edit_part("lower", lambda v: [float("nan"), *v[1:]]), "tables[0].lower[0] = nan"),
    "inf upper bound": (_edit_part("upper", lambda v: [v[0], float("inf"), *v[2:]]), "tables[0].upper[1] = inf"),
    "lower not below upper": (lambda h, a: h["tables"][0].update(upper=h["tables"][0]["lower"]), "below its upper"),
    "no tables": (lambda h, a: h.update(tables=[]), "holds no tables"),
    "levels not integers": (_edit_part("levels", lambda v: ["3", *v[1:]]), "tables[0].levels[0] = '3'"),
    "levels disagreeing with the values": (_edit_part("levels", lambda v: [4, *v[1:]]), "t0_values has shape"),
    "joint index out of range": (_edit_part("joints", lambda v: [*v[:-1], 17]), "joints[3] = 17"),
    "slot range short": (_edit_part("slot_stop", lambda v: v - 1), "slot_stop"),
    "prune threshold a string": (lambda h, a: h.update(prune_threshold="high"), "prune_threshold = 'high'"),
    "joint names not a list": (lambda h, a: h.update(joint_names="joint1"), "joint_names"),
    "payload axis nan": (lambda h, a: h["payload"]["frame"].update(axis=[float("nan"), 0.0, 1.0]), "frame.axis"),
    "missing coefficient array": (lambda h, a: a.pop("t0_values"), "missing array t0_values"),
    "missing limits": (lambda h, a: a.pop("velocity_limits"), "missing array velocity_limits"),
    "slot map index outside the columns": (_set("t0_slot_source", -1, 10**6), "t0_slot_source: index 1000000"),
    "slot map index below -1": (_set("t0_slot_source", 0, -3), "t0_slot_source: index -3"),
    "stored slot outside the slots": (_set("t0_stored_slots", -1, 10**6), "t0_stored_slots"),
    "slot map of floats": (_replace("t0_slot_source", lambda x: x.astype(float)), "t0_slot_source has dtype float64"),
    "slot map too short": (_replace("p0_slot_source", lambda x: x[:-1]), "p0_slot_source has shape"),
    "sign not 1 or -1": (_set("t0_slot_sign", 0, 0.5), "t0_slot_sign: value 0.5"),
    "values of another dtype": (_replace("t0_values", lambda x: x.astype(np.float32)), "t0_values has shape"),
    "values of another shape": (_replace("t0_values", lambda x: x[:-1]), "t0_values has shape"),
    "nan coefficient": (_set("t0_values", (3, 2), np.nan), "t0_values: value nan at [3, 2]"),
    "inf payload coefficient": (_set("p0_values", (0, 1), np.inf), "p0_values: value inf at [0, 1]"),
    "negative velocity limit": (_set("velocity_limits", 2, -1.0), "velocity_limits: value -1.0 at [2]"),
    "limits of another length": (_replace("acceleration_limits", lambda x: x[:3]), "acceleration_limits has shape"),
}


@pytest.mark.parametrize("kind", BAD_CONTENTS)
def test_a_file_with_bad_contents_raises_a_one_line_table_file_error(saved, robot, kind):
    damage, fragment = BAD_CONTENTS[kind]
    _rewrite(saved, damage)
    with pytest.raises(TableFileError) as caught:
        load_table(saved, robot)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{saved}: ") and fragment in message, message


@pytest.fixture(scope="module")
def fresh(tmp_path_factory, robot):
    """A fresh build of the cache's levels-3 table, saved as the cache saves it."""
    path = tmp_path_factory.mktemp("fresh") / "fresh.npz"
    save_table(build_table(robot, TableRequest(levels=3), jobs=1), path, "stanford_arm")
    return path


@pytest.mark.parametrize("kind", BAD_CONTENTS)
def test_the_cache_rebuilds_a_file_with_bad_contents(tmp_path, robot, fresh, kind):
    request = TableRequest(levels=3)
    cache = tmp_path / "cache"
    path = cache_path(robot, request, cache)
    path.parent.mkdir()
    shutil.copyfile(fresh, path)
    _rewrite(path, BAD_CONTENTS[kind][0])
    reasons = []
    rebuilt = load_or_build(robot, request, cache_dir=cache, jobs=1, on_rebuild=reasons.append)
    assert len(reasons) == 1 and isinstance(reasons[0], TableFileError) and str(path) in str(reasons[0])
    with np.load(fresh) as expected, np.load(path) as replaced:
        assert expected.files == replaced.files
        for name in expected.files:
            np.testing.assert_array_equal(expected[name], replaced[name], err_msg=name)
    np.testing.assert_array_equal(rebuilt.tables[0].values, load_table(fresh, robot).tables[0].values)
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # replaced whole, no temporary left


def test_a_full_disk_while_writing_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path):
    import errno

    from csm_pipeline.errors import OutputPathError
    from csm_pipeline.io.atomic import write_atomically

    target = tmp_path / "table.npz"
    target.write_bytes(b"old table")

    def fill_the_disk(stream) -> None:
        stream.write(b"half a tab")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OutputPathError) as caught:
        write_atomically(target, fill_the_disk)
    assert str(caught.value) == f"{target}: cannot write: No space left on device"
    assert target.read_bytes() == b"old table" and list(tmp_path.iterdir()) == [target]


@pytest.mark.parametrize("replace", [False, True], ids=["a new file", "replacing"])
def test_a_file_that_appears_while_a_new_one_is_written_is_kept_unless_replacing(tmp_path, replace):
    from csm_pipeline.errors import OutputPathError
    from csm_pipeline.io.atomic import write_atomically

    target = tmp_path / "table.npz"

    def another_writer_gets_there_first(stream) -> None:
        stream.write(b"ours")
        target.write_bytes(b"theirs")  # the moment is the callback's, not a clock's

    if replace:
        write_atomically(target, another_writer_gets_there_first)
        assert target.read_bytes() == b"ours"
    else:
        with pytest.raises(OutputPathError, match="already exists"):
            write_atomically(target, another_writer_gets_there_first, replace=False)
        assert target.read_bytes() == b"theirs"
    assert list(tmp_path.iterdir()) == [target]  # no temporary file left either way


def test_a_new_file_is_written_where_the_file_system_has_no_hard_links(tmp_path, monkeypatch):
    import errno

    from csm_pipeline.io import atomic

    def no_hard_links(*args, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(atomic.os, "link", no_hard_links)
    target = tmp_path / "table.npz"
    atomic.write_atomically(target, lambda stream: stream.write(b"ours"), replace=False)
    assert target.read_bytes() == b"ours" and list(tmp_path.iterdir()) == [target]
    with pytest.raises(atomic.OutputPathError, match="already exists"):
        atomic.write_atomically(target, lambda stream: stream.write(b"again"), replace=False)
    assert target.read_bytes() == b"ours" and list(tmp_path.iterdir()) == [target]


def test_a_writer_racing_in_before_the_rename_is_refused_where_the_file_system_has_no_hard_links(tmp_path, monkeypatch):
    import errno

    from csm_pipeline.io import atomic

    def no_hard_links(*args, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    target = tmp_path / "table.npz"
    rename = atomic.os.replace
    raced: list[str] = []

    def another_writer_just_before_the_rename(source, destination):
        if not raced:  # the moment is the rename's, not a clock's
            raced.append("theirs")
            with pytest.raises(atomic.OutputPathError, match="already exists"):
                atomic.write_atomically(target, lambda stream: stream.write(b"theirs"), replace=False)
        rename(source, destination)

    monkeypatch.setattr(atomic.os, "link", no_hard_links)
    monkeypatch.setattr(atomic.os, "replace", another_writer_just_before_the_rename)
    atomic.write_atomically(target, lambda stream: stream.write(b"ours"), replace=False)
    assert raced and target.read_bytes() == b"ours" and list(tmp_path.iterdir()) == [target]


@pytest.mark.parametrize("hard_links", [True, False], ids=["hard links", "no hard links"])
def test_of_writers_racing_for_one_new_file_exactly_one_writes_it(tmp_path, monkeypatch, hard_links):
    import errno
    import threading

    from csm_pipeline.io import atomic

    if not hard_links:

        def no_hard_links(*args, **kwargs):
            raise OSError(errno.EPERM, "Operation not permitted")

        monkeypatch.setattr(atomic.os, "link", no_hard_links)
    target = tmp_path / "table.npz"
    writers = 8
    barrier = threading.Barrier(writers)  # every writer's file is complete before any moves it into place
    outcomes: dict[int, str] = {}

    def write(index: int) -> None:
        def content(stream) -> None:
            stream.write(f"writer {index}".encode())
            barrier.wait()

        try:
            atomic.write_atomically(target, content, replace=False)
            outcomes[index] = "wrote"
        except atomic.OutputPathError as exc:
            outcomes[index] = str(exc)

    threads = [threading.Thread(target=write, args=(index,)) for index in range(writers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    winners = [index for index, outcome in outcomes.items() if outcome == "wrote"]
    assert len(winners) == 1, outcomes
    assert target.read_bytes() == f"writer {winners[0]}".encode()
    assert all("already exists" in outcome for index, outcome in outcomes.items() if index != winners[0])
    assert list(tmp_path.iterdir()) == [target]
