"""Shared fixtures: the CLI runner (a subprocess of the installed console script) and seeded RNGs."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

CLI = Path(sys.executable).with_name("csm-pipeline")


@dataclass(frozen=True)
class CliResult:
    returncode: int
    stdout: str
    stderr: str


def run_cli(*args: str, cwd: Path | None = None, timeout_s: float = 600.0) -> CliResult:
    """Run the installed ``csm-pipeline`` console script and capture its output."""
    env = dict(os.environ, CI="true")
    done = subprocess.run(
        [str(CLI), *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout_s, check=False
    )
    return CliResult(done.returncode, done.stdout, done.stderr)


def interrupt_held(script: Path, arguments: list[str], signals: int) -> tuple[int, list[str]]:
    """Run a held command (``python script FD arguments...``: it writes one byte to the pipe FD each time it
    reaches its held moment), press Ctrl-C on it (SIGINT to its process group: the command and its workers)
    once ``signals`` bytes have come, and return its exit code and the lines of its stderr."""
    ready_end, signal_end = os.pipe()
    # A process that ignores SIGINT passes that on through exec, and Python keeps it: a suite started with SIGINT
    # ignored (a background job of a non-interactive shell, as CI may start it) would start a command that never
    # sees the Ctrl-C. The command starts with Python's own handler, as from a terminal.
    ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        process = subprocess.Popen([sys.executable, str(script), str(signal_end), *arguments], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, env=dict(os.environ, CI="true"), start_new_session=True,
                                   pass_fds=(signal_end,))
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        os.close(signal_end)
    try:
        got = b""
        while len(got) < signals:
            ready, _, _ = select.select([ready_end], [], [], 300)  # a bound on a hang, not a moment
            assert ready, process.poll()
            got += os.read(ready_end, signals - len(got))
            assert got, process.poll()  # the command ended before its held moment
        os.killpg(process.pid, signal.SIGINT)
        _, stderr = process.communicate(timeout=120)
    finally:
        os.close(ready_end)
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    return process.returncode, stderr.decode().strip().splitlines()


def assert_usage_error(result: CliResult, *fragments: str) -> None:
    """Exit 2, one line on stderr containing every fragment, no traceback."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory) -> Path:
    """Tables built by tests (in-process or by the CLI) go to a cache of this test session only."""
    cache_home = tmp_path_factory.mktemp("xdg-cache")
    os.environ["XDG_CACHE_HOME"] = str(cache_home)
    return cache_home


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
