"""``csm-pipeline tune`` as a user runs it: the answer holds when re-run, is the fastest to the search's
resolution, and an interrupted tune resumes."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.execution.servo import BandwidthChoice
from csm_pipeline.io.run_store import SETUP_FILE, TUNE_FILE, TUNE_RUNS_FOLDER
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.run import run_experiment

# Small enough for the suite: the ideal world, one controller, two bandwidths, speeds up to 2.
TUNE = (
    "assembly_task",
    "--precision",
    "0.6",
    "--controller",
    "computed-torque",
    "--world",
    "ideal",
    "--max-speed",
    "2",
    "--jobs",
    "2",
    "--bandwidth",
    "max",
    "--bandwidth",
    "20",
)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "t"
    result = run_cli("tune", *TUNE, "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    return out, json.loads(result.stdout)


def test_tune_answers_with_a_verified_point_and_its_method(tuned):
    out, summary = tuned
    entry = summary["controllers"]["computed-torque"]
    assert entry["met"] and entry["verified"]
    assert entry["fine_max_error_mm"] <= 0.6
    assert entry["limiting_step"] in {"approach", "touch", "lift", "align", "insert", "retract"}
    assert entry["cycle_time_s"] == pytest.approx(entry["search_cycle_time_s"], abs=1e-9)  # deterministic
    assert entry["cycles_per_hour"] == pytest.approx(3600.0 / entry["cycle_time_s"])
    assert entry["runs"] == len(entry["search_runs"]) + 1
    assert "bisection" in summary["method"]
    assert entry["bandwidth"] in ("20", "max") and set(entry["bandwidths"]) == {"20", "max"}
    chosen = entry["bandwidths"][entry["bandwidth"]]
    assert all(
        not other["met"] or other["cycle_time_s"] >= chosen["cycle_time_s"]  # the best bracket was refined
        for other in entry["bandwidths"].values()
    )
    first = [r for r in entry["search_runs"] if r["bandwidth"] == "max"]
    assert {r["gross_speed"] for r in first if r["gross_speed"] == r["fine_speed"]} >= {0.25, 0.5, 1.0, 2.0}
    others = [r for r in entry["search_runs"] if r["bandwidth"] != entry["bandwidth"]]
    if entry["bandwidth"] == "max":  # 20 rad/s ran at most its bracket, without points its plan alone rules out
        assert len(others) <= 4 and all(r["gross_speed"] == r["fine_speed"] for r in others)
    # a fine move starts where the move before it settled: within half the precision during a tune
    tolerances = {t["step"]: t for t in summary["settle_tolerances"]}
    assert tolerances["to pre-grasp"]["tolerance_mm"] == 0.3 and tolerances["to pre-grasp"]["task_tolerance_mm"] == 1.0
    assert tolerances["home"]["tolerance_mm"] == tolerances["home"]["task_tolerance_mm"]  # no fine move follows
    assert json.loads((out / TUNE_FILE).read_text()) == summary
    assert (out / "tune.md").read_text().startswith("# Fastest cycle of assembly_task")
    assert (out / "tune_runs.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_answer_re_runs_and_fifteen_percent_faster_fine_moves_break_the_precision(tuned):
    _, summary = tuned
    entry = summary["controllers"]["computed-torque"]
    base = RunRequest(
        "assembly_task",
        controllers=("computed-torque",),
        world="ideal",
        gross_speed=entry["gross_speed"],
        fine_speed=entry["fine_speed"],
        bandwidth=BandwidthChoice.parse(entry["bandwidth"]),
        fine_entry_tolerance_mm=0.3,
    )
    again = run_experiment(base).result.controllers["computed-torque"]
    assert again.success and again.fine_max_error_mm <= 0.6
    assert again.cycle_time_s == pytest.approx(entry["cycle_time_s"], abs=1e-9)
    if not entry["hit_max_speed"]:
        faster = replace(base, fine_speed=1.15 * entry["fine_speed"])
        metrics = run_experiment(faster).result.controllers["computed-torque"]
        assert not (metrics.success and metrics.fine_max_error_mm <= 0.6), metrics.fine_max_error_mm


def test_an_interrupted_tune_resumes_without_redoing_saved_runs(tuned):
    out, summary = tuned
    saved = sorted((out / TUNE_RUNS_FOLDER / "computed-torque").glob("bandwidth_*/gross_*.json"))
    for path in saved[-2:]:  # as if the tune had stopped before these two finished
        path.unlink()
    result = run_cli("tune", *TUNE, "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "2 runs made" in result.stdout
    assert json.loads((out / TUNE_FILE).read_text()) == summary


def test_a_tune_directory_refuses_other_settings(tuned):
    out, _ = tuned
    changed = [arg if arg != "0.6" else "0.7" for arg in TUNE]
    assert_usage_error(run_cli("tune", *changed, "--out", str(out)), "precision_mm")


def test_a_tune_whose_saved_runs_had_another_model_is_refused(tmp_path, tuned):
    out = tmp_path / "stale"
    shutil.copytree(tuned[0], out)
    setup = json.loads((out / SETUP_FILE).read_text())
    setup["seeds"]["0"]["model_sha256"] = "0" * 64  # as if its runs had another identified model
    (out / SETUP_FILE).write_text(json.dumps(setup))
    assert_usage_error(
        run_cli("tune", *TUNE, "--out", str(out)),
        f"{SETUP_FILE}: seeds.0.model_sha256 = ",
        "ran its saved runs with '000",
    )


def test_a_precision_nothing_meets_is_said_per_controller(tmp_path):
    result = run_cli(
        "tune",
        "assembly_task",
        "--precision",
        "0.0001",  # below pd's 0.15 µm floor on the ideal world, whose fine moves start from an arm at rest
        "--controller",
        "pd",
        "--world",
        "ideal",
        "--max-speed",
        "0.5",
        "--out",
        str(tmp_path / "t"),
        "--json",
        "--jobs",
        "1",
    )
    assert result.returncode == 0, result.stderr
    entry = json.loads(result.stdout)["controllers"]["pd"]
    # three bandwidths (20, 0.5max, max), each on the grid 0.25, 0.5
    assert not entry["met"] and "0.0001 mm" in entry["reason"] and entry["runs"] == 6
    passing = [r for r in entry["search_runs"] if r["passed"]]
    best = min(passing, key=lambda r: r["fine_max_error_mm"])  # the floor, by hand from the saved runs
    assert entry["best_fine_max_error_mm"] == best["fine_max_error_mm"]
    assert (entry["best_gross_speed"], entry["best_fine_speed"]) == (best["gross_speed"], best["fine_speed"])
    fine_moves = {"approach", "touch", "lift", "align", "insert", "retract"}
    assert entry["limiting_step"] == best["limiting_step"] and entry["limiting_step"] in fine_moves
    assert f"'{entry['limiting_step']}'" in entry["reason"]


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("--precision", "0"), "precision"),
        (("--precision", "nan"), "precision"),
        (("--precision", "1", "--max-speed", "500"), "max_speed"),
        (("--precision", "1", "--max-speed", "0.1"), "max_speed"),
        (("--precision", "1", "--controller", "fuzzy"), "fuzzy"),
        (("--precision", "1", "--payload-error", "2"), "payload_error"),
        (("--precision", "1", "--bandwidth", "max", "--bandwidth", "max"), "each once"),
        (("--precision", "1", "--bandwidth", "2max"), "2max"),
    ],
)
def test_bad_tune_options_are_one_line_errors(args, fragment):
    assert_usage_error(run_cli("tune", "assembly_task", *args), fragment)


SHORT_TASK = Path(__file__).parent / "data" / "short_pick_task.yaml"


@pytest.mark.parametrize(
    "command",
    [
        ("sweep", "--speeds", "2", "--no-record"),
        ("tune", "--precision", "1"),
    ],
)
@pytest.mark.parametrize("existing", [None, "empty", "the user's file"])
def test_a_refusal_found_after_the_claim_leaves_the_directory_as_it_was(tmp_path, command, existing):
    """A target no configuration reaches is found when the first job plans, after the command claimed its
    directory: it takes the claim back, and removes the directory only if it made it."""
    task = tmp_path / "far.yaml"
    text = SHORT_TASK.read_text()
    assert "p_WT: [0.6, 0.25, 0.02]" in text
    task.write_text(text.replace("p_WT: [0.6, 0.25, 0.02]", "p_WT: [3.6, 0.25, 0.02]"))  # beyond the arm's reach
    out = tmp_path / "out"
    if existing is not None:
        out.mkdir()
    if existing == "the user's file":
        (out / "notes.txt").write_text("mine")
    result = run_cli(
        command[0],
        str(task),
        *command[1:],
        "--controller",
        "csm",
        "--levels",
        "3",
        "--world",
        "ideal",
        "--jobs",
        "1",
        "--out",
        str(out),
    )
    assert_usage_error(result, "steps[1]", "no configuration within the joint limits reaches it")
    if existing is None:
        assert not out.exists()
    else:
        assert sorted(p.name for p in out.iterdir()) == ([] if existing == "empty" else ["notes.txt"])
