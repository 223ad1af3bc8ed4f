"""The executive's in-position decision on one horizontal link on a flexible drive: it reads what the controller
read (the encoder less the deflection the controller commands, and whether it saturated), holds it for the dwell at
the speed, and leaves the true tool point to judge the result; the report marks where the truth disagrees."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ONE_LINK, flexible_link_robot, one_link_plan, one_link_task, one_link_tool_point

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import ComputedTorque
from csm_pipeline.execution.drive_feedforward import TRANSMISSION, DriveFeedforward
from csm_pipeline.execution.metrics import StepMetrics
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.execution.simulate import SimulationConfig, simulate
from csm_pipeline.reports.documents import step_table
from csm_pipeline.world import WorldConfig

PERIOD_S = 1e-3
MASS, RADIUS, IZZ, STIFFNESS, MOTOR_INERTIA = (
    ONE_LINK[k] for k in ("mass", "radius", "izz", "stiffness", "motor_inertia")
)
GRAVITY = 9.81


@pytest.fixture(scope="module")
def link(tmp_path_factory):
    """The link swings in the vertical plane (axis y), so gravity deflects its drive; its tool point is at the
    centre of mass."""
    robot = flexible_link_robot(tmp_path_factory.mktemp("horizontal_link"), **(ONE_LINK | {"axis": "y"}))
    gains = ServoGains.from_rule(
        40.0, 1.0, np.array([MASS * RADIUS**2 + IZZ + MOTOR_INERTIA]), robot.spec.effort_limits
    )
    task = one_link_task("moves")
    return robot, gains, task


def config(**fields) -> SimulationConfig:
    inertia = np.array([MASS * RADIUS**2 + IZZ])
    world = WorldConfig("realistic", model_error=0.0, friction_error=0.0, seed=0)
    return SimulationConfig(world=world, link_inertia_range=(0.8 * inertia, 1.2 * inertia), **fields)


@pytest.mark.parametrize("terms", [(), (TRANSMISSION,)])
def test_in_position_is_the_controllers_belief_and_the_truth_judges_it(link, terms):
    """Computed torque holds its motor where it believes the link is. Without the transmission term it commands no
    deflection, so its reading is in position while the link hangs m·g·r·cos(q)/K below it (4.2 mrad, 1.3 mm at the
    tool point, past the 0.5 mm tolerance); with it, the reading and the link agree. Either way the move is settled
    and the step's final error is the truth's."""
    robot, gains, task = link
    q1 = 0.3
    feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, terms)
    log = simulate(
        one_link_plan(robot, RADIUS, [(q1, 0.6, 0.5)]),
        robot,
        task,
        ComputedTorque(robot.plant, "link"),
        gains,
        config(settle_dwell_s=0.3),
        feedforward,
    )
    step = log.steps[0]
    assert step.settled
    # held for the dwell: the link's static deflection under gravity, against what the controller read
    deflection = MASS * GRAVITY * RADIUS * np.cos(q1) / STIFFNESS
    gap = (log.q_measured - log.transmission_offset - log.q)[-1, 0]
    if terms:
        assert abs(gap) < 0.05 * deflection
        assert step.final_error_mm < step.tolerance_mm
    else:
        assert abs(gap) == pytest.approx(deflection, rel=0.05)
        assert step.final_error_mm > step.tolerance_mm


@pytest.mark.parametrize(
    "dwell_s, check_ticks, speed_mm_s",
    [(0.04, 5, 5.0), (0.02, 5, 5.0), (0.05, 1, 2.0), (0.03, 7, 20.0), (0.04, 5, 0.2)],
)
def test_a_move_settles_at_the_first_check_that_ends_a_dwell_of_readings_in_position(
    link, dwell_s, check_ticks, speed_mm_s
):
    """From the log alone: the reading at a check at tick k is the controller's of tick k − 1 (the tool point of
    θ̂ − δ by Drake's kinematics, and whether its command passed the effort limit); a move ends at the first check,
    counted from its trajectory's end every ``check_ticks``, that closes a run of in-position readings spanning the
    dwell whose first and last are at most the speed × the dwell apart. At 0.2 mm/s (8 µm over the dwell, under two
    counts at the tool point) some window of readings all in position is refused for its speed."""
    robot, gains, task = link
    moves = [(0.6, 0.25, 0.05), (0.2, 0.2, 0.2), (0.5, 0.3, 0.02)]
    feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, (TRANSMISSION,))
    log = simulate(
        one_link_plan(robot, RADIUS, moves),
        robot,
        task,
        ComputedTorque(robot.plant, "link"),
        gains,
        config(settle_dwell_s=dwell_s, settle_check_ticks=check_ticks, settle_speed_mm_s=speed_mm_s),
        feedforward,
    )
    row = {tick: k for k, tick in enumerate(np.rint(log.t / PERIOD_S).astype(int))}
    held = 1 + int(np.ceil(dwell_s / (check_ticks * PERIOD_S) - 1e-9))
    span_s = (held - 1) * check_ticks * PERIOD_S
    q_read = log.q_measured[:, 0] - log.transmission_offset[:, 0]
    saturated = np.abs(log.tau_commanded[:, 0]) > robot.spec.effort_limits[0]
    waited, refused = [], 0
    for step, (_, _, tolerance) in zip(log.steps, moves, strict=True):
        end, last = round(step.t_move_end_s / PERIOD_S), round(step.t_end_s / PERIOD_S)
        checks = range(end, last + 1, check_ticks)
        points = [one_link_tool_point(robot, RADIUS, q_read[row[k - 1]]) for k in checks]
        inside = [
            not saturated[row[k - 1]] and 1e3 * np.linalg.norm(p - step.p_target_W) <= tolerance
            for k, p in zip(checks, points, strict=True)
        ]
        windows = [j for j in range(held - 1, len(inside)) if all(inside[j - held + 1 : j + 1])]
        slow = [j for j in windows if 1e3 * np.linalg.norm(points[j] - points[j - held + 1]) <= speed_mm_s * span_s]
        first = slow[0]
        refused += sum(j < first for j in windows)
        assert step.settled and checks[first] == last
        waited.append(last - end)
    assert max(waited) > (held - 1) * check_ticks  # some move waited beyond the dwell for its reading
    assert (refused > 0) == (speed_mm_s < 1.0), refused  # only the strict speed refuses a window in position


@pytest.mark.parametrize(
    "field, value",
    [
        ("settle_dwell_s", -0.01),
        ("settle_dwell_s", float("nan")),
        ("settle_dwell_s", 0.0),
        ("settle_dwell_s", 2.0),
        ("settle_speed_mm_s", 0.0),
        ("settle_speed_mm_s", float("inf")),
    ],
)
def test_a_dwell_or_speed_outside_their_ranges_is_refused(field, value):
    """A dwell must be positive (a reading has no speed without a span) and shorter than the timeout."""
    with pytest.raises(ConfigError, match=field):
        SimulationConfig(**{field: value})


def test_the_step_table_marks_a_true_final_error_past_its_tolerance():
    """The report's step table: a move the reading settled but the truth left outside its tolerance is in bold."""
    steps = [
        StepMetrics(
            0,
            "in",
            "gross",
            0.0,
            1.0,
            tolerance_mm=1.0,
            max_error_mm=2.0,
            final_error_mm=0.4,
            settle_time_s=0.04,
            success=True,
        ),
        StepMetrics(
            1,
            "out",
            "fine",
            1.0,
            2.0,
            tolerance_mm=0.5,
            max_error_mm=0.6,
            final_error_mm=0.58,
            settle_time_s=0.86,
            success=True,
        ),
        StepMetrics(2, "grasp", "grasp", 2.0, 2.2, duration_s=0.2),
    ]
    rows = step_table(steps)[2:]
    assert "| 0.400 |" in rows[0] and "**0.400**" not in rows[0]
    assert "| **0.580** |" in rows[1]
    assert "**" not in rows[2]
