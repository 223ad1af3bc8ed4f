"""Rerun recordings: written atomically, read back with rerun.chunk.RrdReader, contents equal to the run's.

One small run (assembly_task at speed 2, computed-torque and pd, a 4-level table) is simulated once per
module and recorded; the tests read the file back and compare entity by entity. The "live viewer" case uses an
in-process Rerun gRPC server (``serve_grpc``); one test opens the recording in the real viewer, run headless
(software Vulkan) on a loopback port and stopped by its pid: it skips, with the reason, where the viewer cannot
start, unless ``CSM_PIPELINE_REQUIRE_VIEWER=1`` (``.ci/run``) makes that a failure.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import sys
import threading
import time
import uuid
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("CI", "true")  # no analytics from Rerun

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RotationMatrix

from csm_pipeline.errors import ConfigError, OutputPathError
from csm_pipeline.execution.simulate import StepRecord
from csm_pipeline.recording import (
    ALIGNED_TIMELINE,
    RECORDING_FILE,
    TIMELINE,
    RecordingError,
    open_recording,
    read_recording,
    record_run,
    record_sweep,
    speed_prefix,
)
from csm_pipeline.recording.alignment import aligned_step_starts, aligned_time_in_step, aligned_times
from csm_pipeline.recording.run import PATH_RATE_HZ, PLAN_TOLERANCE, SCENE_RATE_HZ, held_values, scene_ticks
from csm_pipeline.recording.scene import KinematicChain, RobotScene, quaternions_xyzw
from csm_pipeline.robots import load_robot
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.run import run_experiment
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


JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
FLOAT32_EPS = float(np.finfo(np.float32).eps)  # the joint positions and torque ratios are stored in single precision


def test_blueprint_has_few_large_views_and_collapsed_panels(recorded):
    _, contents, _ = recorded
    assert contents.blueprints == 1
    kinds = sorted(view["kind"] for view in contents.views)
    assert kinds == ["2D", "3D", "TextDocument", "TimeSeries", "TimeSeries"] and len(kinds) <= 8
    by_kind = {view["kind"]: view for view in contents.views}
    assert by_kind["3D"]["origin"] == "/world" and by_kind["2D"]["origin"] == "/summary/cycle_vs_precision"


def _ticks(contents, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """A 1 kHz series on aligned_time without its NaN rows (the breaks where a controller waits)."""
    t, values = contents.scalars(entity, timeline=ALIGNED_TIMELINE)
    real = ~np.isnan(values) if values.ndim == 1 else ~np.all(np.isnan(values), axis=1)
    return t[real], values[real]


def _aligned(outcome, name: str) -> np.ndarray:
    log = outcome.logs[name]
    return aligned_times(log.t, log.steps, aligned_step_starts(outcome.logs))


def test_joint_series_are_one_entity_per_quantity_with_a_series_per_joint(recorded, outcome):
    _, contents, _ = recorded
    t_d, q_d = contents.scalars("/plan/q_desired", timeline=ALIGNED_TIMELINE)  # the setpoints, once per run
    assert q_d.shape[1] == 6 and t_d.size < 0.9 * max(log.t.size for log in outcome.logs.values())  # at changes
    for name in CONTROLLERS:
        log = outcome.logs[name]
        base = f"/controllers/{name}"
        t, q = _ticks(contents, f"{base}/q_actual")
        np.testing.assert_allclose(t, _aligned(outcome, name), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(q, log.q.astype(np.float32))  # (ticks, 6): one series per joint, float32
        # holding each plan row gives this controller's setpoint at every tick
        np.testing.assert_allclose(held_values(t_d, q_d, t), log.q_d, rtol=0, atol=PLAN_TOLERANCE)
        assert (
            f"{base}/q_desired" not in contents.entities
            and f"/world/{name}/tool_point/desired" not in contents.entities
        )
        assert contents.static[f"{base}/q_actual"]["SeriesLines:names"] == [f"{name} {j} actual" for j in JOINTS]
    for quantity, width in (
        ("q_actual", pa.float32()),
        ("effort_ratio", pa.float32()),
        ("tool_error_mm", pa.float64()),
    ):
        for batch in contents.temporal[f"/controllers/pd/{quantity}"]:  # the study's precision in double
            assert batch.schema.field("Scalars:scalars").type == pa.list_(width), (quantity, batch.schema)
    per_joint = [e for e in contents.entities if "/joint" in e.split("/controllers/")[-1]]
    assert per_joint == [] and not any(e.endswith("/error") for e in contents.entities)  # no derived duplicate


def test_tool_error_and_torque_ratio(recorded, outcome):
    _, contents, _ = recorded
    limits = contents.static["/limits/effort"]
    assert limits["joint"] == list(JOINTS)
    waits = 0
    for name in CONTROLLERS:
        log = outcome.logs[name]
        base = f"/controllers/{name}"
        t, error = _ticks(contents, f"{base}/tool_error_mm")
        np.testing.assert_allclose(t, _aligned(outcome, name), atol=1e-9)
        expected = 1e3 * np.linalg.norm(log.tool_points["actual"] - log.tool_points["desired"], axis=1)
        np.testing.assert_allclose(error, expected, rtol=1e-12, atol=1e-12)
        t, ratio = _ticks(contents, f"{base}/effort_ratio")
        assert ratio.shape == log.tau.shape
        np.testing.assert_array_equal(ratio, (log.tau_commanded / np.array(limits["effort_limit"])).astype(np.float32))
        np.testing.assert_allclose(np.clip(ratio, -1, 1) * log.effort_limits, log.tau, rtol=FLOAT32_EPS, atol=1e-12)
        # the ticks, plus NaN rows where this controller waits for a slower one (the slowest never waits)
        t_aligned, aligned_error = contents.scalars(f"{base}/tool_error_mm", timeline=ALIGNED_TIMELINE)
        assert np.all(np.diff(t_aligned) > 0)
        waits += int(np.isnan(aligned_error).sum())
        assert contents.scalars(f"{base}/tool_error_mm", timeline=TIMELINE)[0].size == 0  # on aligned_time only
        assert f"{base}/cell" not in contents.entities  # neither controller uses the table
    assert waits > 0  # the faster controller waits at the steps where the slower one settles longer
    _, bounds = contents.scalars("/limits/effort_ratio", timeline=ALIGNED_TIMELINE)
    np.testing.assert_array_equal(bounds, [[1.0, -1.0], [1.0, -1.0]])


def test_aligned_time_starts_every_step_together_and_the_band_follows_the_steps(recorded, outcome):
    _, contents, _ = recorded
    starts = {}
    for name in CONTROLLERS:
        t, texts = contents.component(f"/controllers/{name}/steps", "TextLog:text", timeline=ALIGNED_TIMELINE)
        starts[name] = {text[0].split(":")[0]: at for at, text in zip(t, texts, strict=True) if ": start" in text[0]}
    assert starts[CONTROLLERS[0]] and starts[CONTROLLERS[0]] == starts[CONTROLLERS[1]]
    log = outcome.logs["pd"]
    insert = next(step for step in log.steps if step.name == "insert")
    t_band, band = contents.scalars("/steps/tolerance_mm", timeline=ALIGNED_TIMELINE)
    at = starts["pd"][f"step {insert.step_index} fine 'insert'"]
    inside = (t_band > at) & (t_band < at + insert.t_move_end_s - insert.t_start_s)
    assert band[np.flatnonzero(inside)[0]] == insert.tolerance_mm
    assert band[np.argmin(np.abs(t_band - at))] == 0.0  # the drop that marks the boundary


def test_scene_is_logged_at_the_scene_rate(recorded, outcome):
    _, contents, _ = recorded
    log = outcome.logs["pd"]
    t, _ = contents.component("/world/pd/robot/link2", "Transform3D:translation", timeline=ALIGNED_TIMELINE)
    ticks = scene_ticks(log.t, SCENE_RATE_HZ)
    np.testing.assert_allclose(np.diff(log.t[ticks])[:-1], round(1e3 / SCENE_RATE_HZ) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(t, _aligned(outcome, "pd")[ticks], atol=1e-9)
    t_point, _ = contents.component("/world/pd/tool_point/actual", "Points3D:positions", timeline=ALIGNED_TIMELINE)
    assert t_point.size == t.size
    t_plan, points = contents.component("/world/plan/tool_point", "Points3D:positions", timeline=ALIGNED_TIMELINE)
    k = np.searchsorted(_aligned(outcome, "pd"), t_plan[len(t_plan) // 2] - 1e-9)  # pd's tick at that instant
    np.testing.assert_allclose(points[len(t_plan) // 2][0], log.tool_points["desired"][k], atol=1e-6)
    strip = contents.static["/world/plan/tool_path"]["LineStrips3D:strips"][0]
    assert len(strip) > 0.9 * log.t[-1] * PATH_RATE_HZ  # the static paths keep 100 Hz points


def test_sim_time_of_every_row_follows_from_the_step_log(recorded, outcome):
    """The 1 kHz series are on aligned_time only; the step log (on both timelines) gives their simulation time."""
    _, contents, _ = recorded
    for name in CONTROLLERS:
        t_sim, texts = contents.component(f"/controllers/{name}/steps", "TextLog:text", timeline=TIMELINE)
        t_aligned, texts_aligned = contents.component(
            f"/controllers/{name}/steps", "TextLog:text", timeline=ALIGNED_TIMELINE
        )
        assert texts == texts_aligned
        start = np.array(
            [re.match(r"step \d+ \S+ '[^']*': (start |\d+\.\d+ s$)", text[0]) is not None for text in texts]
        )  # each step's first entry, at its start
        assert start.sum() == len(outcome.logs[name].steps)
        a, offset = t_aligned[start], t_aligned[start] - t_sim[start]
        rows, _ = _ticks(contents, f"/controllers/{name}/q_actual")
        step = np.clip(np.searchsorted(a, rows + 1e-9, side="right") - 1, 0, None)
        np.testing.assert_allclose(rows - offset[step], outcome.logs[name].t, atol=1e-9)


def test_a_controller_told_something_else_keeps_its_own_setpoints(outcome, tmp_path):
    logs = dict(outcome.logs)
    logs["pd"] = replace(logs["pd"], q_d=logs["pd"].q_d + np.array([0, 0, 1e-6, 0, 0, 0]))
    with open_recording(tmp_path / RECORDING_FILE, warn=pytest.fail) as recording:
        recording.log_logs(logs, robot=load_robot("stanford_arm"), task=load_task("assembly_task"), speed=2.0)
    contents = read_recording(tmp_path / RECORDING_FILE)
    assert "/controllers/pd/q_desired" in contents.entities and "/world/pd/tool_point/desired" in contents.entities
    for name in CONTROLLERS:  # whichever way each is stored, every controller's setpoints are in the file
        own = f"/controllers/{name}/q_desired"
        t, q_d = contents.scalars(own if own in contents.entities else "/plan/q_desired", timeline=ALIGNED_TIMELINE)
        np.testing.assert_allclose(
            held_values(t, q_d, _aligned(outcome, name)), logs[name].q_d, rtol=0, atol=PLAN_TOLERANCE
        )


def test_steps_and_metrics(recorded, outcome):
    _, contents, _ = recorded
    for name in CONTROLLERS:
        log = outcome.logs[name]
        t, texts = contents.component(f"/controllers/{name}/steps", "TextLog:text", timeline=TIMELINE)
        moves = sum(step.kind in ("gross", "fine") for step in log.steps)
        assert len(texts) == 3 * moves + (len(log.steps) - moves) + (log.failure is not None)
        assert texts[0][0].startswith("step 0 gross 'to pre-grasp': start")
        insert = next(step for step in log.steps if step.name == "insert")
        hits = [
            k for k, text in enumerate(texts) if text[0].startswith(f"step {insert.step_index} fine 'insert': start")
        ]
        assert len(hits) == 1 and t[hits[0]] == pytest.approx(insert.t_start_s, abs=1e-9)
        document = contents.static[f"/controllers/{name}/metrics"]["TextDocument:text"][0]
        assert f"| cycle_time_s | {outcome.result.controllers[name].cycle_time_s:.4g} |" in document
        assert f"| {insert.step_index} | fine | insert |" in document  # its per-step table
    world = contents.static["/about_world"]["TextDocument:text"][0]
    assert "world: **realistic**, model error 0.1 (seed 0)" in world and "bandwidth max" in world


def test_robot_transforms_are_the_forward_kinematics(recorded, outcome):
    _, contents, _ = recorded
    robot = load_robot("stanford_arm")
    plant, context = robot.plant, robot.plant.CreateDefaultContext()
    log = outcome.logs["pd"]
    for body in ("link1", "link3", "link6"):
        entity = f"/world/pd/robot/{body}"
        t, translations = contents.component(entity, "Transform3D:translation", timeline=ALIGNED_TIMELINE)
        _, quaternions = contents.component(entity, "Transform3D:quaternion", timeline=ALIGNED_TIMELINE)
        ticks = scene_ticks(log.t, SCENE_RATE_HZ)
        np.testing.assert_allclose(t, _aligned(outcome, "pd")[ticks], atol=1e-9)
        for k in (0, ticks.size // 3, ticks.size - 1):
            plant.SetPositions(context, log.q[ticks[k]])
            X = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(body))
            np.testing.assert_allclose(translations[k][0], X.translation(), atol=1e-6)
            w, x, y, z = X.rotation().ToQuaternion().wxyz()
            quaternion = np.array(quaternions[k][0])
            assert abs(abs(quaternion @ np.array([x, y, z, w])) - 1.0) < 1e-6
    visuals = [e for e in contents.entities if e.startswith("/world/pd/robot/") and "/visual_" in e]
    assert len(visuals) == 17  # the Stanford arm's boxes and cylinders
    assert "Boxes3D:half_sizes" in contents.static["/world/pd/robot/base_link/visual_0"]
    strip = contents.static["/world/pd/tool_path/actual"]["LineStrips3D:strips"][0]
    np.testing.assert_allclose(np.array(strip), log.tool_points["actual"][scene_ticks(log.t, PATH_RATE_HZ)], atol=1e-6)


def test_part_follows_the_tool_and_fixture_sits_at_the_place_target(recorded, outcome):
    _, contents, _ = recorded
    task = load_task("assembly_task")
    log = outcome.logs["computed-torque"]
    t, translations = contents.component(
        "/world/computed-torque/part", "Transform3D:translation", timeline=ALIGNED_TIMELINE
    )
    grasp = next(s for s in log.steps if s.kind == "grasp")
    release = next(s for s in log.steps if s.kind == "release")
    period = 1.0 / SCENE_RATE_HZ
    tick = np.searchsorted(_aligned(outcome, "computed-torque"), t - 1e-9)  # the rows' ticks
    assert t[0] == 0.0 and grasp.t_start_s - 1e-9 <= log.t[tick[1]] <= grasp.t_start_s + period  # first in it
    assert release.t_start_s - period <= log.t[tick[-1]] <= release.t_start_s + 1e-9
    # Tool axis points down (rpy 180, 0, 180): the part's centre is p_TP[2] = 40 mm below the tool point.
    k = tick[len(t) // 2]
    expected = log.tool_points["actual"][k] + np.array([0.0, 0.0, -task.part.p_TP[2]])
    np.testing.assert_allclose(translations[len(t) // 2][0], expected, atol=2e-3)
    assert "Cylinders3D:radii" in contents.static["/world/computed-torque/part"]
    fixture = contents.static["/world/fixture"]
    insert = next(s for s in log.steps if s.name == "insert")
    np.testing.assert_allclose(
        fixture["Transform3D:translation"][0], insert.p_target_W + np.array([0.0, 0.0, -task.part.p_TP[2]]), atol=1e-5
    )
    assert len(fixture["Boxes3D:half_sizes"]) == 5


def test_summary_holds_the_reports_plot_and_table(recorded, outcome):
    _, contents, _ = recorded
    image = contents.static["/summary/cycle_vs_precision"]
    assert image["EncodedImage:media_type"] == ["image/png"]
    assert bytes(image["EncodedImage:blob"][0])[:8] == b"\x89PNG\r\n\x1a\n"
    table = contents.static["/summary/table"]["TextDocument:text"][0]
    assert "**Precision** (one definition throughout" in table
    for name in CONTROLLERS:
        metrics = outcome.result.controllers[name]
        assert f"| 2 | 2 / 2 | {name} | {metrics.cycle_time_s:.3f} | {metrics.motion_time_s:.3f} |" in table
        assert f"### {name}, speed 2" in table  # its per-step table


def test_sweep_puts_each_speed_under_its_prefix(outcome, tmp_path):
    """Two speeds (the second a relabelled copy of the first, with halved cycle times) in one recording."""
    faster = replace(
        outcome.result,
        speed=3.0,
        controllers={
            name: replace(m, cycle_time_s=m.cycle_time_s / 2) for name, m in outcome.result.controllers.items()
        },
    )
    logs = {(speed, name): log for speed in (2.0, 3.0) for name, log in outcome.logs.items()}
    path = record_sweep([outcome.result, faster], logs, tmp_path / RECORDING_FILE, warn=pytest.fail)
    contents = read_recording(path)
    log = outcome.logs["pd"]
    for speed in ("2", "3"):
        _, q = _ticks(contents, f"/speed_{speed}/controllers/pd/q_actual")
        np.testing.assert_array_equal(q, log.q.astype(np.float32))
        assert f"/speed_{speed}/plan/q_desired" in contents.entities
        assert f"/speed_{speed}/world/pd/robot/link2" in contents.entities
    assert not any(e.startswith("/controllers") for e in contents.entities)
    table = contents.static["/summary/table"]["TextDocument:text"][0]
    cycle = outcome.result.controllers["pd"].cycle_time_s
    assert f"| 3 | 2 / 2 | pd | {cycle / 2:.3f} |" in table and f"| 2 | 2 / 2 | pd | {cycle:.3f} |" in table
    assert sum(view["origin"] == "/speed_3/world" for view in contents.views) == 1  # one tab per speed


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
    outcome, tmp_path, silent_server, capfd
):
    url = f"rerun+http://127.0.0.1:{silent_server}/proxy"  # a stalled or foreign service: Rerun's sink would block
    warnings: list[str] = []
    path = record_run(outcome, tmp_path / RECORDING_FILE, connect_url=url, warn=warnings.append)
    assert len(warnings) == 1 and url in warnings[0] and "did not answer" in warnings[0]
    assert "grpc" not in capfd.readouterr().err.lower()
    assert "/controllers/pd/tool_error_mm" in read_recording(path).entities
    assert sorted(p.name for p in tmp_path.iterdir()) == [RECORDING_FILE]


@pytest.fixture
def stalling_viewer():
    """A loopback server that answers every connection's HTTP/2 preface with its SETTINGS frame, as a Rerun
    viewer does, and then never reads from it again (a viewer that stalled); closed by the test."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    held: list[socket.socket] = []

    def serve() -> None:
        try:
            while True:
                connection, _ = listener.accept()
                held.append(connection)
                preface = b""
                while len(preface) < len(HTTP2_PREFACE) and (
                    chunk := connection.recv(len(HTTP2_PREFACE) - len(preface))
                ):
                    preface += chunk
                connection.sendall(HTTP2_EMPTY_SETTINGS)
        except OSError:  # the test shut the sockets down
            return

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield listener.getsockname()[1]
    for connection in [listener, *held]:  # shutdown wakes the thread's accept or recv; close alone would not
        with contextlib.suppress(OSError):  # a peer that already reset its connection
            connection.shutdown(socket.SHUT_RDWR)
        connection.close()
    thread.join()


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
HTTP2_EMPTY_SETTINGS = bytes([0, 0, 0, 0x4, 0, 0, 0, 0, 0])  # length 0, type SETTINGS, no flags, stream 0


def test_a_viewer_that_stalls_after_the_handshake_costs_a_bounded_wait_one_warning_and_never_the_file(
    outcome, tmp_path, stalling_viewer
):
    from csm_pipeline.recording.stream import VIEWER_WAIT_S

    url = f"rerun+http://127.0.0.1:{stalling_viewer}/proxy"
    warnings: list[str] = []
    path = record_run(outcome, tmp_path / RECORDING_FILE, connect_url=url, warn=warnings.append)
    assert len(warnings) == 1, warnings
    assert url in warnings[0] and f"did not take the recording within {VIEWER_WAIT_S:g} s" in warnings[0]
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
    rotations = [
        RotationMatrix.MakeXRotation(np.pi),
        RotationMatrix.MakeYRotation(np.pi),
        RotationMatrix.MakeZRotation(np.pi),
        RotationMatrix.MakeZRotation(-np.pi / 2),
        RotationMatrix(),
    ]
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
    importers = {
        p.relative_to(root).parts[0]
        for p in root.rglob("*.py")
        if "import rerun" in p.read_text() or "from rerun" in p.read_text()
    }
    assert importers <= {"recording"}, importers


def test_outcome_shape_is_what_log_run_reads(outcome):
    """log_run reads the result's request.task, speed and controllers, and the logs."""
    assert outcome.result.request.task == "assembly_task" and outcome.result.speed == 2.0
    assert set(outcome.logs) == set(CONTROLLERS) == set(outcome.result.controllers)


def _step(index: int, start: float, move_end: float, end: float, kind: str = "fine") -> StepRecord:
    return StepRecord(index, f"s{index}", kind, start, move_end, end, True, 1.0, None)


def test_aligned_time_gives_each_step_the_span_of_its_slowest_controller():
    """Two controllers, same motions (1 s, then a 0.5 s dwell), settling 0.2 s vs 0.6 s on the first move."""
    fast = (_step(0, 0.0, 1.0, 1.2), _step(1, 1.2, 1.2, 1.7, "dwell"))
    slow = (_step(0, 0.0, 1.0, 1.6), _step(1, 1.6, 1.6, 2.1, "dwell"))
    logs = {
        name: SimpleNamespace(steps=steps, t=np.arange(0.0, steps[-1].t_end_s + 1e-9, 0.1))
        for name, steps in (("fast", fast), ("slow", slow))
    }
    starts = aligned_step_starts(logs)
    np.testing.assert_allclose(starts, [0.0, 1.6, 2.1])
    aligned = aligned_times(logs["fast"].t, fast, starts)
    np.testing.assert_allclose(
        aligned, [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.6, 1.7, 1.8, 1.9, 2.0, 2.1], atol=1e-12
    )  # the tick at 1.2 s starts the dwell, at 1.6 s on the aligned axis
    np.testing.assert_allclose(aligned_times(logs["slow"].t, slow, starts), logs["slow"].t, atol=1e-12)
    assert aligned_time_in_step(1.2, fast[0], starts) == pytest.approx(1.2)  # a step's end stays in that step


VIEWER_BINARY = Path(rr.__file__).resolve().parents[1] / "rerun_cli" / "rerun"
VIEWER_REQUIRED = (
    os.environ.get("CSM_PIPELINE_REQUIRE_VIEWER") == "1"
)  # set by .ci/run: a viewer that cannot start fails
VIEWER_LOAD_TIMEOUT_S = 120.0


@pytest.fixture
def headless_viewer(tmp_path):
    """The real Rerun viewer, headless at 1920x1080 on a loopback port, started here and stopped by its pid."""
    import subprocess

    from rerun.experimental import ViewerClient

    def unavailable(reason: str):
        if VIEWER_REQUIRED:
            pytest.fail(f"the Rerun viewer must run here: {reason}")
        pytest.skip(f"the Rerun viewer cannot start here: {reason}")

    if not VIEWER_BINARY.is_file():
        unavailable(f"no viewer binary at {VIEWER_BINARY}")
    port = free_port()
    log_path = tmp_path / "viewer.log"
    with open(log_path, "wb") as log:
        process = subprocess.Popen(
            [
                str(VIEWER_BINARY),
                "--headless",
                "--bind",
                "127.0.0.1",
                "--port",
                str(port),
                "--window-size",
                "1920x1080",
                "--hide-welcome-screen",
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=dict(os.environ, RUST_LOG="error"),
        )  # no log toasts over the views
    try:
        deadline = time.monotonic() + VIEWER_LOAD_TIMEOUT_S
        while True:  # wait until the viewer answers (or has exited)
            if process.poll() is not None:
                unavailable(f"it exited with {process.returncode}: {_viewer_log_gist(log_path)}")
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
                break
            except Exception as exc:  # not listening yet
                if time.monotonic() > deadline:
                    pytest.fail(f"the viewer did not answer within {VIEWER_LOAD_TIMEOUT_S:g} s: {exc}")
                time.sleep(0.1)
        try:  # its first frame: without a Vulkan driver the viewer answers, then exits when it first renders
            _screenshot(client, tmp_path / "first-frame.png")
        except Exception as exc:
            try:
                code = process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                raise exc from None  # running, yet no frame: a failure, not an unavailable viewer
            unavailable(f"it exited with {code} at its first frame ({exc}): {_viewer_log_gist(log_path)}")
        yield client
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


def _screenshot(client, path, view_id=None) -> None:
    """``client.save_screenshot``, asked again while the viewer is still painting: one request waits at most 15 s
    (Rerun's own deadline), which software rendering on a loaded machine can exceed; the test waits for the
    picture, up to ``VIEWER_LOAD_TIMEOUT_S``, not for a moment."""
    deadline = time.monotonic() + VIEWER_LOAD_TIMEOUT_S
    while True:
        try:
            client.save_screenshot(str(path), **({} if view_id is None else {"view_id": view_id}))
            return
        except TimeoutError:
            if time.monotonic() > deadline:
                raise


def _viewer_log_gist(log_path) -> str:
    """The viewer's panic message if it panicked (with a GPU driver missing: 'Failed to get render context'),
    else the end of its log."""
    lines = log_path.read_text(errors="replace").splitlines()
    panic = next((k for k, line in enumerate(lines) if "panicked at" in line), None)
    return " ".join(lines[panic : panic + 2]).strip() if panic is not None else " ".join(lines)[-400:]


def test_the_real_viewer_shows_every_view_of_the_default_blueprint(recorded, headless_viewer, tmp_path):
    from matplotlib.image import imread

    path, contents, _ = recorded
    opened = headless_viewer.open(str(path))
    assert len(opened.store_ids) == 1
    stored = {(v["kind"], v["name"]) for v in contents.views}
    deadline = time.monotonic() + VIEWER_LOAD_TIMEOUT_S
    while True:  # wait until loaded: nothing loading, the recording's timelines in, every stored view shown
        state = headless_viewer.get_state()
        recording = next((r for r in state.recordings if r.store_id == opened.store_ids[0]), None)
        if (
            not state.loading
            and recording is not None
            and recording.timelines
            and {(v.view_class, v.name) for v in state.views} == stored
        ):
            break
        assert time.monotonic() < deadline, f"not loaded after {VIEWER_LOAD_TIMEOUT_S:g} s: {state}"
        time.sleep(0.1)
    assert {t.name for t in recording.timelines} == {TIMELINE, ALIGNED_TIMELINE}
    assert recording.current_timeline == ALIGNED_TIMELINE
    assert sum(v.visible for v in state.views) <= 8
    # The whole window first: the call returns once the viewer has painted every view of the layout, which a
    # screenshot of one view needs (right after loading, a view not painted yet is "not found").
    _screenshot(headless_viewer, tmp_path / "viewer.png")
    assert imread(tmp_path / "viewer.png").shape[:2] == (1080, 1920)
    for view in state.views:
        assert view.visible and view.reports == [], (view.name, view.reports)
        shot = tmp_path / f"{view.view_class}-{view.view_id}.png"
        _screenshot(headless_viewer, shot, view.view_id)
        pixels = imread(shot)
        assert pixels.shape[0] > 100 and pixels.shape[1] > 100, (view.name, pixels.shape)
        assert pixels[..., :3].std() > 0.02, f"{view.name}: a blank screenshot"
