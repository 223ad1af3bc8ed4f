"""``csm-pipeline run`` as a user runs it."""

from __future__ import annotations

import _thread
import io
import json
import os
import queue
import signal
import threading
from itertools import pairwise
from pathlib import Path

import pytest
from conftest import Terminal, assert_usage_error, interrupt_held, run_cli

from csm_pipeline.study.jobs import JobContext
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.run import run_experiment
from csm_pipeline.study.workers import PoolRunner

FAST = ("--controller", "csm,computed-torque", "--levels", "4", "--speed", "2.0")
METRIC_KEYS = {
    "cycle_time_s",
    "motion_time_s",
    "settle_time_s",
    "success",
    "fine_max_error_mm",
    "fine_rms_error_mm",
    "place_error_mm",
    "peak_effort_ratio",
    "saturated_fraction",
    "steps",
}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r1"
    result = run_cli("run", "assembly_task", *FAST, "--out", str(out))
    assert result.returncode == 0, result.stderr
    return out, result


def test_run_writes_results_json_with_the_documented_schema(finished):
    out, result = finished
    results = json.loads((out / "results.json").read_text())
    assert {"task", "robot", "speed", "controllers"} <= results.keys()
    assert results["task"] == "assembly_task" and results["robot"] == "stanford_arm" and results["speed"] == 2.0
    assert set(results["controllers"]) == {"csm", "computed-torque"}
    for metrics in results["controllers"].values():
        assert METRIC_KEYS <= metrics.keys()
        for step in metrics["steps"]:
            if step["kind"] in ("gross", "fine"):
                assert {"max_error_mm", "rms_error_mm", "final_error_mm", "settle_time_s", "success"} <= step.keys()
    assert "csm" in result.stdout and "cycle_s" in result.stdout
    world = results["world"]
    assert world["profile"] == "realistic" and world["model_error"] == 0.1 and world["seed"] == 0
    assert set(world["lowest_resonance_hz"]) == set(world["drive"]["stiffness"]) and world["time_step_s"] > 0
    assert len(world["link_perturbations"]) == 6
    servo = results["servo"]
    assert "3 dB" in servo["max_rule"] and set(servo["controllers"]) == {"csm", "computed-torque"}
    for name, controller in servo["controllers"].items():
        assert controller["bandwidth"] == "max" and controller["bandwidth_rad_s"] == controller["max_bandwidth_rad_s"]
        assert len(controller["bandwidth_rad_s"]) == 6
        # at max, every joint keeps the stated 3 dB margin: its gains could grow by √2 before the loop goes unstable
        assert all(m == pytest.approx(2**0.5, rel=1e-6) for m in controller["gain_margin"]), name
        assert controller["model_terms"] == ["rigid body", "payload", "friction", "transmission"]
    assert world["friction_error"] == 0.3 and set(world["drive_factors"]) >= {"stiffness", "coulomb_friction"}
    assert "realistic" in (out / "report.md").read_text()
    payload = results["payload"]
    assert payload["part"] == "peg" and payload["knowledge"] == "declared" and payload["error"] == 0.0
    assert payload["declared_parameters"]["m"] == pytest.approx(payload["mass_kg"])
    assert payload["compensated_by"] == ["csm", "computed-torque"]
    assert results["table"]["payload"] is True and results["table"]["payload_words"] > 0
    assert "declared at grasp" in (out / "report.md").read_text()


def test_default_run_directories_never_overwrite(tmp_path):
    for _ in range(2):
        result = run_cli(
            "run", "assembly_task", "--controller", "computed-torque", "--levels", "3", "--speed", "2", cwd=tmp_path
        )
        assert result.returncode == 0, result.stderr
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all((run / "results.json").is_file() for run in runs)
    assert all(run.name.startswith("assembly_task-") for run in runs)


def test_existing_results_are_not_overwritten(finished):
    out, _ = finished
    before = (out / "results.json").read_bytes()
    assert_usage_error(run_cli("run", "assembly_task", *FAST, "--out", str(out)), "results.json")
    assert (out / "results.json").read_bytes() == before


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("--controller", "fuzzy"), "fuzzy"),
        (("--controller", "csm,fuzzy"), "fuzzy"),
        (("--levels", "1"), "levels"),
        (("--speed", "-1"), "-1"),
        (("--speed", "nan"), "nan"),
        (("--speed", "0"), "speed"),
        (("--bandwidth", "0"), "bandwidth"),
        (("--bandwidth", "fast"), "fast"),
        (("--bandwidth", "1.5max"), "1.5max"),
        (("--bandwidth", "20,30"), "one per joint (6)"),
        (("--drive-feedforward", "telepathy"), "telepathy"),
        (("--friction-error", "1"), "friction_error"),
        (("--model-error", "0.5"), "model_error"),
        (("--model-error", "-0.1"), "model_error"),
        (("--world", "heavenly"), "heavenly"),
        (("--seed", "-3"), "seed"),
        (("--payload-knowledge", "psychic"), "psychic"),
        (("--payload-error", "-0.5"), "payload_error"),
        (("--payload-error", "1"), "payload_error"),
        (("--payload-error", "inf"), "payload_error"),
    ],
)
def test_bad_options_are_one_line_errors(args, fragment):
    assert_usage_error(run_cli("run", "assembly_task", *args), fragment)


def test_unwritable_output_directory_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    target = blocker / "run"
    assert_usage_error(run_cli("run", "assembly_task", *FAST, "--out", str(target)), str(target))


def test_unknown_task_is_a_one_line_error():
    assert_usage_error(run_cli("run", "no_such_task"), "no_such_task")


def test_the_table_can_model_the_planners_torque_constraint(tmp_path):
    """The run's own table (a 4-level one underestimates the waist's inertia enough that the plan it times asks
    more than the waist's torque limit, and the saturated stiff servo swings 0.4 rad past the transfer)."""
    out = tmp_path / "table-planned"
    result = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "computed-torque",
        "--speed",
        "2",
        "--torque-model",
        "table",
        "--out",
        str(out),
        "--no-record",
    )
    assert result.returncode == 0, result.stderr
    results = json.loads((out / "results.json").read_text())
    assert results["request"]["torque_model"] == "table"
    assert results["controllers"]["computed-torque"]["success"]
    assert not (out / "recording.rrd").exists()


def test_a_bare_urdf_runs_on_the_ideal_world_and_refuses_the_realistic_one(tmp_path):
    from csm_pipeline.robots import load_robot
    from csm_pipeline.tasks import load_task

    urdf = load_robot("stanford_arm").spec.model_path
    task_text = Path(load_task("assembly_task").source).read_text().replace("robot: stanford_arm", f"robot: {urdf}")
    task = tmp_path / "bare_task.yaml"
    task.write_text(task_text)
    fast = ("--controller", "computed-torque", "--levels", "3", "--speed", "2", "--no-record")
    assert_usage_error(run_cli("run", str(task), *fast, "--world", "realistic", "--out", str(tmp_path / "no")), "drive")
    assert not (tmp_path / "no").exists()
    result = run_cli("run", str(task), *fast, "--out", str(tmp_path / "ideal"))
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "ideal" / "results.json").read_text())["world"]["profile"] == "ideal"


def test_gross_and_fine_speeds_are_recorded_and_checked(tmp_path):
    out = tmp_path / "split"
    result = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "computed-torque",
        "--levels",
        "3",
        "--speed",
        "1",
        "--fine-speed",
        "2",
        "--world",
        "ideal",
        "--no-record",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    results = json.loads((out / "results.json").read_text())
    assert (results["speed"], results["gross_speed"], results["fine_speed"]) == (1.0, 1.0, 2.0)
    assert "| 1 | 1 / 2 | computed-torque |" in (out / "report.md").read_text()
    assert_usage_error(run_cli("run", "assembly_task", "--gross-speed", "0"), "--gross-speed")
    assert_usage_error(run_cli("plan", "assembly_task", "--fine-speed", "1e9"), "--fine-speed")


@pytest.mark.parametrize("existing", ["report.md", "metrics.csv", "recording.rrd", "sweep.json", "results"])
def test_a_run_never_writes_into_a_directory_holding_what_it_would_write(tmp_path, existing):
    out = tmp_path / "taken"
    out.mkdir()
    target = out / existing
    if existing == "results":
        target.mkdir()
    else:
        target.write_text("the user's own")
    assert_usage_error(run_cli("run", "assembly_task", *FAST, "--out", str(out)), existing)
    assert sorted(p.name for p in out.iterdir()) == [existing]
    if existing != "results":
        assert target.read_text() == "the user's own"


def test_an_empty_out_is_refused_not_taken_as_the_current_directory(tmp_path):
    assert_usage_error(run_cli("run", "assembly_task", *FAST, "--out", "", cwd=tmp_path), "--out")
    assert_usage_error(run_cli("sweep", "assembly_task", "--out", "", cwd=tmp_path), "--out")
    assert list(tmp_path.iterdir()) == []


HELD_RUN = Path(__file__).parent / "data" / "held_run.py"


def test_an_interrupted_run_stops_its_workers_and_leaves_no_directory(tmp_path):
    """Ctrl-C while every worker is inside a controller's simulation: exit code 130, one line, no worker's
    traceback, and the run directory the command made is gone (nothing was saved in it)."""
    out = tmp_path / "run"
    code, lines = interrupt_held(
        HELD_RUN,
        [
            "run",
            "assembly_task",
            "--speed",
            "2.0",
            "--controller",
            "pd,computed-torque",
            "--levels",
            "4",
            "--world",
            "ideal",
            "--no-record",
            "--jobs",
            "2",
            "--out",
            str(out),
        ],
        signals=2,
    )  # both workers inside a simulation
    assert code == 130, lines
    assert len(lines) == 1 and lines[0].startswith("interrupted"), lines
    assert not out.exists()


def _sigint_blocked(thread_id: str) -> bool:
    status = Path(f"/proc/self/task/{thread_id}/status").read_text()
    mask = int(next(line for line in status.splitlines() if line.startswith("SigBlk:")).split()[1], 16)
    return bool(mask & (1 << (signal.SIGINT - 1)))


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the threads' signal masks from /proc")
def test_a_worker_pools_helper_threads_never_take_ctrl_c():
    """Ctrl-C must reach the thread that waits for the jobs' results: the pool's handler threads start with
    SIGINT blocked (a SIGINT one of them took would leave that wait, which no held job ever ends, blocked: the
    interrupted run above hung so once), and the waiting thread's own mask is as it was."""
    before = set(os.listdir("/proc/self/task"))
    main_blocked = _sigint_blocked(str(threading.get_native_id()))
    with PoolRunner(JobContext("no jobs", None, {}, ""), 2):
        helpers = set(os.listdir("/proc/self/task")) - before
        assert len(helpers) >= 3  # the pool's worker, task and result handlers
        assert all(_sigint_blocked(thread) for thread in helpers)
        assert _sigint_blocked(str(threading.get_native_id())) == main_blocked


class FlaggedBeforeTheWait:
    """A pool's result queue at the moment of the race: a Ctrl-C arrives after the interpreter last looked for
    signals and before the wait blocks. The signal's handler only flags the interpreter (as ``interrupt_main``
    does here) and interrupts no wait: an unbounded one would block for ever (the interrupted run above hung
    so, twice in one CI)."""

    def __init__(self):
        self.waits = 0

    def get(self, timeout=None):
        if timeout is None:
            raise AssertionError("an unbounded wait for results: a Ctrl-C flagged just before it is never raised")
        self.waits += 1
        _thread.interrupt_main()
        raise queue.Empty


def test_a_ctrl_c_flagged_just_before_the_wait_for_results_stops_the_command():
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal, whatever pytest inherited
    try:
        with pytest.raises(KeyboardInterrupt):
            with PoolRunner(JobContext("no jobs", None, {}, ""), 1) as runner:
                runner._finished = results = FlaggedBeforeTheWait()
                runner.running = 1
                runner.next_finished()
        assert results.waits == 1  # raised as soon as the bounded wait came back, not after more waits
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("tty", [True, False])
def test_run_progress_shows_the_simulated_time_and_an_eta_on_a_terminal_only(tty):
    from csm_pipeline.cli import _ProgressBar

    stream = Terminal() if tty else io.StringIO()
    with _ProgressBar("simulating", stream=stream, simulated=True) as bar:
        bar(0.0, 40.0)
        bar(10.0, 40.0)
        bar(40.0, 40.0)
    text = stream.getvalue()
    assert text == "" if not tty else ("simulating 40 s" in text and "100%" in text)


def test_a_run_reports_its_simulated_time_to_the_end():
    """The simulations' shared clocks reach the plan's duration for every controller when the run ends (the
    reports in between come from a helper thread every 0.25 s and are not counted on)."""
    calls = []
    request = RunRequest("assembly_task", 2.0, controllers=("pd", "computed-torque"), world="ideal", levels=3)
    outcome = run_experiment(request, jobs=2, simulated=lambda done, total: calls.append((done, total)))
    done, total = calls[-1]
    assert done == total == pytest.approx(2 * outcome.result.plan_duration_s)
    assert all(later[0] >= earlier[0] for earlier, later in pairwise(calls))
