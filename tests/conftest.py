"""Shared fixtures: the CLI runner (a subprocess of the installed console script) and seeded RNGs."""

from __future__ import annotations

import io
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
        process = subprocess.Popen(
            [sys.executable, str(script), str(signal_end), *arguments],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=dict(os.environ, CI="true"),
            start_new_session=True,
            pass_fds=(signal_end,),
        )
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
    # pytest-xdist's workers share one cache (under their common base): a table is built once per session, and
    # the cache's writes are atomic (docs/architecture.md), so workers that build the same table at once agree
    root = tmp_path_factory.getbasetemp()
    shared = root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root
    cache_home = shared / "xdg-cache"
    cache_home.mkdir(exist_ok=True)
    os.environ["XDG_CACHE_HOME"] = str(cache_home)
    return cache_home


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


class Terminal(io.StringIO):
    """A text stream that says it is a terminal (the progress bars draw only on one)."""

    def isatty(self) -> bool:
        return True


def flexible_link_robot(
    folder: Path,
    *,
    mass: float,
    radius: float,
    izz: float,
    axis: str = "z",
    motor_inertia: float,
    stiffness: float,
    damping: float,
    viscous: float = 0.0,
    coulomb: float = 0.0,
    counts: float,
    gear: float = 1.0,
    current_hz: float,
    effort: float,
    velocity: float,
    extra_yaml: str = "",
    rotor_inertia: float | None = None,
):
    """One revolute link on one flexible drive (robot.yaml + URDF in ``folder``): its centre of mass ``radius``
    out along x, axis "z" (vertical: no gravity torque) or "y" (horizontal); ``extra_yaml``: more robot.yaml
    lines; ``rotor_inertia``: the URDF's Drake rotor inertia, if any."""
    from csm_pipeline.robots import load_robot

    rotor = "" if rotor_inertia is None else f"<drake:rotor_inertia>{rotor_inertia}</drake:rotor_inertia>"
    (folder / "link.urdf").write_text(f"""<?xml version="1.0"?>
<robot name="one_link" xmlns:drake="http://drake.mit.edu">
  <link name="base"/>
  <link name="link">
    <inertial><origin xyz="{radius} 0 0"/><mass value="{mass}"/>
      <inertia ixx="{izz}" iyy="{izz}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="link"/><axis xyz="{"0 0 1" if axis == "z" else "0 1 0"}"/>
    <limit lower="-3" upper="3" velocity="{velocity}" effort="{effort}"/>
  </joint>
  <transmission name="t"><type>transmission_interface/SimpleTransmission</type>
    <joint name="j"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="m"/>{rotor}</transmission>
</robot>
""")
    (folder / "robot.yaml").write_text(f"""name: one_link
title: one flexible link
model: link.urdf
source: test
tool_frame: link
{extra_yaml}drive:
  motor_inertia: [{motor_inertia}]
  stiffness: [{stiffness}]
  damping: [{damping}]
  viscous_friction: [{viscous}]
  coulomb_friction: [{coulomb}]
  gear_ratio: [{gear}]
  encoder_counts_per_rev: [{counts}]
  current_loop_bandwidth_hz: [{current_hz}]
""")
    return load_robot(folder / "robot.yaml")


class MinimumJerk:
    """A rest-to-rest move from q0 to q1 in ``duration_s`` (local time), one joint."""

    def __init__(self, q0: float, q1: float, duration_s: float):
        self.q0, self.q1, self.d = q0, q1, duration_s

    def _x(self, t):
        return np.clip(np.atleast_1d(t), 0.0, self.d) / self.d

    def q(self, t):
        x = self._x(t)
        return (self.q0 + (self.q1 - self.q0) * (10 * x**3 - 15 * x**4 + 6 * x**5))[:, None]

    def qd(self, t):
        x = self._x(t)
        return ((self.q1 - self.q0) * (30 * x**2 - 60 * x**3 + 30 * x**4) / self.d)[:, None]

    def qdd(self, t):
        x = self._x(t)
        return ((self.q1 - self.q0) * (60 * x - 180 * x**2 + 120 * x**3) / self.d**2)[:, None]


def one_link_tool_point(robot, radius: float, q: float) -> np.ndarray:
    """p_WT (m) of a one-link robot's tool point ``radius`` out along its link at joint position q, by Drake's own
    kinematics."""
    context = robot.plant.CreateDefaultContext()
    robot.plant.SetPositions(context, [q])
    return robot.plant.CalcPointsPositions(
        context, robot.tool_frame, np.array([[radius], [0.0], [0.0]]), robot.plant.world_frame()
    )[:, 0]


def one_link_plan(robot, radius: float, moves):
    """A plan for a one-link robot whose tool point is ``radius`` out along its link: rest-to-rest moves (target
    rad, duration s, settle tolerance mm) one after another from 0, as gross segments."""
    from pydrake.math import RigidTransform

    from csm_pipeline.planning.plan import GrossSegment, Plan, ReachedTarget

    segments, t, q = [], 0.0, 0.0
    for k, (q1, duration, tolerance) in enumerate(moves):
        target = ReachedTarget(np.array([q1]), RigidTransform(one_link_tool_point(robot, radius, q1)))
        segments.append(
            GrossSegment(
                k, f"move{k}", t, duration, target, tolerance, None, False, None, MinimumJerk(q, q1, duration), duration
            )
        )
        t, q = t + duration, q1
    return Plan("out_and_back", "test", "one_link", ("j",), 1.0, 1.0, None, np.zeros(1), tuple(segments), ())


# The one flexible link of the learning, cycle and in-position tests: a 3 kg link, its centre of mass 0.3 m out, on
# a drive of 2000 N·m/rad with Coulomb and viscous friction, 4096 counts a motor revolution through a 100:1 gear.
ONE_LINK = dict(
    mass=3.0,
    radius=0.3,
    izz=0.02,
    motor_inertia=0.05,
    stiffness=2000.0,
    damping=1.0,
    viscous=0.5,
    coulomb=0.3,
    counts=4096.0,
    gear=100.0,
    current_hz=1000.0,
    effort=200.0,
    velocity=3.0,
    extra_yaml="acceleration_limits: [10.0]\njerk_limits: [200.0]\narmature: [0.05]\nhome_q: [0.0]\n",
    rotor_inertia=0.05,
)


def one_link_task(title: str):
    """The task object of :func:`one_link_plan`'s plans: the tool point at the link's centre of mass, no steps."""
    from csm_pipeline.tasks.spec import JointTarget, Task, TaskLimits, ToolPoint

    return Task(
        "out_and_back",
        title,
        "test",
        "one_link",
        ToolPoint("link", (ONE_LINK["radius"], 0.0, 0.0)),
        None,
        TaskLimits(),
        JointTarget((0.0,)),
        (),
    )
