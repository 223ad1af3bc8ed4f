"""Rerun recordings: written atomically, read back with rerun.chunk.RrdReader, contents equal to the run's.

One small run (assembly_task at speed 2, computed-torque and pd, a 4-level table) is simulated once per
module and recorded; the tests read the file back and compare entity by entity. No viewer is spawned: the
"live viewer" case uses an in-process Rerun gRPC server (``serve_grpc``).
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import uuid
from pathlib import Path

os.environ.setdefault("CI", "true")  # no analytics from Rerun

import numpy as np
import pytest
import rerun as rr
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RotationMatrix

from csm_pipeline.errors import ConfigError, OutputPathError
from csm_pipeline.experiment import RunRequest, run_experiment
from csm_pipeline.recording import (
    RECORDING_FILE,
    SPEED_TIMELINE,
    RecordingError,
    open_recording,
    read_recording,
    record_run,
    record_sweep,
    speed_prefix,
)
from csm_pipeline.recording.scene import KinematicChain, RobotScene, quaternions_xyzw
from csm_pipeline.robots import load_robot
from csm_pipeline.tasks import load_task

CONTROLLERS = ("computed-torque", "pd")


@pytest.fixture(scope="module", autouse=True)
def strict_rerun():
    """Rerun logs its own errors as warnings by default; make them fail the tests."""
    previous = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(previous)


@pytest.fixture(scope="module")
def outcome():
    return run_experiment(RunRequest("assembly_task", 2.0, controllers=CONTROLLERS, levels=4))


@pytest.fixture(scope="module")
def recorded(outcome, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    warnings: list[str] = []
    path = record_run(outcome, run_dir / RECORDING_FILE, warn=warnings.append)
    return path, read_recording(path), warnings


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_file_is_complete_and_alone(recorded):
    path, contents, warnings = recorded
    assert path.name == RECORDING_FILE and path.is_file()
    assert sorted(p.name for p in path.parent.iterdir()) == [RECORDING_FILE]  # no temporary file left
    assert warnings == []
    assert contents.application_id == "csm-pipeline"


def test_blueprint_is_stored(recorded):
    _, contents, _ = recorded
    assert contents.blueprints == 1
    by_name = {view["name"]: view for view in contents.views}
    for name in CONTROLLERS:
        assert by_name[f"3D: {name}"]["kind"] == "3D"
        assert by_name[f"joint error: {name}"]["kind"] == "TimeSeries"
        assert by_name[f"{name}: joint1 torque"]["origin"] == f"/controllers/{name}/torque/joint1"
    assert by_name["tool-point error (mm)"]["kind"] == "TimeSeries"
    assert by_name["cycle time (s, x) vs fine max error (mm, y)"]["kind"] == "2D"


def test_joint_series_equal_the_log(recorded, outcome):
    _, contents, _ = recorded
    for name in CONTROLLERS:
        log = outcome.logs[name]
        for j, joint in enumerate(("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")):
            base = f"/controllers/{name}/joints/{joint}"
            for leaf, expected in (("q_actual", log.q[:, j]), ("q_desired", log.q_d[:, j]),
                                   ("error", log.q[:, j] - log.q_d[:, j])):
                t, values = contents.scalars(f"{base}/{leaf}")
                assert t.shape == log.t.shape, (base, leaf)
                np.testing.assert_allclose(t, log.t, rtol=0, atol=1e-9)
                np.testing.assert_array_equal(values, expected)


def test_tool_error_torques_limits_and_cell(recorded, outcome):
    _, contents, _ = recorded
    for name in CONTROLLERS:
        log = outcome.logs[name]
        base = f"/controllers/{name}"
        t, error = contents.scalars(f"{base}/tool_error_mm")
        assert error.shape == log.t.shape
        expected = 1e3 * np.linalg.norm(log.tool_points["actual"] - log.tool_points["desired"], axis=1)
        np.testing.assert_allclose(error, expected, rtol=1e-12, atol=1e-12)
        for j in range(6):
            _, applied = contents.scalars(f"{base}/torque/joint{j + 1}/applied")
            _, commanded = contents.scalars(f"{base}/torque/joint{j + 1}/commanded")
            np.testing.assert_array_equal(applied, log.tau[:, j])
            np.testing.assert_array_equal(commanded, log.tau_commanded[:, j])
            t_limit, upper = contents.scalars(f"{base}/torque/joint{j + 1}/limit_upper")
            _, lower = contents.scalars(f"{base}/torque/joint{j + 1}/limit_lower")
            np.testing.assert_allclose(t_limit, log.t[[0, -1]], atol=1e-9)
            np.testing.assert_array_equal(upper, [log.effort_limits[j]] * 2)
            np.testing.assert_array_equal(lower, [-log.effort_limits[j]] * 2)
        assert f"{base}/cell" not in contents.entities  # neither controller uses the table


def test_steps_and_metrics(recorded, outcome):
    _, contents, _ = recorded
    for name in CONTROLLERS:
        log = outcome.logs[name]
        t, texts = contents.component(f"/controllers/{name}/steps", "TextLog:text")
        moves = sum(step.kind in ("gross", "fine") for step in log.steps)
        assert len(texts) == 3 * moves + (len(log.steps) - moves) + (log.failure is not None)
        assert texts[0][0].startswith("step 0 gross 'to pre-grasp': start")
        insert = next(step for step in log.steps if step.name == "insert")
        hits = [k for k, text in enumerate(texts) if text[0].startswith(f"step {insert.step_index} fine 'insert': start")]
        assert len(hits) == 1 and t[hits[0]] == pytest.approx(insert.t_start_s, abs=1e-9)
        document = contents.static[f"/controllers/{name}/metrics"]["TextDocument:text"][0]
        assert f"| cycle_time_s | {outcome.results['controllers'][name]['cycle_time_s']:.4g} |" in document
    world = contents.static["/about_world"]["TextDocument:text"][0]
    assert "world: **realistic**, model error 0.1 (seed 0)" in world and "pd-max per joint" in world


def test_robot_transforms_are_the_forward_kinematics(recorded, outcome):
    _, contents, _ = recorded
    robot = load_robot("stanford_arm")
    plant, context = robot.plant, robot.plant.CreateDefaultContext()
    log = outcome.logs["pd"]
    for body in ("link1", "link3", "link6"):
        entity = f"/world/pd/robot/{body}"
        t, translations = contents.component(entity, "Transform3D:translation")
        _, quaternions = contents.component(entity, "Transform3D:quaternion")
        assert len(t) == log.t.size
        for k in (0, log.t.size // 3, log.t.size - 1):
            plant.SetPositions(context, log.q[k])
            X = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(body))
            np.testing.assert_allclose(translations[k][0], X.translation(), atol=1e-6)
            w, x, y, z = X.rotation().ToQuaternion().wxyz()
            quaternion = np.array(quaternions[k][0])
            assert abs(abs(quaternion @ np.array([x, y, z, w])) - 1.0) < 1e-6
    visuals = [e for e in contents.entities if e.startswith("/world/pd/robot/") and "/visual_" in e]
    assert len(visuals) == 17  # the Stanford arm's boxes and cylinders
    assert "Boxes3D:half_sizes" in contents.static["/world/pd/robot/base_link/visual_0"]
    strip = contents.static["/world/pd/tool_path/actual"]["LineStrips3D:strips"][0]
    np.testing.assert_allclose(np.array(strip), log.tool_points["actual"], atol=1e-6)


def test_part_follows_the_tool_and_fixture_sits_at_the_place_target(recorded, outcome):
    _, contents, _ = recorded
    task = load_task("assembly_task")
    log = outcome.logs["computed-torque"]
    t, translations = contents.component("/world/computed-torque/part", "Transform3D:translation")
    grasp = next(s for s in log.steps if s.kind == "grasp")
    release = next(s for s in log.steps if s.kind == "release")
    assert t[0] == 0.0 and t[1] == pytest.approx(grasp.t_start_s, abs=1e-9)
    assert t[-1] == pytest.approx(release.t_start_s, abs=1e-9)
    # Tool axis points down (rpy 180, 0, 180): the part's centre is p_TP[2] = 40 mm below the tool point.
    k = int(np.searchsorted(log.t, t[len(t) // 2] - 1e-9))
    expected = log.tool_points["actual"][k] + np.array([0.0, 0.0, -task.part.p_TP[2]])
    np.testing.assert_allclose(translations[len(t) // 2][0], expected, atol=2e-3)
    assert "Cylinders3D:radii" in contents.static["/world/computed-torque/part"]
    fixture = contents.static["/world/fixture"]
    insert = next(s for s in log.steps if s.name == "insert")
    np.testing.assert_allclose(fixture["Transform3D:translation"][0],
                               insert.p_target_W + np.array([0.0, 0.0, -task.part.p_TP[2]]), atol=1e-5)
    assert len(fixture["Boxes3D:half_sizes"]) == 5


def test_summary(recorded, outcome):
    _, contents, _ = recorded
    for name in CONTROLLERS:
        metrics = outcome.results["controllers"][name]
        speeds, cycle = contents.scalars(f"/summary/{name}/cycle_time_s", timeline=SPEED_TIMELINE)
        assert speeds.tolist() == [200] and cycle.tolist() == [metrics["cycle_time_s"]]
        points = contents.static[f"/summary/cycle_vs_precision/{name}"]["Points2D:positions"]
        np.testing.assert_allclose(points, [[metrics["cycle_time_s"], metrics["fine_max_error_mm"]]], rtol=1e-6)
    table = contents.static["/summary/table"]["TextDocument:text"][0]
    for name in CONTROLLERS:
        metrics = outcome.results["controllers"][name]
        assert f"| 2 | {name} | {'yes' if metrics['success'] else 'no'} | {metrics['cycle_time_s']:.4g} |" in table


def test_sweep_puts_each_speed_under_its_prefix(outcome, tmp_path):
    """Two speeds (the second a relabelled copy of the first, with halved cycle times) in one recording."""
    faster = dict(outcome.results, speed=3.0, controllers={
        name: dict(m, cycle_time_s=m["cycle_time_s"] / 2) for name, m in outcome.results["controllers"].items()})
    logs = {(speed, name): log for speed in (2.0, 3.0) for name, log in outcome.logs.items()}
    path = record_sweep([outcome.results, faster], logs, tmp_path / RECORDING_FILE, warn=pytest.fail)
    contents = read_recording(path)
    log = outcome.logs["pd"]
    for speed in ("2", "3"):
        _, q = contents.scalars(f"/speed_{speed}/controllers/pd/joints/joint2/q_actual")
        np.testing.assert_array_equal(q, log.q[:, 1])
        assert f"/speed_{speed}/world/pd/robot/link2" in contents.entities
    assert not any(e.startswith("/controllers") for e in contents.entities)
    speeds, cycle = contents.scalars("/summary/pd/cycle_time_s", timeline=SPEED_TIMELINE)
    assert speeds.tolist() == [200, 300]
    assert cycle[1] == pytest.approx(cycle[0] / 2)
    assert len(contents.static["/summary/cycle_vs_precision/pd"]["Points2D:positions"]) == 2
    assert sum(view["origin"] == "/speed_3/world" for view in contents.views) == len(CONTROLLERS)


def test_a_speed_is_recorded_once(outcome, tmp_path):
    with open_recording(tmp_path / RECORDING_FILE, warn=pytest.fail) as recording:
        recording.log_outcome(outcome, sweep=True)
        with pytest.raises(ValueError, match="already recorded"):
            recording.log_outcome(outcome, sweep=True)
    assert speed_prefix(2.0) + "/controllers/pd/tool_error_mm" in read_recording(tmp_path / RECORDING_FILE).entities


def test_unreachable_viewer_gives_one_warning_and_the_file(outcome, tmp_path, capfd):
    warnings: list[str] = []
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    path = record_run(outcome, tmp_path / RECORDING_FILE, connect_url=url, warn=warnings.append)
    assert len(warnings) == 1 and url in warnings[0]
    assert "grpc" not in capfd.readouterr().err.lower()  # Rerun's own retry loop never started
    contents = read_recording(path)
    assert "/controllers/pd/tool_error_mm" in contents.entities


def test_reachable_viewer_gets_the_stream_and_the_file_is_written(outcome, tmp_path):
    server = rr.RecordingStream("test-server", recording_id=uuid.uuid4())
    url = server.serve_grpc(grpc_port=free_port())
    try:
        warnings: list[str] = []
        with open_recording(tmp_path / RECORDING_FILE, connect_url=url, warn=warnings.append) as recording:
            assert recording.viewer_urls == [url]
            recording.log_outcome(outcome)
        assert warnings == []
        assert "/world/pd/robot/link1" in read_recording(tmp_path / RECORDING_FILE).entities
    finally:
        server.disconnect()


@pytest.fixture
def silent_server():
    """A loopback server that accepts TCP connections and never answers (a stalled or foreign service)."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                connection, _ = listener.accept()
            except OSError:  # the listener was closed
                return
            held.append(connection)

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield listener.getsockname()[1]
    stop.set()
    listener.close()
    for connection in held:
        connection.close()


def test_a_server_that_takes_the_connection_but_never_answers_gets_one_warning_and_the_file(
        outcome, tmp_path, silent_server, capfd):
    url = f"rerun+http://127.0.0.1:{silent_server}/proxy"  # a stalled or foreign service: Rerun's sink would block
    warnings: list[str] = []
    path = record_run(outcome, tmp_path / RECORDING_FILE, connect_url=url, warn=warnings.append)
    assert len(warnings) == 1 and url in warnings[0] and "did not answer" in warnings[0]
    assert "grpc" not in capfd.readouterr().err.lower()
    assert "/controllers/pd/tool_error_mm" in read_recording(path).entities
    assert sorted(p.name for p in tmp_path.iterdir()) == [RECORDING_FILE]


def test_spawn_without_display_warns_once(tmp_path, monkeypatch):
    if not sys.platform.startswith("linux"):
        pytest.skip("display detection is for Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    warnings: list[str] = []
    with open_recording(tmp_path / RECORDING_FILE, spawn=True, warn=warnings.append) as recording:
        recording.log_logs({}, robot=load_robot("stanford_arm"), task=load_task("assembly_task"), speed=1.0)
    assert len(warnings) == 1 and "no display" in warnings[0]
    assert read_recording(tmp_path / RECORDING_FILE).blueprints == 1


def test_bad_viewer_url_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="connect_url"):
        open_recording(tmp_path / RECORDING_FILE, connect_url="http://127.0.0.1:9876")
    assert list(tmp_path.iterdir()) == []


def test_a_directory_in_the_way_is_an_output_path_error_and_leaves_no_temporary_file(outcome, tmp_path):
    (tmp_path / RECORDING_FILE).mkdir()
    with pytest.raises(OutputPathError, match="cannot write the recording"):
        record_run(outcome, tmp_path / RECORDING_FILE)
    assert [p.name for p in tmp_path.iterdir()] == [RECORDING_FILE] and (tmp_path / RECORDING_FILE).is_dir()


def test_exception_leaves_no_file(outcome, tmp_path):
    with pytest.raises(RuntimeError, match="boom"), open_recording(tmp_path / RECORDING_FILE) as recording:
        recording.log_outcome(outcome)
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_disabled_recording_writes_nothing(outcome, tmp_path):
    with open_recording(tmp_path / RECORDING_FILE, enabled=False) as recording:
        recording.log_outcome(outcome)
    assert recording.result is None and list(tmp_path.iterdir()) == []


def test_reader_rejects_garbage_truncated_and_missing(recorded, tmp_path):
    path, _, _ = recorded
    data = path.read_bytes()
    cases = {
        "garbage.rrd": b"this is not a rerun recording " * 100,
        "empty.rrd": b"",
        "half.rrd": data[: len(data) // 2],
        "no-footer.rrd": data[:-16],
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(RecordingError):
            read_recording(tmp_path / name)
    with pytest.raises(RecordingError):
        read_recording(tmp_path / "missing.rrd")


def test_vectorised_forward_kinematics_matches_drake(rng):
    for name in ("stanford_arm", "ur5"):
        robot = load_robot(name)
        plant, context = robot.plant, robot.plant.CreateDefaultContext()
        chain = KinematicChain(plant)
        q = np.array([[rng.uniform(j.position_lower, j.position_upper) for j in robot.spec.joints] for _ in range(5)])
        poses = chain.poses(q)
        for k in range(q.shape[0]):
            plant.SetPositions(context, q[k])
            for index in plant.GetBodyIndices(robot.model_instance):
                expected = plant.EvalBodyPoseInWorld(context, plant.get_body(index)).GetAsMatrix34()
                np.testing.assert_allclose(poses[index][k], expected, atol=1e-12)
        assert RobotScene(robot, warn=pytest.fail).moving  # UR5: the .dae visuals fall back to the STL files


def test_quaternions_match_drake(rng):
    rotations = [RotationMatrix.MakeXRotation(np.pi), RotationMatrix.MakeYRotation(np.pi),
                 RotationMatrix.MakeZRotation(np.pi), RotationMatrix.MakeZRotation(-np.pi / 2), RotationMatrix()]
    for _ in range(50):
        axis = rng.normal(size=3)
        rotations.append(RotationMatrix(AngleAxis(rng.uniform(-np.pi, np.pi), axis / np.linalg.norm(axis))))
    ours = quaternions_xyzw(np.array([R.matrix() for R in rotations]))
    for R, q in zip(rotations, ours, strict=True):
        w, x, y, z = R.ToQuaternion().wxyz()
        assert abs(abs(q @ np.array([x, y, z, w])) - 1.0) < 1e-12
        assert q[3] >= 0


def test_recording_module_is_the_only_rerun_importer():
    root = Path(__file__).resolve().parents[1] / "csm_pipeline"
    importers = {p.relative_to(root).parts[0] for p in root.rglob("*.py")
                 if "import rerun" in p.read_text() or "from rerun" in p.read_text()}
    assert importers <= {"recording"}, importers


def test_outcome_shape_is_what_log_run_reads(outcome):
    """log_run reads results["request"]["task"], results["speed"], results["controllers"] and the logs."""
    assert outcome.results["request"]["task"] == "assembly_task" and outcome.results["speed"] == 2.0
    assert set(outcome.logs) == set(CONTROLLERS) == set(outcome.results["controllers"])
