"""Iterative learning control on one flexible joint with friction: the update against a hand-computed case, the
correction indexed through differing settle waits, the link estimate and what of it is learned (not the deflection
no torque moves), the error over cycles against the designed convergence factor, and a seeded random torque that
learning does not amplify beyond the bound the design predicts."""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise

import numpy as np
import pytest
from conftest import ONE_LINK, MinimumJerk, flexible_link_robot, one_link_plan, one_link_task
from scipy.signal import butter, filtfilt

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import ComputedTorque, IndependentJointPD
from csm_pipeline.execution.drive_feedforward import DRIVE_TERMS, DriveFeedforward
from csm_pipeline.execution.flexible_loop import JointDrive
from csm_pipeline.execution.learning import (
    FACTOR_LIMIT,
    LearnedCorrection,
    LearningConfig,
    LearningDesign,
    admissible_correction,
    convergence_factor,
    crossover_frequency,
    design_learning,
    iteration_matrix,
    learned_error,
    learning_operator,
    link_estimate,
    move_drives,
    move_errors,
    nominal_lifted_map,
    simulate_cycles,
    update_correction,
    zero_phase_filter,
)
from csm_pipeline.execution.max_servo import nominal_inertia
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.execution.simulate import (
    SimulationConfig,
    SimulationLog,
    StepRecord,
    simulate,
)
from csm_pipeline.io.table_store import load_or_build
from csm_pipeline.planning.plan import FineSegment, GrossSegment, Plan
from csm_pipeline.planning.planner import plan_task
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.setup import drive_variants, learning_config, servo_settings, table_request
from csm_pipeline.tasks import load_task
from csm_pipeline.world import WorldConfig
from csm_pipeline.world.sensors import velocity_filter_alpha
from csm_pipeline.world.task_analysis import analyse_task_world, segment_link_inertias
from csm_pipeline.world.truth import truth_plant

PERIOD_S = 1e-3
MASS, RADIUS, IZZ, MOTOR_INERTIA, STIFFNESS, DAMPING, VISCOUS, COULOMB = (
    ONE_LINK[k] for k in ("mass", "radius", "izz", "motor_inertia", "stiffness", "damping", "viscous", "coulomb")
)
LINK_INERTIA = MASS * RADIUS**2 + IZZ
BANDWIDTH_RAD_S = 40.0


@pytest.fixture(scope="module")
def joint(tmp_path_factory):
    """One vertical link on a flexible drive with Coulomb and viscous friction, its servo and design model."""
    robot = flexible_link_robot(tmp_path_factory.mktemp("one_link"), **ONE_LINK)
    gains = one_link_gains(robot)
    drives = [[JointDrive(MOTOR_INERTIA, LINK_INERTIA, STIFFNESS, DAMPING, VISCOUS, 2 * np.pi * 1000.0)]]
    task = one_link_task("out and back")
    return robot, gains, drives, task


def one_link_gains(robot) -> ServoGains:
    """The one link's servo: the rule at ``BANDWIDTH_RAD_S``, critically damped, on its link and rotor inertia."""
    return ServoGains.from_rule(
        BANDWIDTH_RAD_S, 1.0, np.array([LINK_INERTIA + MOTOR_INERTIA]), robot.spec.effort_limits
    )


def realistic(**world) -> SimulationConfig:
    inertia = np.array([LINK_INERTIA])
    return SimulationConfig(
        world=WorldConfig("realistic", **({"model_error": 0.0, "seed": 0} | world)),
        link_inertia_range=(0.8 * inertia, 1.2 * inertia),
    )


def stacked(arrays) -> np.ndarray:
    return np.concatenate([a[:, 0] for a in arrays])


def test_learning_operator_and_update_against_a_hand_computed_case():
    """L e is γ times the PID on the error one tick ahead (zero past the window), and the update is Q (u + L e)
    with Q the Butterworth forward then backward from rest: Hᵀ H from its impulse response."""
    e = np.array([1.0, 2.0, 0.0, -1.0])
    kp, kd, ki, gain, T = 3.0, 0.5, 10.0, 0.5, 0.1
    # j = 0: e1 = 2, e1 − e0 = 1, Σ e0..e1 = 3 → 0.5 (6 + 5 + 3) = 7;  j = 1: e2 = 0, −2, Σ = 3 → 0.5 (0 − 10 + 3)
    # j = 2: e3 = −1, −1, Σ = 2 → 0.5 (−3 − 5 + 2);  j = 3: e4 = 0 (past the end), +1, Σ = 2 → 0.5 (0 + 5 + 2)
    np.testing.assert_allclose(learning_operator(e, kp, kd, ki, gain, T), [7.0, -3.5, -3.0, 3.5], rtol=1e-12)
    # a lead of two ticks: the same PID on the error one tick further on (its integral from the window's start)
    shifted = np.r_[e[1:], 0.0]
    expected = learning_operator(shifted, kp, kd, ki, gain, T) + gain * ki * T * e[0]
    np.testing.assert_allclose(learning_operator(e, kp, kd, ki, gain, T, lead_ticks=2), expected, rtol=1e-12)

    corner_hz, ticks = 50.0, 12
    b, a = butter(2, corner_hz / 500.0)
    impulse = np.zeros(ticks)
    for k in range(ticks):  # the difference equation a0 y_k = Σ b_i x_{k-i} − Σ a_i y_{k-i}, from rest
        impulse[k] = (
            (b[0] if k == 0 else 0.0)
            - sum(a[i] * impulse[k - i] for i in (1, 2) if k - i >= 0)
            + sum(b[i] for i in (1, 2) if k == i)
        ) / a[0]
    H = np.array([[impulse[r - c] if r >= c else 0.0 for c in range(ticks)] for r in range(ticks)])
    x = np.random.default_rng(1).normal(size=ticks)
    np.testing.assert_allclose(zero_phase_filter(x, corner_hz, PERIOD_S), H.T @ H @ x, rtol=1e-10, atol=1e-12)
    assert np.linalg.norm(H.T @ H, 2) <= 1.0

    # update_correction on a hand-made log: one move of 4 ticks, a window of 2 more, the step ending after 5 ticks
    segment = GrossSegment(0, "m", 0.0, 4 * PERIOD_S, None, 1.0, None, False, None, MinimumJerk(0, 1, 1), 0.0)
    plan = Plan("p", "test", "one", ("j",), 1.0, 1.0, None, np.zeros(1), (segment,), ())
    t = PERIOD_S * np.arange(8)
    q_d = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.4, 0.4, 0.4])[:, None]
    offset = np.full((8, 1), 0.01)
    q_measured = q_d + offset - np.array([0.0, 1.0, 2.0, 0.5, -1.0, 3.0, 7.0, 7.0])[:, None] * 1e-3
    step = StepRecord(0, "m", "gross", 0.0, 4 * PERIOD_S, 5 * PERIOD_S, True, 1.0, None)
    zeros = np.zeros((8, 1))
    u = np.array([0.1, 0.2, 0.3, 0.2, 0.1, 0.0])
    feedforward = np.array([5.0, 20.0, 40.0, 50.0, 40.0, 20.0, 5.0, 0.0])  # the law's own model torque

    def log_of(effort_limit: float) -> SimulationLog:
        tau_model = (feedforward + np.r_[u, 0.0, 0.0])[:, None]  # the correction played from the move's start
        return SimulationLog(
            "pd",
            t,
            zeros,
            zeros,
            q_measured,
            zeros,
            q_d,
            zeros,
            zeros,
            zeros,
            zeros,
            tau_model,
            np.zeros(8, dtype=np.int64),
            np.zeros(8, dtype=bool),
            (step,),
            None,
            np.array([effort_limit]),
            np.ones(1),
            0.0,
            transmission_offset=offset,
            torque_offset=np.r_[u, 0.0, 0.0][:, None],
        )

    measured = np.array([0.0, 1.0, 2.0, 0.5, -1.0, 3.0]) * 1e-3  # tick 5, the next step's, is in the window too
    np.testing.assert_allclose(move_errors(log_of(100.0), plan, [6], PERIOD_S)[0][:, 0], measured, atol=1e-15)
    gains = ServoGains.from_rule(40.0, 1.0, np.array([0.3]), np.array([100.0]))
    design = LearningDesign(0.5, np.array([100.0]), 2 * PERIOD_S, np.array([0.5]))
    learned = update_correction(LearnedCorrection((u[:, None],)), log_of(100.0), plan, gains, design, PERIOD_S)
    expected = zero_phase_filter(
        u + learning_operator(measured, gains.kp[0], gains.kd[0], gains.ki[0], 0.5, PERIOD_S), 100.0, PERIOD_S
    )
    np.testing.assert_allclose(learned.torque[0][:, 0], expected, rtol=1e-12)  # within the amplifier's range
    assert learned.updates == 1
    with pytest.raises(ConfigError, match="torque offset"):  # the update subtracts the correction the log played
        update_correction(
            LearnedCorrection((u[:, None],)), replace(log_of(100.0), torque_offset=None), plan, gains, design, PERIOD_S
        )
    # an amplifier of 45: f + u held within ±45 (f alone beyond it at tick 3: the correction may only pull back)
    limited = update_correction(LearnedCorrection((u[:, None],)), log_of(45.0), plan, gains, design, PERIOD_S)
    high = np.maximum(45.0 - feedforward[:6], 0.0)
    low = np.minimum(-45.0 - feedforward[:6], 0.0)
    np.testing.assert_allclose(limited.torque[0][:, 0], np.clip(expected, low, high), rtol=1e-12)
    assert np.any(expected > high)  # the projection acted
    # the relaxed step: full for the first 3 updates, then 3/(k + 1) of the way from u to the full step's result
    relaxed = replace(design, full_updates=3)
    assert [relaxed.step(k) for k in range(6)] == [1.0, 1.0, 1.0, 0.75, 0.6, 0.5]
    assert design.step(10) == 1.0  # None: every step full
    for updates, beta in ((2, 1.0), (5, 0.5)):
        later = update_correction(
            LearnedCorrection((u[:, None],), updates), log_of(100.0), plan, gains, relaxed, PERIOD_S
        )
        np.testing.assert_allclose(later.torque[0][:, 0], (1 - beta) * u + beta * expected, rtol=1e-12)
        assert later.updates == updates + 1


@pytest.mark.parametrize("seed", range(3))
def test_the_projection_onto_the_amplifiers_range_is_a_nonexpansive_box(seed):
    """admissible_correction: f + u within ±limits (or zero where f alone is beyond), u itself where it already is,
    and ‖P x − P y‖ ≤ ‖x − y‖, the property that keeps the update's contraction."""
    rng = np.random.default_rng(seed)
    limits = np.array([10.0, 2.0, 50.0])
    feedforward = rng.uniform(-1.3, 1.3, size=(200, 3)) * limits
    x, y = rng.normal(scale=20.0, size=(2, 200, 3))
    px, py = admissible_correction(x, feedforward, limits), admissible_correction(y, feedforward, limits)
    inside = np.abs(feedforward) <= limits
    assert np.all(np.abs(feedforward + px)[inside] <= np.broadcast_to(limits, feedforward.shape)[inside] + 1e-12)
    beyond = ~inside
    assert np.all(np.sign(px[beyond]) != np.sign(feedforward[beyond]))  # only pulls back, or zero
    assert np.all(np.abs(px[beyond]) <= np.abs(x[beyond]))
    within = np.abs(feedforward + x) <= limits
    np.testing.assert_array_equal(px[within & inside], x[within & inside])
    assert np.linalg.norm(px - py) <= np.linalg.norm(x - y)


def test_the_correction_is_indexed_by_each_moves_own_start_through_differing_settle_waits(joint):
    """Two runs whose first move settles for different times: in both, the torque the controller adds at a tick (and
    the log's ``torque_offset``, which the update subtracts to find the controller's own feedforward) is the sum over
    the moves of row k of each move's window at that move's k-th tick (a window that outlasts its settle goes on into
    the next move, adding), zero after the windows; and the error the update reads for each move is the rows from
    that move's own start."""
    robot, gains, _, task = joint
    plan = one_link_plan(robot, RADIUS, [(0.5, 0.3, 0.05), (0.0, 0.3, 0.05)])
    design = LearningDesign(0.5, np.array([3.0]), 0.25, np.array([0.5]))
    window = [design.window_ticks(s, PERIOD_S) for s in plan.segments]
    correction = LearnedCorrection(tuple(np.linspace(1.0 + m, 2.0 + m, rows)[:, None] for m, rows in enumerate(window)))
    starts, overlaps = [], []
    for check_ticks in (1, 40):
        config = replace(realistic(), settle_check_ticks=check_ticks)
        log = simulate(plan, robot, task, IndependentJointPD(1), gains, config, torque_offsets=correction.torque)
        ticks = np.rint(log.t / PERIOD_S).astype(int)
        added = log.tau_model[:, 0]  # pd without drive feedforward: the feedforward is the correction alone
        expected = np.zeros_like(added)
        for m, step in enumerate(log.steps):
            start = round(step.t_start_s / PERIOD_S)
            rows = min(window[m], ticks[-1] + 1 - start)
            expected[(ticks >= start) & (ticks < start + rows)] += correction.torque[m][:rows, 0]
        np.testing.assert_allclose(added, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(log.torque_offset[:, 0], expected, rtol=0, atol=1e-12)  # the log records it
        errors = move_errors(log, plan, window, PERIOD_S)
        second = log.steps[1]
        start = round(second.t_start_s / PERIOD_S)
        rows = slice(start, start + window[1])
        np.testing.assert_allclose(errors[1][:, 0], (log.q_d + log.transmission_offset - log.q_measured)[rows, 0])
        starts.append(start)
        first = log.steps[0]
        overlaps.append(first.t_end_s - first.t_move_end_s < design.settle_window_s)
    assert starts[1] - starts[0] >= 10  # the settle waits differed
    assert any(overlaps)  # and a window outlasted its settle


def test_the_link_estimate_follows_the_worlds_link(joint):
    """From the motor encoder and the commands alone, with the datasheet's drive, the link angle is estimated to
    within τ_c / K (the deflection the friction leaves unknown at rest, 0.15 mrad) and five encoder counts
    (0.08 mrad), a tenth of what the motor encoder misses of it (the drive's deflection, up to 2.8 mrad); the test
    reads the world's true link angle to check, the estimate never does."""
    robot, gains, _, task = joint
    plan = one_link_plan(robot, RADIUS, [(0.8, 0.5, 0.05), (0.0, 0.5, 0.05)])
    law = ComputedTorque(robot.plant, "link")
    feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, DRIVE_TERMS)
    log = simulate(plan, robot, task, law, gains, realistic(friction_error=0.0), feedforward)
    drive = robot.spec.drive
    estimate = link_estimate(log.q_measured, log.tau_commanded, drive, log.effort_limits, PERIOD_S)
    error = np.abs(estimate - log.q)[:, 0]
    missed = np.abs(log.q_measured - log.q)[:, 0]
    tolerance = COULOMB / STIFFNESS + 5 * drive.encoder_resolution[0]
    assert error.max() <= tolerance, (error.max(), tolerance)
    assert error.max() <= 0.1 * missed.max(), (error.max(), missed.max())


def test_what_no_torque_can_move_is_not_learned(tmp_path):
    """A link in the vertical plane, 20 % heavier than its datasheet, held at 0.8 rad: the servo's integral pins the
    motor to its setpoint and the drive carries the extra weight, so the link estimate's error exceeds the motor's
    by the deflection the datasheet misses, 0.2 m g r cos q / K (0.62 mrad), which no added torque changes. Below
    the servo's integral corner the learned error is the motor's: that offset is not in it (a hundredth of it
    left), while the drive's swing above the corner is (its high-passed part the link estimate's to 1 %). Learned,
    the offset would wind the correction up against the integral by γ K_i Σ T e an update."""
    upright = ONE_LINK | {"axis": "y", "coulomb": 0.0}  # no stiction: at rest the drive carries the motor's torque
    (tmp_path / "datasheet").mkdir()
    (tmp_path / "world").mkdir()
    robot = flexible_link_robot(tmp_path / "datasheet", **upright)
    world = flexible_link_robot(tmp_path / "world", **(upright | {"mass": 1.2 * MASS}))
    gains = one_link_gains(robot)
    task = one_link_task("out and hold")
    plan = one_link_plan(robot, RADIUS, [(0.8, 0.5, 0.05)])
    law = ComputedTorque(robot.plant, "link")  # the datasheet's weight: the world's extra fifth is model error
    feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, DRIVE_TERMS)
    config = replace(realistic(friction_error=0.0), settle_dwell_s=0.8)  # a hold long enough for the integral
    log = simulate(plan, world, task, law, gains, config, feedforward)
    crossover = (crossover_frequency(gains, 0),)
    motor = learned_error(log, PERIOD_S, ("motor",))[:, 0]
    estimate = link_estimate(log.q_measured, log.tau_commanded, robot.spec.drive, log.effort_limits, PERIOD_S)
    link = (log.q_d - estimate)[:, 0]
    learned = learned_error(log, PERIOD_S, ("link-estimate",), robot.spec.drive, crossover)[:, 0]
    held = log.t >= log.t[-1] - 0.2  # the hold's last 0.2 s, the integral's corner (0.6 Hz) long past
    missed = -0.2 * MASS * 9.81 * RADIUS * np.cos(0.8) / STIFFNESS  # the extra weight pulls the link below q̂
    offset = np.mean(link[held] - motor[held])
    assert abs(offset - missed) <= 0.05 * abs(missed), (offset, missed)
    assert abs(np.mean(learned[held] - motor[held])) <= 0.01 * abs(missed)
    swing = log.t <= plan.segments[0].t_end_s + 0.1  # the move and its settle's start, where the drive swings
    b, a = butter(2, 10 * crossover[0] / (0.5 / PERIOD_S), "high")
    fast = [filtfilt(b, a, x)[swing] for x in (link, learned)]
    assert np.linalg.norm(fast[1] - fast[0]) <= 0.01 * np.linalg.norm(fast[0])


@pytest.mark.parametrize(("source", "per_move", "lead"), [("motor", False, 1), ("link-estimate", True, 8)])
def test_error_over_cycles_contracts_by_the_designed_factor(joint, source, per_move, lead):
    """On the flexible joint with friction (the world's drive the datasheet's), the correction's change from cycle
    to cycle contracts by at most the lifted factor ρ = ‖Q (I − L P)‖₂ of the nominal loop (P to the motor's
    position, or to the link's for the link estimate; Q at each move's corner for a per-move design, L with its
    lead), and so does the change of the measured error; the error falls monotonically, and the tool point tracks
    better."""
    robot, gains, drives, task = joint
    plan = one_link_plan(robot, RADIUS, [(0.8, 0.5, 0.05), (0.0, 0.5, 0.05)])
    learning = LearningConfig(
        cycles=5, settle_window_s=0.05, error_source=source, corner_per_move=per_move, lead_ticks=lead
    )
    law = ComputedTorque(robot.plant, "link")
    feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, DRIVE_TERMS)
    run = simulate_cycles(plan, robot, task, law, gains, realistic(friction_error=0.0), feedforward, learning, drives)
    design = run.design
    assert design.error_sources == (source,) and bool(design.segment_corner_hz) == per_move
    ticks = max(design.window_ticks(s, PERIOD_S) for s in plan.segments)
    moves = range(len(plan.segments)) if per_move else [None]
    rho = max(float(convergence_factor(design, gains, drives, PERIOD_S, ticks, segment_index=m)[0]) for m in moves)
    assert rho < 1.0 and design.factor[0] < 1.0
    window = [u.shape[0] for u in run.learned.torque]
    errors = [
        stacked(move_errors(log, plan, window, PERIOD_S, design.error_sources, design.drive, design.crossover_hz))
        for log in run.logs
    ]
    corrections = [stacked(c.torque) for c in (*run.corrections, run.learned)]
    du = [np.linalg.norm(b - a) for a, b in pairwise(corrections)]
    de = [np.linalg.norm(b - a) for a, b in pairwise(errors)]
    metrics = run.metrics()
    tool_max = [max(s.max_error_mm for s in m.steps if s.max_error_mm is not None) for m in metrics]
    norms = [np.linalg.norm(e) for e in errors]
    assert all(m.success for m in metrics)
    for k in range(len(du) - 1):  # the update after k + 1 earlier ones: a step β, a factor 1 − β (1 − ρ)
        assert du[k + 1] <= (1 - design.step(k + 1) * (1 - rho)) * du[k], (k, du, rho)
    # the error's change follows while it is above what does not repeat (stick-slip, encoder counts)
    for k in range(2):
        assert de[k + 1] <= 1.05 * rho * de[k], (k, de, rho)
    assert all(b < a for a, b in pairwise(norms)), norms
    floor = 0.0  # what learning cannot remove: for the link estimate, its own error (the friction at rest)
    if source == "link-estimate":
        last = run.logs[-1]
        estimate = link_estimate(last.q_measured, last.tau_commanded, robot.spec.drive, last.effort_limits, PERIOD_S)
        floor = float(np.linalg.norm(estimate - last.q))
    assert norms[-1] < 0.5 * norms[0] + floor, (norms, floor)
    # the link: the motor encoder sees part of it; the estimate, with Q passing the drive's swing, most
    assert tool_max[-1] < (0.85 if source == "motor" else 1 / 3) * tool_max[0], tool_max


@pytest.mark.parametrize("source", ["motor", "link-estimate"])
def test_a_random_torque_is_not_amplified_beyond_the_predicted_bound(joint, source):
    """A seeded random torque, a new draw each cycle (not repeatable), on top of the learned one: the error's
    departure from the undisturbed cycles stays within ‖P‖ (‖δu_k‖ + ‖d_k‖), ‖δu_k‖ ≤ Σ_j ρ^(k−1−j) ‖Q L P‖ ‖d_j‖
    (δu_{k+1} = Q (I − L P) δu_k − Q L P d_k on the nominal loop, P to what the error source measures), a bound
    that does not grow with the cycles."""
    robot, gains, drives, task = joint
    plan = one_link_plan(robot, RADIUS, [(0.8, 0.5, 0.1), (0.0, 0.5, 0.1)])
    learning = LearningConfig(cycles=3, error_source=source)
    design = design_learning(learning, gains, drives, PERIOD_S, drive=robot.spec.drive)
    window = [design.window_ticks(s, PERIOD_S) for s in plan.segments]
    alpha = velocity_filter_alpha(PERIOD_S)
    law = ComputedTorque(robot.plant, "link")
    feedforward = DriveFeedforward.from_datasheet(robot.spec.drive, robot.spec.velocity_limits, DRIVE_TERMS)
    config = realistic(friction_error=0.0)
    rng = np.random.default_rng(20261223)

    def draw():
        """Per move, white noise low-passed at 5 Hz (within Q's band, where learning could pick it up), 0.3 N·m RMS."""
        smooth = [zero_phase_filter(rng.normal(size=(rows, 1)), 5.0, PERIOD_S) for rows in window]
        return tuple(0.3 * x / np.std(x) for x in smooth)

    def cycles(disturbances):
        correction = LearnedCorrection.zero(plan, design, PERIOD_S)
        errors = []
        for d in disturbances:
            applied = tuple(u + x for u, x in zip(correction.torque, d, strict=True))
            log = simulate(plan, robot, task, law, gains, config, feedforward, torque_offsets=applied)
            errors.append(
                move_errors(log, plan, window, PERIOD_S, design.error_sources, design.drive, design.crossover_hz)
            )
            correction = update_correction(correction, log, plan, gains, design, PERIOD_S)
        return errors

    disturbances = [draw() for _ in range(learning.cycles)]
    quiet = cycles([tuple(np.zeros((rows, 1)) for rows in window)] * learning.cycles)
    disturbed = cycles(disturbances)
    for m, rows in enumerate(window):
        P = nominal_lifted_map(gains, 0, drives[0][0], PERIOD_S, alpha, rows, source)
        iteration = iteration_matrix(design, gains, 0, drives[0][0], PERIOD_S, alpha, rows)
        rho = np.linalg.norm(iteration, 2)
        # Q L P = Q − Q (I − L P)
        qlp = np.linalg.norm(zero_phase_filter(np.eye(rows), design.corner_hz[0], PERIOD_S) - iteration, 2)
        p_norm = np.linalg.norm(P, 2)
        sizes = [np.linalg.norm(d[m]) for d in disturbances]
        departures = [np.linalg.norm(x[m] - y[m]) for x, y in zip(disturbed, quiet, strict=True)]
        for k, departure in enumerate(departures):
            du_bound = sum(rho ** (k - 1 - j) * qlp * sizes[j] for j in range(k))
            assert departure <= p_norm * (du_bound + sizes[k]), (m, k, departures)
        assert max(departures) <= p_norm * max(sizes) * (1.0 + qlp / (1.0 - rho))


def test_learning_refuses_what_it_cannot_design(joint):
    robot, gains, drives, task = joint
    for bad in (
        LearningConfig(cycles=0),
        LearningConfig(gain=1.5),
        LearningConfig(corner_hz=600.0),
        LearningConfig(settle_window_s=-1.0),
        LearningConfig(error_source="tool"),
        LearningConfig(corner_per_move=1),
        LearningConfig(lead_ticks=0),
        LearningConfig(full_updates=0),
        LearningConfig(full_updates=True),
    ):
        with pytest.raises(ConfigError):
            bad.checked(PERIOD_S)
    plan = one_link_plan(robot, RADIUS, [(0.2, 0.2, 1.0)])
    law = IndependentJointPD(1)
    with pytest.raises(ConfigError, match="realistic"):
        simulate_cycles(plan, robot, task, law, gains, SimulationConfig(), None, LearningConfig(cycles=1), drives)
    with pytest.raises(ConfigError, match="does not converge"):  # a corner far above the servo's bandwidth
        simulate_cycles(
            plan, robot, task, law, gains, realistic(), None, LearningConfig(cycles=1, corner_hz=200.0), drives
        )
    with pytest.raises(ConfigError, match="torque_offsets"):
        simulate(plan, robot, task, law, gains, realistic(), torque_offsets=(np.zeros((3, 1)),))


def test_each_moves_link_inertias_are_those_of_its_own_configurations():
    """The per-move ranges a per-move corner is designed on: on the Stanford arm's assembly task, before the grasp
    (no part in the hand), each move's range holds the nominal plant's link-side M_jj at its start, middle and end
    configurations, and a fine move's (a few millimetres) spans under 2 % on every joint."""
    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    plan = plan_task(task, 4.0)
    nominal = truth_plant(robot, WorldConfig("realistic", model_error=0.0))
    context = nominal.plant.CreateDefaultContext()
    grasp = min(e.t_start_s for e in plan.events if e.kind == "grasp")
    ranges = segment_link_inertias(robot, plan, task)
    checked = 0
    for segment, (low, high) in zip(plan.segments, ranges, strict=True):
        if segment.t_end_s > grasp:
            continue
        for t in (segment.t_start_s, segment.t_start_s + 0.5 * segment.duration_s, segment.t_end_s):
            nominal.plant.SetPositions(context, nominal.instance, segment.q(np.array([t]))[0])
            diagonal = np.diag(nominal.plant.CalcMassMatrix(context))
            assert np.all(low <= diagonal * (1 + 1e-9)) and np.all(diagonal <= high * (1 + 1e-9)), (segment.name, t)
        if isinstance(segment, FineSegment):
            assert np.all(high <= 1.02 * low), (segment.name, low, high)
        checked += 1
    assert checked >= 3


def test_the_link_estimate_design_converges_on_every_moves_whole_window():
    """The design ``run --learn-from link-estimate`` uses on the Stanford arm's assembly task at speed 4 (per-move
    corners, an 8-tick lead): on every move and joint, ρ = ‖Q (I − L P)‖₂ over the move's whole window, on the
    drives that move was designed on, is below 1, the monotone-convergence condition; the frequency-domain factor
    alone allowed corners of 220 Hz on the wrists, where ρ over the window was 1.6."""
    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    request = RunRequest(task.name, 4.0, controllers=("csm+ilc",), cycles=2, learn_from="link-estimate")
    request = request.validated().for_robot(robot)
    plan = plan_task(task, request.speed)
    world = analyse_task_world(robot, request.world_config(robot), plan, task, request.period_s)
    nominal = nominal_inertia(robot)
    table = load_or_build(robot, table_request(request, robot))
    servo = servo_settings(request, robot, table, nominal, world, task).controllers["csm+ilc"]
    gains = ServoGains.from_rule(servo.bandwidth_rad_s, request.damping, nominal, robot.spec.effort_limits)
    drives = drive_variants(robot, world)
    design = design_learning(
        learning_config(request),
        gains,
        drives,
        request.period_s,
        drive=robot.spec.drive,
        segment_drives=move_drives(drives, robot, plan, task),
    )
    assert len(design.segment_drives) == len(plan.segments)
    for m, segment in enumerate(plan.segments):
        ticks = design.window_ticks(segment, request.period_s)
        rho = convergence_factor(design, gains, design.segment_drives[m], request.period_s, ticks, segment_index=m)
        assert np.all(rho < 1.0), (m, rho, design.segment_corner_hz[m])
        assert np.all(design.segment_factor[m] <= FACTOR_LIMIT + 1e-9), (m, design.segment_factor[m])
