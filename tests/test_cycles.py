"""``run/sweep/tune --cycles N`` and the learning controllers (csm+ilc, computed-torque+ilc) on one flexible link:
the options' checks, a learning controller's cycles against the library's own ``simulate_cycles``, its first
cycle against its base law, results.json read back, the report's per-cycle table and figure, the recording's
first and last cycles, and a sweep that gives the run's numbers."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from conftest import ONE_LINK, assert_usage_error, flexible_link_robot, run_cli

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.learning import simulate_cycles
from csm_pipeline.io.records import from_record, read_result, to_record
from csm_pipeline.robots import load_robot
from csm_pipeline.study.jobs import job_plan, prepare_context
from csm_pipeline.study.requests import RunRequest, SweepRequest, TuneRequest
from csm_pipeline.study.results import RunResult
from csm_pipeline.study.setup import (
    drive_feedforward,
    drive_variants,
    learning_config,
    make_law,
    simulation_config,
)
from csm_pipeline.tasks import load_task

BASE, LEARNING = "computed-torque", "computed-torque+ilc"
CYCLES = 2
LEVELS = "8"  # a 1-D table: 8 nodes are plenty, and cheap
# conftest.ONE_LINK: a vertical link (no gravity torque) on a flexible drive with Coulomb and viscous friction:
# out 0.8 rad, a 3 mrad fine move (a line the one joint follows within 0.2 µm), and home.
TASK = """title: out, a fine step, back
robot: robot.yaml
tool: {frame: link, p_FT: [0.3, 0.0, 0.0]}
start: home
steps:
  - {type: move, kind: gross, name: out, tolerance_mm: 0.5, target: {q: [0.8]}}
  - {type: move, kind: fine, name: step, tolerance_mm: 0.2, target: {q: [0.803]}}
  - {type: move, kind: gross, name: back, tolerance_mm: 1.0, target: home}
"""


@pytest.fixture(scope="module")
def task_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("one_link_task")
    flexible_link_robot(folder, **ONE_LINK)
    (folder / "task.yaml").write_text(TASK)
    return folder / "task.yaml"


@pytest.fixture(scope="module")
def learned(task_file):
    """``run`` of the base law and its learning controller over ``CYCLES`` cycles, recorded."""
    out = task_file.parent / "run"
    controllers = f"{BASE},{LEARNING}"
    result = run_cli(
        "run",
        str(task_file),
        "--controller",
        controllers,
        "--cycles",
        str(CYCLES),
        "--levels",
        LEVELS,
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    return out, result


def test_cycles_and_learning_controllers_are_checked(task_file):
    assert_usage_error(run_cli("run", "assembly_task", "--cycles", "0"), "--cycles", "1000")
    with pytest.raises(ConfigError, match="learning controller"):
        RunRequest("assembly_task", controllers=(BASE,), cycles=3).validated()
    with pytest.raises(ConfigError, match="integer"):
        RunRequest("assembly_task", controllers=(LEARNING,), cycles=2.5).validated()
    with pytest.raises(ConfigError, match="integer"):
        TuneRequest(RunRequest("assembly_task", controllers=(LEARNING,), cycles=True), precision_mm=1.0).validated()
    with pytest.raises(ConfigError, match="realistic world only"):
        RunRequest(str(task_file), controllers=(LEARNING,), world="ideal").validated().for_robot(
            load_robot(load_task(str(task_file)).robot)
        )
    assert RunRequest.from_options(controllers="all", levels=None, task="t").controllers == RunRequest("t").controllers
    assert LEARNING not in RunRequest("t").controllers  # `all` is the laws without learning
    # a directory started before --cycles existed resumes: one cycle is not part of what makes it
    sweep = SweepRequest(RunRequest("assembly_task"))
    assert "cycles" not in sweep.identity()["run"]
    assert SweepRequest(RunRequest("assembly_task", controllers=(LEARNING,), cycles=2)).identity()["run"]["cycles"] == 2
    # what a controller learns from: not part of a sweep that does not learn; the motor's, the update learning
    # directories were saved with before it was a choice, left out so they resume; the link estimate recorded
    assert "learn_from" not in sweep.identity()["run"]
    learning = RunRequest("assembly_task", controllers=(LEARNING,), cycles=2)
    assert SweepRequest(learning).identity()["run"]["learn_from"] == "link-estimate"
    assert "learn_from" not in SweepRequest(replace(learning, learn_from="motor")).identity()["run"]


def test_a_learning_run_gives_the_librarys_cycles_and_its_first_is_the_base_law(learned, task_file):
    out, result = learned
    results = json.loads((out / "results.json").read_text())
    cycles = results["cycles"][LEARNING]
    assert list(results["cycles"]) == [LEARNING] and len(cycles) == CYCLES
    assert results["controllers"][LEARNING] == cycles[-1]  # the headline: the learned cell, its last cycle
    assert cycles[0] == results["controllers"][BASE]  # no correction yet: the base law, number for number
    # the default update, from the link estimate, converges on this loop (tests/test_learning.py): the fine move's
    # tracking improves
    assert cycles[-1]["fine_rms_error_mm"] < 0.9 * cycles[0]["fine_rms_error_mm"]
    assert cycles[-1]["fine_max_error_mm"] < cycles[0]["fine_max_error_mm"]
    servo = results["servo"]["controllers"]
    assert servo[LEARNING]["bandwidth_rad_s"] == servo[BASE]["bandwidth_rad_s"]
    assert servo[LEARNING]["model_terms"] == [*servo[BASE]["model_terms"], "learned correction"]
    assert f"{LEARNING}: its row is cycle {CYCLES} of {CYCLES}" in result.stdout

    # the library's own call on the same plan, world and servo gives the same numbers
    assert library_cycles(task_file, "link-estimate") == cycles


def library_cycles(task_file, learn_from: str) -> list:
    """The learning controller's cycles from the library's own ``simulate_cycles`` on the run's plan, world and
    servo (the request's update: :func:`learning_config`), as results.json holds them."""
    request = RunRequest(
        str(task_file), controllers=(LEARNING,), levels=int(LEVELS), cycles=CYCLES, learn_from=learn_from
    ).validated()
    task = load_task(str(task_file))
    robot = load_robot(task.robot)
    job_request, context = prepare_context(request.for_robot(robot), task=task, robot=robot)
    plan, world, servo_settings = job_plan(context, job_request)
    library = simulate_cycles(
        plan,
        robot,
        task,
        make_law(
            BASE, robot, context.model(job_request.seed).table, job_request.lookup, servo_settings.nominal_inertia
        ),
        servo_settings.gains(LEARNING, robot.spec.effort_limits),
        simulation_config(job_request, robot, world),
        drive_feedforward(BASE, job_request, robot, world.config.profile),
        learning_config(job_request),
        drive_variants(robot, world),
    )
    return to_record(tuple(library.metrics()))


def test_learning_from_the_motor_encoders_is_the_librarys_motor_design(learned, task_file):
    """``--learn-from motor``: the run's cycles are the library's motor-side update (corner per joint, one-tick
    lead), not the default link-estimate one, and learn too; a value outside the two is refused."""
    with pytest.raises(ConfigError, match="--learn-from"):
        RunRequest("assembly_task", controllers=(LEARNING,), learn_from="tool").validated()
    assert RunRequest("t").learn_from == "link-estimate"
    config = learning_config(RunRequest("t", cycles=CYCLES, learn_from="link-estimate"))
    assert (config.error_source, config.corner_per_move, config.lead_ticks) == ("link-estimate", True, 8)
    config = learning_config(RunRequest("t", cycles=CYCLES, learn_from="motor"))
    assert (config.error_source, config.corner_per_move, config.lead_ticks) == ("motor", False, 1)
    out = task_file.parent / "run-motor"
    result = run_cli(
        "run", str(task_file), "--controller", LEARNING, "--cycles", str(CYCLES), "--learn-from", "motor",
        "--levels", LEVELS, "--out", str(out), "--no-record",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    cycles = json.loads((out / "results.json").read_text())["cycles"][LEARNING]
    assert cycles == library_cycles(task_file, "motor")
    link = json.loads((learned[0] / "results.json").read_text())["cycles"][LEARNING]
    assert cycles[0] == link[0] and cycles[-1] != link[-1]  # the same first cycle, another update
    assert cycles[-1]["fine_max_error_mm"] < cycles[0]["fine_max_error_mm"]


def test_results_read_back_with_and_without_cycles(learned):
    out, _ = learned
    path = out / "results.json"
    result = read_result(path, RunResult)
    assert len(result.cycles[LEARNING]) == CYCLES and result.request.cycles == CYCLES
    assert to_record(result) == json.loads(path.read_text())
    older = json.loads(path.read_text())
    del older["cycles"], older["request"]["cycles"]  # a results.json written before --cycles
    old = from_record(RunResult, older)
    assert old.cycles == {} and old.request.cycles == 1


def test_the_report_has_the_per_cycle_table_and_figure(learned):
    out, _ = learned
    report = (out / "report.md").read_text()
    cycles = report[report.index("## Cycles") : report.index("## Saturation")]
    assert f"| {LEARNING} | 1 |" in cycles and f"| {LEARNING} | {CYCLES} |" in cycles
    assert "its row in the tables above is its last cycle's" in cycles and "simulated once" in cycles
    assert "![fine-move max and RMS error per cycle](error_per_cycle.png)" in cycles
    assert (out / "error_per_cycle.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((out / "report.json").read_text())["cycles"]
    assert [row["cycle"] for row in saved] == list(range(1, CYCLES + 1))


def test_the_recording_holds_the_first_and_the_last_cycle(learned):
    from csm_pipeline.recording import ALIGNED_TIMELINE, read_recording

    out, _ = learned
    contents = read_recording(out / "recording.rrd")
    entity = "/controllers/computed-torque\\+ilc"  # Rerun escapes the '+' of a path part
    for cycle in (1, CYCLES):
        batches = contents.temporal[f"{entity}/cycle_{cycle}/tool_error_mm"]
        assert all(ALIGNED_TIMELINE in batch.schema.names for batch in batches)
        assert f"{entity}/cycle_{cycle}/metrics" in contents.static
    assert f"/controllers/{BASE}/tool_error_mm" in contents.temporal
    assert not any(path.startswith(f"{entity}/") and "cycle_" not in path for path in contents.temporal)


def test_a_sweep_runs_the_cycles_at_each_speed(learned, task_file):
    run_dir, _ = learned
    out = task_file.parent / "sweep"
    args = ("--controller", LEARNING, "--cycles", str(CYCLES), "--levels", LEVELS, "--no-record")
    result = run_cli("sweep", str(task_file), "--speeds", "1", *args, "--out", str(out))
    assert result.returncode == 0, result.stderr
    swept = json.loads((out / "results.json").read_text())["runs"][0]
    ran = json.loads((run_dir / "results.json").read_text())
    assert swept["cycles"][LEARNING] == ran["cycles"][LEARNING]  # the same world, the same cycles
    assert swept["controllers"][LEARNING] == ran["controllers"][LEARNING]
    assert "## Cycles" in (out / "report.md").read_text()
