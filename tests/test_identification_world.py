"""Identification in closed loop on the realistic world (a one-joint arm, short runs), and the command's errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.errors import InfeasibleMotionError, OutputPathError
from csm_pipeline.execution.max_servo import max_servo
from csm_pipeline.identification import IdentifyRequest, identify_robot
from csm_pipeline.identification.closed_loop import Telemetry, run_excitation
from csm_pipeline.identification.estimation import (
    base_parameters,
    random_states,
    weighted_least_squares,
)
from csm_pipeline.identification.excitation import design_excitation
from csm_pipeline.identification.identify import check_excitation_run
from csm_pipeline.identification.measurement import measure
from csm_pipeline.identification.regressor import Regressor, drake_parameters
from csm_pipeline.reports.identification import identify_documents
from csm_pipeline.robots import load_robot
from csm_pipeline.world import WorldConfig
from csm_pipeline.world.truth import truth_plant

PENDULUM = Path(__file__).parent / "data" / "pendulum" / "robot.yaml"


def test_one_joint_friction_recovered_within_two_percent():
    """The realistic world with its friction 30 % off the datasheet and no other error: viscous and Coulomb
    friction identified from the motor encoder and the applied torque, against the world's own."""
    robot = load_robot(PENDULUM)
    spec = robot.spec
    world = WorldConfig("realistic", model_error=0.0, seed=4, friction_error=0.3)
    regressor = Regressor(robot)
    base = base_parameters(
        regressor(*random_states(spec.position_lower, spec.position_upper)).reshape(-1, regressor.num_parameters),
        regressor.parameter_names,
    )
    datasheet = drake_parameters(
        robot.plant,
        robot.plant.CreateDefaultContext(),
        robot.model_instance,
        spec.armature,
        spec.drive.viscous_friction,
        spec.drive.coulomb_friction,
    )
    period_s, harmonics = 2.0, 3
    design = design_excitation(spec, regressor, base, datasheet, harmonics, period_s, optimise=False)
    servo = max_servo(robot, "realistic", 1e-3, design.excitation.sample(np.linspace(0.0, 2 * period_s, 200))[0])
    telemetry = run_excitation(
        robot, world, design.excitation, 2, servo.gains, 1e-3, (servo.inertia_min, servo.inertia_max)
    )
    measured = measure(telemetry, regressor, period_s, harmonics, 1e-3, delayed=True)
    estimate = weighted_least_squares(base.regressor(measured.Y), measured.tau)
    identified = dict(zip(base.names, estimate.beta, strict=True))
    drive = truth_plant(robot, world).drive
    assert abs(drive.viscous_friction[0] / spec.drive.viscous_friction[0] - 1) > 0.05  # the world is not the datasheet
    np.testing.assert_allclose(identified["joint1.viscous"], drive.viscous_friction[0], rtol=0.02)
    np.testing.assert_allclose(identified["joint1.coulomb"], drive.coulomb_friction[0], rtol=0.02)


def test_identify_with_a_bad_option_is_a_one_line_error(tmp_path):
    for args, fragment in ((["--model-error", "0.7"], "--model-error"), (["--world", "moon"], "--world")):
        assert_usage_error(run_cli("identify", "stanford_arm", "--out", str(tmp_path / "out"), *args), fragment)
    assert not (tmp_path / "out").exists()


def test_an_excitation_that_leaves_the_limits_is_refused():
    robot = load_robot(PENDULUM)
    t = np.arange(5) * 1e-3
    inside = np.zeros((5, 1))
    beyond = inside.copy()
    beyond[3, 0] = robot.spec.position_upper[0] + 0.01
    for q, tau, words in ((beyond, inside, "position limits"), (inside, inside + 61.0, "saturated")):
        with pytest.raises(InfeasibleMotionError, match=words):
            check_excitation_run(Telemetry(t, q, tau, tau, q, 1e-3), robot, "excitation")


def test_identify_robot_writes_a_robot_that_loads(tmp_path):
    """The whole command on a short excitation: its files, and a robot folder that loads with the identified
    friction and the world it was identified on."""
    request = IdentifyRequest(
        str(PENDULUM),
        model_error=0.0,
        friction_error=0.3,
        seed=4,
        harmonics=2,
        period_s=1.0,
        periods=1,
        validation_periods=1,
        optimise=False,
    )
    identify_robot(request, tmp_path / "out", documents=identify_documents)
    for name in ("identify.json", "identify.md", "identify_torque.png", "robot/robot.yaml"):
        assert (tmp_path / "out" / name).is_file(), name
    summary = json.loads((tmp_path / "out" / "identify.json").read_text())
    assert summary["world"] == {"profile": "realistic", "model_error": 0.0, "friction_error": 0.3, "seed": 4}
    identified = load_robot(tmp_path / "out" / "robot" / "robot.yaml")
    assert "realistic world" in identified.spec.source and "seed 4" in identified.spec.source
    np.testing.assert_allclose(
        identified.spec.drive.viscous_friction, list(summary["friction"]["viscous"]["identified"].values()), rtol=1e-12
    )
    assert summary["error_ratio"] < 1.0
    with pytest.raises(OutputPathError):  # never over a previous identification
        identify_robot(request, tmp_path / "out")
