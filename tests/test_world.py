"""The realistic world against analytic answers: one flexible joint (frequencies, damping), motor-side
friction, the encoders, the delay and current loop, model error; and the robots' drive sections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import flexible_link_robot
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from csm_pipeline.errors import ConfigError
from csm_pipeline.io.records import to_record
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.tasks import load_task
from csm_pipeline.world import WorldConfig, _kernel, build_world
from csm_pipeline.world.model_error import draw_perturbations, link_extents, perturbed
from csm_pipeline.world.sensors import MotorEncoders
from csm_pipeline.world.task_analysis import analyse_task_world
from csm_pipeline.world.truth import (
    MIN_STEPS_PER_PERIOD,
    MODE_STEP,
    drive_mode_frequencies,
    integration_step,
    truth_plant,
)

PERIOD_S = 1e-3
MASS, RADIUS, IZZ = 2.0, 0.25, 0.01
LINK_INERTIA = MASS * RADIUS**2 + IZZ  # about the vertical joint axis: no gravity torque


def one_link_robot(
    tmp_path,
    *,
    motor_inertia=0.05,
    stiffness=400.0,
    damping=0.1,
    viscous=0.0,
    coulomb=0.0,
    counts=2.0**20,
    current_hz=5000.0,
    effort=40.0,
):
    """A single vertical-axis revolute link on one flexible drive (robot.yaml + URDF in tmp_path)."""
    return flexible_link_robot(
        tmp_path,
        mass=MASS,
        radius=RADIUS,
        izz=IZZ,
        motor_inertia=motor_inertia,
        stiffness=stiffness,
        damping=damping,
        viscous=viscous,
        coulomb=coulomb,
        counts=counts,
        current_hz=current_hz,
        effort=effort,
        velocity=200.0,
    )


def open_loop(robot, command, duration_s, *, q0=0.0, motor0=0.0, log_period_s=1e-4):
    """The realistic world alone under a constant command: (t, link [q, q̇], motor [θ_m, θ̇_m])."""
    builder = DiagramBuilder()
    world = build_world(builder, robot, WorldConfig("realistic", 0.0, 0), PERIOD_S)
    source = builder.AddSystem(ConstantVectorSource(np.atleast_1d(np.asarray(command, dtype=float))))
    builder.Connect(source.get_output_port(), world.command_input)
    link_log = LogVectorOutput(world.plant.get_state_output_port(world.instance), builder, log_period_s)
    motor_log = LogVectorOutput(world.drives.get_motor_state_output_port(), builder, log_period_s)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    ResetIntegratorFromFlags(simulator, "runge_kutta2", world.time_step_s)
    world.initialise(root, np.array([q0]))
    world.drives.set_state(world.drives.GetMyMutableContextFromRoot(root), np.array([motor0]), np.zeros(1))
    simulator.AdvanceTo(duration_s)
    link, motor = link_log.FindLog(root), motor_log.FindLog(root)
    return link.sample_times(), link.data().T, motor.data().T


def frequency_and_damping(t, x):
    """Damped frequency (rad/s) from the mean period between upward zero crossings, damping ratio from the
    logarithmic decrement of successive positive peaks."""
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    crossings = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    omega_d = 2 * math.pi / np.mean(np.diff(crossings))
    peaks = [np.max(x[a:b]) for a, b in zip(up[:-1], up[1:], strict=True)]
    delta = np.mean(np.log(np.array(peaks[:-1]) / np.array(peaks[1:])))
    return omega_d, delta / math.sqrt(4 * math.pi**2 + delta**2)


@pytest.mark.parametrize("stiffness, damping", [(400.0, 0.1), (2500.0, 0.3)])
def test_locked_motor_mode_matches_sqrt_k_over_link_inertia(tmp_path, stiffness, damping):
    robot = one_link_robot(tmp_path, motor_inertia=1e9, stiffness=stiffness, damping=damping)
    t, link, _ = open_loop(robot, 0.0, 2.0, q0=0.01)
    omega_n = math.sqrt(stiffness / LINK_INERTIA)
    zeta = damping / (2 * math.sqrt(stiffness * LINK_INERTIA))
    omega_d, measured_zeta = frequency_and_damping(t, link[:, 0])
    assert omega_d == pytest.approx(omega_n * math.sqrt(1 - zeta**2), rel=0.02)
    assert measured_zeta == pytest.approx(zeta, rel=0.10)
    spec = robot.spec.home_resonance_hz[0]
    assert spec == pytest.approx(omega_n / (2 * math.pi), rel=1e-6)  # M_jj less a 1e9 armature: round-off


@pytest.mark.parametrize("motor_inertia", [0.05, 0.4])
def test_free_motor_mode_matches_sqrt_k_times_sum_of_inverse_inertias(tmp_path, motor_inertia):
    stiffness, damping = 900.0, 0.2
    robot = one_link_robot(tmp_path, motor_inertia=motor_inertia, stiffness=stiffness, damping=damping)
    deflection = 0.01  # with zero momentum: motor and link swing against each other about their centre
    share = LINK_INERTIA / (motor_inertia + LINK_INERTIA)
    t, link, motor = open_loop(robot, 0.0, 1.5, q0=-deflection * (1 - share), motor0=deflection * share)
    reduced = motor_inertia * LINK_INERTIA / (motor_inertia + LINK_INERTIA)
    omega_n = math.sqrt(stiffness * (1 / motor_inertia + 1 / LINK_INERTIA))
    zeta = damping / (2 * math.sqrt(stiffness * reduced))
    omega_d, measured_zeta = frequency_and_damping(t, link[:, 0])  # the link swings against the motor
    assert omega_d == pytest.approx(omega_n * math.sqrt(1 - zeta**2), rel=0.02)
    assert measured_zeta == pytest.approx(zeta, rel=0.10)


@pytest.mark.parametrize("fraction", [0.3, 0.95])
def test_torque_below_coulomb_friction_leaves_the_joint_still(tmp_path, fraction):
    coulomb, viscous = 2.0, 0.5
    robot = one_link_robot(tmp_path, stiffness=2000.0, damping=2.0, viscous=viscous, coulomb=coulomb)
    t, link, motor = open_loop(robot, fraction * coulomb, 1.0)
    assert np.max(np.abs(motor[:, 1])) == 0.0  # stiction: the motor never slips
    assert np.max(np.abs(link[:, 0])) < 1e-12


@pytest.mark.parametrize("torque", [3.0, 5.0])
def test_torque_above_coulomb_friction_reaches_the_viscous_steady_speed(tmp_path, torque):
    coulomb, viscous = 2.0, 0.5
    robot = one_link_robot(tmp_path, stiffness=2000.0, damping=2.0, viscous=viscous, coulomb=coulomb)
    t, link, motor = open_loop(robot, torque, 3.0)
    steady = (torque - coulomb) / viscous
    assert link[-1, 1] == pytest.approx(steady, rel=0.01)
    assert motor[-1, 1] == pytest.approx(steady, rel=0.01)


class _StepCommand(LeafSystem):
    """A controller stand-in: at tick ``k`` its output (a state, like the controller's) steps to ``value``."""

    def __init__(self, k: int, value: float):
        super().__init__()
        state = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("command", state)
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD_S, 0.0, self._tick)
        self._k, self._value = k, value

    def _tick(self, context, discrete_state):
        if round(context.get_time() / PERIOD_S) >= self._k:
            discrete_state.get_mutable_vector(0).SetFromVector([self._value])


def test_a_torque_commanded_at_tick_k_reaches_the_plant_from_tick_k_plus_1(tmp_path):
    current_hz, k, value = 2000.0, 5, 1.5
    robot = one_link_robot(tmp_path, stiffness=1e4, damping=1.0, current_hz=current_hz)
    builder = DiagramBuilder()
    world = build_world(builder, robot, WorldConfig("realistic", 0.0, 0), PERIOD_S)
    step = builder.AddSystem(_StepCommand(k, value))
    builder.Connect(step.get_output_port(), world.command_input)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    ResetIntegratorFromFlags(simulator, "runge_kutta2", world.time_step_s)
    world.initialise(root, np.zeros(1))
    drives_context = world.drives.GetMyContextFromRoot(root)
    torque = {}
    for t in (k * PERIOD_S + 0.5e-3, (k + 1) * PERIOD_S + 1e-9, (k + 1) * PERIOD_S + 0.25e-3, (k + 3) * PERIOD_S):
        simulator.AdvanceTo(t)
        torque[t] = float(world.drives.motor_torque(drives_context)[0])
    times = sorted(torque)
    corner = 2 * math.pi * current_hz
    assert torque[times[0]] == 0.0  # computed at tick k, not yet applied
    assert torque[times[1]] == pytest.approx(value * (1 - math.exp(-corner * 1e-9)), rel=1e-6)  # from tick k + 1
    assert torque[times[2]] == pytest.approx(value * (1 - math.exp(-corner * 0.25e-3)), rel=1e-9)
    assert torque[times[3]] == pytest.approx(value * (1 - math.exp(-corner * 2e-3)), rel=1e-9)


def test_amplifier_saturates_at_the_effort_limit(tmp_path):
    robot = one_link_robot(tmp_path, stiffness=1e4, damping=1.0, effort=3.0)
    builder = DiagramBuilder()
    world = build_world(builder, robot, WorldConfig("realistic", 0.0, 0), PERIOD_S)
    builder.Connect(builder.AddSystem(ConstantVectorSource([50.0])).get_output_port(), world.command_input)
    simulator = Simulator(builder.Build())
    world.initialise(simulator.get_mutable_context(), np.zeros(1))
    simulator.AdvanceTo(0.05)
    torque = world.drives.motor_torque(world.drives.GetMyContextFromRoot(simulator.get_context()))
    assert torque[0] == pytest.approx(3.0, rel=1e-6)


class StepDrive:
    """The two fields of a drive section the world's step depends on."""

    def __init__(self, stiffness, motor_inertia):
        self.stiffness = np.asarray(stiffness, dtype=float)
        self.motor_inertia = np.asarray(motor_inertia, dtype=float)


@pytest.mark.parametrize(
    "period_s, stiffness, motor_inertia, link_inertia",
    [
        (1e-3, [400.0], [0.05], [0.135]),  # soft: the step is set by the minimum steps a period
        (1e-3, [2.0e5, 5.0e4], [0.02, 0.3], [0.05, 1.0]),  # stiff: set by the fastest mode
        (2e-3, [1.0e6], [0.01], [0.02]),
        (5e-4, [3.0e4, 3.0e4], [0.1, 0.1], [0.5, 2.0]),
    ],
)
def test_world_step_is_the_longest_power_of_two_division_of_the_period_that_resolves_modes_and_stick_slip(
    period_s, stiffness, motor_inertia, link_inertia
):
    """The step resolves the drive's fastest free mode (ω h <= MODE_STEP) and the motors' stick-slip (at least
    MIN_STEPS_PER_PERIOD steps a period: at 4, csm's fine-move error on the default run read 3 % low), divides
    the period by a power of two, and is the longest such step: twice it breaks one of those bounds."""
    drive = StepDrive(stiffness, motor_inertia)
    step = integration_step(period_s, drive, np.asarray(link_inertia))
    omega = float(np.max(drive_mode_frequencies(drive, np.asarray(link_inertia))))
    steps = round(period_s / step)
    assert math.isclose(period_s / step, steps, rel_tol=1e-12) and steps & (steps - 1) == 0
    assert steps >= MIN_STEPS_PER_PERIOD >= 8
    assert omega * step <= MODE_STEP * (1 + 1e-12)
    assert steps == MIN_STEPS_PER_PERIOD or omega * 2 * step > MODE_STEP


@pytest.mark.parametrize("task", ["assembly_task", "ur5_assembly_task"])
def test_shipped_tasks_run_the_realistic_world_at_125_us(task):
    """Both shipped tasks' realistic worlds step at 125 µs at 1 kHz (docs/world.md's figures are at that step)."""
    loaded = load_task(task)
    robot = load_robot(loaded.robot)
    request = RunRequest(task, 1.0, world="realistic").validated()
    world = analyse_task_world(robot, request.world_config(robot), plan_task(loaded, 1.0), loaded, request.period_s)
    assert request.period_s == pytest.approx(1e-3) and world.time_step_s == pytest.approx(125e-6, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_encoder_reads_whole_counts_and_estimates_velocity_from_them(seed):
    rng = np.random.default_rng(seed)
    resolution = np.array([2 * math.pi / 4000, 1e-4, 2 * math.pi / 2**17])
    encoders = MotorEncoders(resolution, PERIOD_S)
    context = encoders.CreateDefaultContext()
    previous = rng.uniform(-1, 1, 3)
    encoders.set_state(context, previous)
    true_velocity = rng.uniform(-2, 2, 3)
    position = previous + true_velocity * PERIOD_S + rng.uniform(-0.3, 0.3, 3) * resolution
    encoders.get_motor_state_input_port().FixValue(context, np.r_[position, 99.0 * np.ones(3)])  # true speed unused
    measured = encoders.get_measured_state_output_port().Eval(context)
    counts = measured[:3] / resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(measured[:3] - position) <= 0.5 * resolution + 1e-15)
    alpha = math.exp(-2 * math.pi * encoders.filter_hz * PERIOD_S)
    reading0 = resolution * np.round(previous / resolution)
    np.testing.assert_allclose(measured[3:], (1 - alpha) * (measured[:3] - reading0) / PERIOD_S, rtol=1e-12)


def test_the_compiled_world_steps_refuse_arrays_of_the_wrong_size():
    n = 3
    ones = np.ones(n)
    drives = _kernel.drives(ones, ones, ones, ones, 1e-4, ones, ones)
    motor, memory = np.zeros(2 * n), np.zeros(3 * n + 1)
    _kernel.step(drives, 4, 4e-4, np.zeros(n), np.zeros(n), motor, memory)  # a tick: the command is read
    _kernel.step(drives, 5, 5e-4, np.zeros(n), None, motor, memory)  # between ticks it is not
    for name, arguments in (
        ("impulse", (np.zeros(n + 1), None, motor, memory)),
        ("command", (np.zeros(n), np.zeros(n - 1), motor, memory)),
        ("motor", (np.zeros(n), None, np.zeros(3 * n), memory)),
        ("memory", (np.zeros(n), None, motor, np.zeros(2 * n + 1))),
    ):
        index = 8 if name == "command" else 5
        with pytest.raises(ValueError, match=f"^{name} must be a contiguous float64 array of"):
            _kernel.step(drives, index, index * 1e-4, *arguments)
    with pytest.raises(ValueError, match="step_s must be > 0"):
        _kernel.drives(ones, ones, ones, ones, 0.0, ones, ones)
    with pytest.raises(ValueError, match="^viscous must be"):
        _kernel.drives(ones, ones, ones, ones, 1e-4, np.ones(n + 1), ones)
    with pytest.raises(ValueError, match="^out must be"):
        _kernel.encoders(ones, 0.5, 1e-3, np.zeros(2 * n), np.zeros(2 * n), np.zeros(n))


def test_model_error_draw_is_seeded_bounded_and_physically_valid():
    robot = load_robot("stanford_arm")
    truth = truth_plant(robot, WorldConfig("realistic", 0.0, 0))
    extents = link_extents(truth.plant, truth.instance)
    assert set(extents) == {f"link{i}" for i in range(1, 7)}
    first = draw_perturbations(extents, 0.2, seed=3)
    assert to_record(first) == to_record(draw_perturbations(extents, 0.2, seed=3))
    assert [d.mass_factor for d in first] != [d.mass_factor for d in draw_perturbations(extents, 0.2, seed=4)]
    for draw in first:
        assert 0.8 <= draw.mass_factor <= 1.2 and 0.8 <= draw.inertia_factor <= 1.2
        assert np.linalg.norm(draw.com_shift_m) <= 0.2 * extents[draw.body] + 1e-12
        nominal = truth.plant.GetBodyByName(draw.body).default_spatial_inertia()
        world = perturbed(nominal, draw)
        assert world.IsPhysicallyValid()
        assert world.get_mass() == pytest.approx(nominal.get_mass() * draw.mass_factor)
        central = lambda m: m.Shift(m.get_com()).CalcRotationalInertia().CopyToFullMatrix3()  # noqa: E731
        np.testing.assert_allclose(central(world), draw.inertia_factor * central(nominal), rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(world.get_com() - nominal.get_com(), draw.com_shift_m, atol=1e-15)


@pytest.mark.parametrize("fraction", [-0.1, 0.5, 0.7, float("nan")])
def test_model_error_outside_its_range_is_refused(fraction):
    with pytest.raises(ConfigError, match="model_error"):
        WorldConfig("realistic", fraction, 0).validated(load_robot("stanford_arm"))


def test_world_without_drive_section_is_ideal_only(tmp_path):
    one_link_robot(tmp_path)
    bare = load_robot(tmp_path / "link.urdf")
    assert bare.spec.drive is None
    with pytest.raises(ConfigError, match="drive"):
        WorldConfig("realistic", 0.0, 0).validated(bare)
    WorldConfig("ideal", 0.1, 0).validated(bare)


@pytest.mark.parametrize("name", ["stanford_arm", "ur5"])
def test_shipped_robots_state_their_drives(name):
    robot = load_robot(name)
    drive = robot.spec.drive
    assert drive is not None and drive.num_joints == robot.spec.num_joints
    np.testing.assert_allclose(drive.motor_inertia, robot.spec.armature, rtol=1e-12)
    assert all(f > 0 for f in robot.spec.home_resonance_hz)


def test_ideal_world_without_model_error_reproduces_the_rigid_regression_exactly():
    """A stored regression of the ideal world's run (rigid plant, exact sensing, no delay, controllers told nothing
    of the part) at the paper's 20 rad/s servo, and pd at max."""
    import json
    from pathlib import Path

    from csm_pipeline.execution.servo import PAPER_BANDWIDTH, BandwidthChoice
    from csm_pipeline.study.requests import RunRequest
    from csm_pipeline.study.run import run_experiment

    reference = json.loads((Path(__file__).parent / "data" / "ideal_world_assembly_speed2.json").read_text())
    task = str(Path(__file__).parent / "data" / "regression_assembly_task.yaml")  # the regression's cycle
    # then every controller ran the paper's 20 rad/s servo and pd-max was pd at max: two runs now
    results = {}
    for bandwidth, names in (
        (PAPER_BANDWIDTH, ("csm", "pd", "stanford", "computed-torque")),
        (BandwidthChoice(), ("pd",)),
    ):
        request = RunRequest(
            task,
            reference["speed"],
            controllers=names,
            lookup=reference["lookup"],
            world="ideal",
            model_error=0.0,
            payload_knowledge="none",
            bandwidth=bandwidth,
        )
        results[bandwidth.text] = to_record(run_experiment(request).result)  # compared field by field to the JSON
    low, high = results["20"], results["max"]
    assert low["world"]["profile"] == "ideal" and low["world"]["link_perturbations"] == []
    # max comes from eigenvalues of sampled loop matrices (LAPACK): the same to round-off across numpy builds, not
    # bit for bit (346.3665332690009 and ...0097 seen)
    assert high["servo"]["controllers"]["pd"]["bandwidth_rad_s"] == pytest.approx(
        [reference["pd_max_bandwidth_rad_s"]] * 6, rel=1e-12, abs=0
    )
    measured = low["controllers"] | {"pd-max": high["controllers"]["pd"]}
    for name, expected in reference["controllers"].items():
        got = measured[name]
        # the discrete outcomes exactly: success, every tick the cycle took (the times as whole ticks: they were
        # sums of floating-point durations then and are whole ticks times the period now), the saturated ticks
        # (their fraction to within the last tick's worth: that run's log lost its final tick when floating-point
        # drift stopped it a rounding error before the tick's time). The continuous figures to round-off: the
        # compiled table kernel and servo sum in another order than numpy did, which moves the last bits of a
        # tick, and the closed loop carries them through thousands of ticks (1e-11 seen)
        times = ("cycle_time_s", "motion_time_s", "settle_time_s", "dwell_time_s")
        assert got["success"] == expected["success"], name
        assert {key: round(got[key] / request.period_s) for key in times} == {
            key: round(expected[key] / request.period_s) for key in times
        }, name
        for key in times:
            assert got[key] == pytest.approx(expected[key], rel=0.0, abs=1e-9), (name, key)
        ticks = round(expected["cycle_time_s"] / request.period_s)
        assert got["saturated_fraction"] == pytest.approx(
            expected["saturated_fraction"], rel=0.0, abs=expected["saturated_fraction"] / ticks + 1e-15
        ), name
        for key in set(expected) - {"success", "saturated_fraction", *times}:
            assert got[key] == pytest.approx(expected[key], rel=1e-10, abs=0.0), (name, key)


def test_the_plans_link_inertias_are_pinocchios_at_its_own_samples():
    """The link-side M_jj along the plan, before the part is grasped, against Pinocchio's CRBA at each segment's
    samples taken one at a time (no rotor inertia: the realistic world's plant); and the run's range holds them."""
    import pinocchio as pin

    from csm_pipeline.planning.plan import Event
    from csm_pipeline.robots.pinocchio_reference import pinocchio_model
    from csm_pipeline.world.task_analysis import SAMPLES_PER_SEGMENT, segment_link_inertias

    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    plan = plan_task(task, 2.0)
    model, order = pinocchio_model(pin, robot)
    model.armature[:] = 0.0
    data = model.createData()
    ranges = segment_link_inertias(robot, plan, task)
    world = analyse_task_world(robot, WorldConfig("realistic", 0.0, 0), plan, task, 1e-3)
    checked = 0
    for item in plan.items:
        if isinstance(item, Event):
            if item.kind == "grasp":
                break  # the part's inertia is Drake's payload model, not Pinocchio's arm
            continue
        k = plan.segments.index(item)
        diagonals = []
        for t in np.linspace(item.t_start_s, item.t_start_s + item.duration_s, SAMPLES_PER_SEGMENT):
            q = np.zeros(model.nq)
            q[order] = np.asarray(item.q(np.array([t]))).reshape(-1)
            diagonals.append(np.diag(pin.crba(model, data, q))[order])
        np.testing.assert_allclose(ranges[k][0], np.min(diagonals, axis=0), rtol=1e-9)
        np.testing.assert_allclose(ranges[k][1], np.max(diagonals, axis=0), rtol=1e-9)
        assert np.all(world.nominal_link_inertia_min <= ranges[k][0] + 1e-12)
        assert np.all(ranges[k][1] <= world.nominal_link_inertia_max + 1e-12)
        checked += 1
    assert checked >= 1
