"""Sweeps (resumable, parallel) and the reports of runs and sweeps."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from conftest import Terminal, assert_usage_error, interrupt_held, run_cli

from csm_pipeline.io.records import read_result
from csm_pipeline.io.run_store import (
    LOCK_FILE,
    REPORT_FILES,
    SETUP_FILE,
    SWEEP_FILE,
    check_setup,
    claimed_directory,
    directory_lock,
)
from csm_pipeline.study.results import RunResult

HELD_SWEEP = Path(__file__).parent / "data" / "held_sweep.py"

SWEEP = ("--speeds", "1.5,2", "--controller", "computed-torque,pd", "--levels", "4")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r"
    # at the paper's 20 rad/s pd misses the transfer's settle: the reports' failure case
    result = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "csm,pd",
        "--levels",
        "4",
        "--speed",
        "2",
        "--bandwidth",
        "20",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    return out


@pytest.fixture(scope="module")
def complete_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "complete"
    result = run_cli("sweep", "assembly_task", *SWEEP, "--out", str(out), "--jobs", "2")
    assert result.returncode == 0, result.stderr
    return out


def test_run_reports_agree_with_results_json(run_dir):
    results = json.loads((run_dir / "results.json").read_text())
    report = json.loads((run_dir / "report.json").read_text())
    assert report["task"] == results["task"] and report["speeds"] == [results["speed"]]
    by_name = {row["controller"]: row for row in report["rows"]}
    assert set(by_name) == set(results["controllers"])
    for name, metrics in results["controllers"].items():
        row = by_name[name]
        assert row["cycle_time_s"] == metrics["cycle_time_s"]
        assert row["cycles_per_hour"] == pytest.approx(3600 / metrics["cycle_time_s"])
        assert row["fine_max_error_mm"] == metrics["fine_max_error_mm"]
        assert row["place_error_mm"] == metrics["place_error_mm"]
    markdown = (run_dir / "report.md").read_text()
    assert all(name in markdown for name in results["controllers"]) and "cycles/h" in markdown


def test_csv_parses_one_row_per_speed_and_controller(run_dir):
    rows = list(csv.DictReader(io.StringIO((run_dir / "metrics.csv").read_text())))
    results = json.loads((run_dir / "results.json").read_text())
    assert len(rows) == len(results["controllers"])
    for row in rows:
        assert float(row["cycle_time_s"]) == pytest.approx(results["controllers"][row["controller"]]["cycle_time_s"])
        assert float(row["speed"]) == 2.0


def test_plot_is_a_real_png(run_dir):
    path = run_dir / "cycle_time_vs_precision.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 400
    assert np.std(image[..., :3]) > 0.05  # not a blank canvas


def test_report_states_one_precision_and_the_cycle_split_saturation_failures_and_steps(run_dir):
    results = json.loads((run_dir / "results.json").read_text())
    report = json.loads((run_dir / "report.json").read_text())
    markdown = (run_dir / "report.md").read_text()
    assert markdown.count("**Precision** (one definition throughout") == 1 and "within tolerance" not in markdown
    assert (
        "`rerun recording.rrd`" in markdown
        and "- payload: The part (peg" in markdown
        and "world: **realistic**" in markdown
    )
    for name, m in results["controllers"].items():
        row = (
            f"| 2 | 2 / 2 | {name} | {m['cycle_time_s']:.3f} | {m['motion_time_s']:.3f} | {m['settle_time_s']:.3f} | "
            f"{m['dwell_time_s']:.3f} |"
        )
        assert row in markdown, row
        assert f"{m['peak_effort_ratio']:.2f}" in markdown.split(row)[1].splitlines()[0]
        if m["failure"]:
            assert f"- {name} at speed 2: {m['failure']}" in markdown
        if m["peak_effort_ratio"] > 1:
            assert f"- **{name}** at speed 2: up to {m['peak_effort_ratio']:.2f}× the limit" in markdown
        steps = markdown.split(f"### {name}, speed 2")[1].split("###")[0]
        for step in m["steps"]:
            assert f"| {step['step']} | {step['kind']} | {step['name']} |" in steps
    # the same definition in the equal-precision table: a value exactly where the run passes and is within P
    for level, by_controller in report["throughput_at_precision"].items():
        for name, value in by_controller.items():
            m = results["controllers"][name]
            assert (value is not None) == (m["success"] and m["fine_max_error_mm"] <= float(level)), (level, name)
    assert any(not m["success"] for m in results["controllers"].values())  # pd at 20 rad/s: the failure case is tested


def test_plot_marks_failed_runs_and_draws_distinguishable_precision_levels(run_dir):
    from csm_pipeline.reports.documents import FAILED_MARKER, cycle_time_figure
    from csm_pipeline.reports.throughput import summary

    result = summary([read_result(run_dir / "results.json", RunResult)])
    figure, axes = cycle_time_figure(result)
    failed = [line for line in axes.get_lines() if line.get_marker() == FAILED_MARKER]
    expected = [(r.cycle_time_s, r.fine_max_error_mm) for r in result["rows"] if not r.meets_tolerance]
    assert sorted((float(line.get_xdata()[0]), float(line.get_ydata()[0])) for line in failed) == sorted(expected)
    levels = [line for line in axes.get_lines() if (line.get_label() or "").startswith("precision level")]
    assert len(levels) >= 2
    assert len({line.get_color() for line in levels}) == len(levels)  # no two levels alike
    assert all(line.get_linestyle() != "-" for line in levels)  # and none drawn like a controller's curve
    from matplotlib import pyplot

    pyplot.close(figure)


def test_report_command_regenerates_identical_files(run_dir):
    before = {name: (run_dir / name).read_bytes() for name in REPORT_FILES if name.endswith((".md", ".json", ".csv"))}
    for name in before:
        (run_dir / name).unlink()
    result = run_cli("report", str(run_dir))
    assert result.returncode == 0, result.stderr
    for name, content in before.items():
        assert (run_dir / name).read_bytes() == content, name


def test_sweep_covers_every_speed_and_controller(complete_sweep):
    report = json.loads((complete_sweep / "report.json").read_text())
    assert report["speeds"] == [1.5, 2.0]
    assert {(r["speed"], r["controller"]) for r in report["rows"]} == {
        (s, c) for s in (1.5, 2.0) for c in ("computed-torque", "pd")
    }
    assert set(report["time_optimal_bound_s"]) == {"1.5", "2.0"}
    for row in report["rows"]:
        assert row["cycle_time_s"] >= report["time_optimal_bound_s"][str(row["speed"])] - 1e-9


def test_interrupted_sweep_resumes_with_only_the_missing_runs(tmp_path, complete_sweep):
    out = tmp_path / "interrupted"
    free = out / "results" / "speed_1.5" / "computed-torque.json"  # the one job that may finish
    code, lines = interrupt_held(
        HELD_SWEEP,
        ["1.5", "computed-torque", "sweep", "assembly_task", *SWEEP, "--out", str(out), "--jobs", "2"],
        signals=1,
    )  # once the free job's result is saved
    assert code == 130, lines
    assert len(lines) == 1 and lines[0].startswith("interrupted:"), lines  # no worker's traceback
    assert sorted((out / "results").glob("*/*.json")) == [free]
    stamp = free.stat().st_mtime_ns
    stale = out / "logs" / "speed_2.0" / ".pd.npz.x1y2z3.tmp"  # as a worker killed mid-write leaves it
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_bytes(b"half")

    resumed = run_cli("sweep", "assembly_task", *SWEEP, "--out", str(out), "--jobs", "1")
    assert resumed.returncode == 0, resumed.stderr
    assert "3 runs done, 1 already saved" in resumed.stdout
    assert free.stat().st_mtime_ns == stamp
    assert not list(out.rglob("*.tmp")) and not (out / LOCK_FILE).exists()
    assert (out / "report.json").read_text() == (complete_sweep / "report.json").read_text()
    assert (out / "metrics.csv").read_text() == (complete_sweep / "metrics.csv").read_text()


@pytest.mark.parametrize("recorded_in", ["setup file", "saved run"])
def test_a_sweep_whose_saved_runs_had_another_table_is_refused(tmp_path, complete_sweep, recorded_in):
    out = tmp_path / "stale"
    shutil.copytree(complete_sweep, out)
    if recorded_in == "setup file":  # as another csm-pipeline resolved the defaults
        source = out / SETUP_FILE
        setup = json.loads(source.read_text())
        assert setup["seeds"]["0"]["levels"] == 4 and setup["seeds"]["0"]["table_dims"]
        setup["seeds"]["0"]["levels"] = 9
        source.write_text(json.dumps(setup))
    else:  # a directory saved before the setup file: each run records its table
        (out / SETUP_FILE).unlink()
        source = out / "results" / "speed_1.5" / "computed-torque.json"
        record = json.loads(source.read_text())
        record["run"]["table"]["levels"] = 9
        source.write_text(json.dumps(record))
    files = {path: path.stat().st_mtime_ns for path in out.rglob("*") if path.is_file()}
    assert_usage_error(
        run_cli("sweep", "assembly_task", *SWEEP, "--out", str(out), "--jobs", "1"),
        f"{source}: seeds.0.levels = 4",
        "ran its saved runs with 9",
        "use another --out",
    )
    assert {path: path.stat().st_mtime_ns for path in out.rglob("*") if path.is_file()} == files


@pytest.mark.parametrize("saved", [False, True])
def test_a_job_that_saved_nothing_takes_its_claim_and_setup_back(tmp_path, saved):
    out = tmp_path / "given"
    out.mkdir()
    with pytest.raises(RuntimeError), claimed_directory(out, SWEEP_FILE, {"run": {}}, "sweep", ()) as directory:
        check_setup(directory, {"seeds": {"0": {"levels": 16}}}, "sweep")
        if saved:
            (directory / "results").mkdir()
            (directory / "results" / "job.json").write_text("{}")
        raise RuntimeError("a refusal found late")
    left = sorted(path.name for path in out.iterdir())
    assert left == (sorted(["results", SETUP_FILE, SWEEP_FILE]) if saved else [])


def test_a_sweep_saved_before_its_setup_file_resumes_and_records_it(tmp_path, complete_sweep):
    out = tmp_path / "older"
    shutil.copytree(complete_sweep, out)
    setup = (out / SETUP_FILE).read_text()
    (out / SETUP_FILE).unlink()
    resumed = run_cli("sweep", "assembly_task", *SWEEP, "--out", str(out), "--jobs", "1")
    assert resumed.returncode == 0, resumed.stderr
    assert "0 runs done, 4 already saved" in resumed.stdout
    assert (out / SETUP_FILE).read_text() == setup


@pytest.mark.parametrize(
    "command",
    [
        ("run", "assembly_task", "--controller", "pd", "--levels", "4", "--no-record"),
        ("sweep", "assembly_task", "--speeds", "2", "--controller", "pd", "--levels", "4"),
        ("tune", "assembly_task", "--precision", "1", "--controller", "pd", "--levels", "4"),
    ],
)
def test_a_directory_another_job_holds_is_refused(tmp_path, command):
    out = tmp_path / "busy"
    out.mkdir()
    with directory_lock(out, "sweep"):
        assert_usage_error(
            run_cli(*command, "--out", str(out)),
            str(out),
            "in use by another csm-pipeline job",
            f"sweep, pid {os.getpid()}",
        )
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]
    assert list(out.iterdir()) == []


def test_a_lock_file_its_dead_owner_left_is_no_obstacle(tmp_path):
    (tmp_path / LOCK_FILE).write_text("sweep, pid 999999\n")  # a killed job's file: nobody holds its lock
    with directory_lock(tmp_path, "run"):
        assert (tmp_path / LOCK_FILE).read_text() == f"run, pid {os.getpid()}\n"
    assert not (tmp_path / LOCK_FILE).exists()


@pytest.mark.parametrize(
    "change, fragment",
    [
        (lambda r: r.pop("format_version"), "format_version None"),
        (lambda r: r.update(format_version=0), "format_version 0"),
        (
            lambda r: next(iter(r["controllers"].values())).update(cycle_time_s="fast"),
            "not what this csm-pipeline writes",
        ),
        (lambda r: next(iter(r["controllers"].values())).pop("success"), "not what this csm-pipeline writes"),
        (lambda r: r.update(controllers={"pd": [1, 2]}), "not a csm-pipeline results file"),
    ],
)
def test_report_on_results_of_another_version_or_shape_is_a_one_line_error(tmp_path, run_dir, change, fragment):
    results = json.loads((run_dir / "results.json").read_text())
    change(results)
    (tmp_path / "results.json").write_text(json.dumps(results))
    assert_usage_error(run_cli("report", str(tmp_path)), fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_resuming_with_other_settings_is_refused(complete_sweep):
    result = run_cli(
        "sweep", "assembly_task", "--speeds", "1.5", "--controller", "pd", "--levels", "4", "--out", str(complete_sweep)
    )
    assert_usage_error(result, "sweep.json")


@pytest.mark.parametrize("speeds", ["a,b", "0,1", "1,1"])
def test_bad_speeds_are_one_line_errors(tmp_path, speeds):
    assert_usage_error(run_cli("sweep", "assembly_task", "--speeds", speeds, "--out", str(tmp_path / "s")), "speeds")


def test_report_on_a_directory_without_results_is_a_one_line_error(tmp_path):
    assert_usage_error(run_cli("report", str(tmp_path)), str(tmp_path))


@pytest.mark.parametrize("content", ["{}", "[1, 2]", '{"task": "x", "speeds": [1], "runs": []}'])
def test_report_on_a_malformed_results_file_is_a_one_line_error(tmp_path, content):
    (tmp_path / "results.json").write_text(content)
    assert_usage_error(run_cli("report", str(tmp_path)), str(tmp_path))


def test_report_reads_a_sweep_results_json_without_its_folders(tmp_path, complete_sweep):
    (tmp_path / "results.json").write_text((complete_sweep / "results.json").read_text())
    result = run_cli("report", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "report.json").read_text() == (complete_sweep / "report.json").read_text()


def test_a_sweep_never_takes_over_a_run_directory(run_dir):
    before = (run_dir / "results.json").read_bytes()
    assert_usage_error(
        run_cli(
            "sweep", "assembly_task", "--speeds", "2", "--controller", "pd", "--levels", "4", "--out", str(run_dir)
        ),
        "results.json",
    )
    assert (run_dir / "results.json").read_bytes() == before


def test_a_sweep_with_a_fixed_fine_speed_sweeps_the_gross_moves_only(tmp_path):
    out = tmp_path / "fine-fixed"
    result = run_cli(
        "sweep",
        "assembly_task",
        "--speeds",
        "1,2",
        "--fine-speed",
        "1.5",
        "--controller",
        "pd",
        "--levels",
        "3",
        "--world",
        "ideal",
        "--jobs",
        "1",
        "--no-record",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["speed"], r["gross_speed"], r["fine_speed"]) for r in runs] == [(1.0, 1.0, 1.5), (2.0, 2.0, 1.5)]
    both = run_cli(
        "sweep",
        "assembly_task",
        "--speeds",
        "1,2",
        "--gross-speed",
        "1",
        "--fine-speed",
        "2",
        "--out",
        str(tmp_path / "both"),
    )
    assert_usage_error(both, "--gross-speed/--fine-speed")
    assert not (tmp_path / "both").exists()


@pytest.mark.parametrize("tty", [True, False])
def test_sweep_progress_shows_runs_the_last_job_and_an_eta_on_a_terminal_only(tty):
    from csm_pipeline.cli import _ProgressBar

    stream = Terminal() if tty else io.StringIO()
    with _ProgressBar("sweep", stream=stream) as bar:
        bar(0, 4, "")
        bar(1, 4, "speed 1 csm")
        bar(2, 4, "speed 1 pd")
    text = stream.getvalue()
    if not tty:
        assert text == ""
        return
    assert "sweep" in text and "2/4" in text and "speed 1 pd" in text


@pytest.mark.parametrize(
    "command, recorder",
    [
        (("sweep", "assembly_task", *SWEEP, "--jobs", "1"), "record_sweep"),  # resumed: every run already saved
        (("run", "assembly_task", "--controller", "pd", "--levels", "4", "--jobs", "1"), "record_run"),
    ],
    ids=["sweep", "run"],
)
def test_the_recording_is_written_while_the_job_still_holds_its_directory(
    tmp_path, complete_sweep, monkeypatch, command, recorder
):
    import shutil

    from click.testing import CliRunner

    import csm_pipeline.recording
    from csm_pipeline.cli import cli

    out = tmp_path / "out"
    if command[0] == "sweep":
        shutil.copytree(complete_sweep, out)
    holders: list[str] = []

    def record(*args, **kwargs) -> Path:
        path = args[-1]
        holders.append((path.parent / LOCK_FILE).read_text())
        return path

    monkeypatch.setattr(csm_pipeline.recording, recorder, record)
    result = CliRunner().invoke(cli, [*command, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert holders == [f"{command[0]}, pid {os.getpid()}\n"]
    assert not (out / LOCK_FILE).exists()
