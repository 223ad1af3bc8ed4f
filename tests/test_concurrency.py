"""Jobs that race for one directory: many claimants of one new ``--out``, started together behind a barrier
(a pipe the test closes, not a sleep), the first to lock it held until every other one has been refused."""

from __future__ import annotations

import os
import select
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_cli

from csm_pipeline.io.run_store import LOCK_FILE

CLAIMING = Path(__file__).parent / "data" / "claiming.py"
CLAIMANTS = 4
HANG_BOUND_S = 300  # a bound on a hang, not a moment


def _read_one(fd: int) -> bytes:
    ready, _, _ = select.select([fd], [], [], HANG_BOUND_S)
    assert ready, "a claimant hung"
    return os.read(fd, 1)


def _files(directory: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(directory)): path.read_bytes() for path in sorted(directory.rglob("*")) if path.is_file()
    }


@pytest.mark.parametrize(
    "command",
    [
        (
            "sweep",
            "assembly_task",
            "--speeds",
            "1",
            "--controller",
            "pd",
            "--levels",
            "4",
            "--jobs",
            "1",
            "--no-record",
        ),
        ("run", "assembly_task", "--controller", "pd", "--levels", "4", "--jobs", "1", "--no-record"),
    ],
    ids=["sweep", "run"],
)
def test_of_claimants_started_together_one_wins_and_every_other_gets_the_lock_line(tmp_path, command):
    lone = tmp_path / "lone"
    alone = run_cli(*command, "--out", str(lone))
    assert alone.returncode == 0, alone.stderr
    out = tmp_path / "nested" / "contested"  # neither it nor its parent exists: every claimant creates them
    ready_read, ready_write = os.pipe()
    gate_read, gate_write = os.pipe()
    release_read, release_write = os.pipe()
    ours = {gate_write, release_write}  # the ends the test closes to release the claimants
    claimants: list[tuple[subprocess.Popen, int]] = []
    try:
        for _ in range(CLAIMANTS):
            held_read, held_write = os.pipe()
            fds = (ready_write, gate_read, held_write, release_read)
            process = subprocess.Popen(
                [sys.executable, str(CLAIMING), *map(str, fds), *command, "--out", str(out)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                pass_fds=fds,
                env=dict(os.environ, CI="true"),
            )
            os.close(held_write)
            claimants.append((process, held_read))
        for fd in (ready_write, gate_read, release_read):
            os.close(fd)
        for _ in range(CLAIMANTS):
            assert _read_one(ready_read) == b"r"  # every claimant is at the barrier
        os.close(gate_write)  # the barrier opens for all at once
        ours.discard(gate_write)

        holders = [(process, fd) for process, fd in claimants if _read_one(fd) == b"h"]  # b"": it ended unheld
        assert len(holders) == 1, f"{len(holders)} claimants hold {out} at once"
        for process, fd in claimants:
            if (process, fd) in holders:
                continue
            _, stderr = process.communicate(timeout=HANG_BOUND_S)
            lines = stderr.strip().splitlines()
            assert process.returncode == 2 and len(lines) == 1, stderr
            assert str(out) in lines[0] and "in use by another csm-pipeline job" in lines[0], lines[0]
        os.close(release_write)
        ours.discard(release_write)
        winner, _ = holders[0]
        _, stderr = winner.communicate(timeout=HANG_BOUND_S)
        assert winner.returncode == 0, stderr
    finally:
        for fd in ours:
            os.close(fd)
        for process, fd in claimants:
            if process.poll() is None:
                process.kill()
                process.wait()
            os.close(fd)
        os.close(ready_read)
    assert not (out / LOCK_FILE).exists()
    assert _files(out) == _files(lone)  # complete, and byte for byte a lone run's


def test_a_directory_its_maker_removes_before_the_lock_is_claimed_afresh(tmp_path, monkeypatch):
    from csm_pipeline.io import run_store

    out = tmp_path / "out"
    out.mkdir()  # found, not made: by a job that is about to be refused
    lock = run_store._lock
    calls: list[Path] = []

    def maker_removes_it_first(directory, job):
        if not calls:  # the moment is this call's: between finding the directory and locking it
            directory.rmdir()
        calls.append(directory)
        return lock(directory, job)

    monkeypatch.setattr(run_store, "_lock", maker_removes_it_first)
    with pytest.raises(RuntimeError, match="refused late"), run_store.job_directory(out, "run"):
        assert (out / LOCK_FILE).read_text() == f"run, pid {os.getpid()}\n"
        raise RuntimeError("refused late")
    assert len(calls) == 2
    assert not out.exists()  # made by this job the second time: removed on its failure


def test_a_failed_job_removes_a_directory_it_made_and_keeps_one_it_found(tmp_path):
    from csm_pipeline.io.run_store import job_directory

    found = tmp_path / "found"
    found.mkdir()
    for directory in (tmp_path / "made", found):
        with pytest.raises(RuntimeError), job_directory(directory, "run"):
            raise RuntimeError("refused")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["found"] and not any(found.iterdir())


def test_a_lock_file_that_is_a_dangling_symlink_is_an_error_not_a_new_claim(tmp_path):
    from csm_pipeline.errors import OutputPathError
    from csm_pipeline.io.run_store import job_directory

    (tmp_path / LOCK_FILE).symlink_to(tmp_path / "missing" / "lock")
    with pytest.raises(OutputPathError, match="cannot create the lock file"), job_directory(tmp_path, "run"):
        pytest.fail("claimed")
