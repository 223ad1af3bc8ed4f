"""``run --resolution K``: each controller's headline run again on worlds that differ by physically nothing."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.errors import ConfigError
from csm_pipeline.reports.run_table import resolution_lines, run_verdict
from csm_pipeline.robots import load_robot
from csm_pipeline.study import jobs
from csm_pipeline.study.requests import RunRequest, SweepRequest, TuneRequest
from csm_pipeline.study.results import ResolutionRuns
from csm_pipeline.study.run import run_experiment
from csm_pipeline.world import WorldConfig, resolution_changes
from csm_pipeline.world.truth import truth_plant

FAST = dict(task="assembly_task", speed=2.0, controllers=("csm", "computed-torque"), levels=4)


def test_the_changes_start_from_the_world_itself_and_alternate():
    assert resolution_changes(1) == (0.0,)
    assert resolution_changes(5) == pytest.approx((0.0, 1e-6, -1e-6, 2e-6, -2e-6), abs=1e-18)
    assert len(set(resolution_changes(21))) == 21


@pytest.mark.parametrize("change", [1e-6, -2e-6, 1e-3])
def test_a_changed_world_scales_its_drawn_coulomb_friction_and_nothing_else(change):
    robot = load_robot("stanford_arm")
    config = WorldConfig("realistic", model_error=0.1, seed=3, friction_error=0.3)
    seed_world, changed = truth_plant(robot, config), truth_plant(robot, replace(config, friction_change=change))
    np.testing.assert_allclose(
        changed.drive.coulomb_friction, seed_world.drive.coulomb_friction * (1.0 + change), rtol=1e-15
    )
    for name in ("motor_inertia", "stiffness", "damping", "viscous_friction", "gear_ratio", "encoder_counts_per_rev"):
        np.testing.assert_array_equal(getattr(changed.drive, name), getattr(seed_world.drive, name))
    for drawn, seeds in zip(changed.perturbations, seed_world.perturbations, strict=True):
        assert (drawn.mass_factor, drawn.inertia_factor) == (seeds.mass_factor, seeds.inertia_factor)
        np.testing.assert_array_equal(drawn.com_shift_m, seeds.com_shift_m)


@pytest.mark.parametrize("change", [2e-3, -0.5, float("nan"), True, "1e-6"])
def test_a_friction_change_beyond_nothing_is_refused(change):
    with pytest.raises(ConfigError, match="friction_change"):
        WorldConfig(friction_change=change).checked()


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("--resolution", "0"), "--resolution"),
        (("--resolution", "22"), "[1, 21]"),
        (("--resolution", "2", "--world", "ideal"), "realistic world"),
    ],
)
def test_bad_resolutions_are_one_line_errors(args, fragment):
    assert_usage_error(run_cli("run", "assembly_task", *args), fragment)


def test_sweeps_and_tunes_take_their_spread_from_the_monte_carlo():
    run = RunRequest(**FAST, resolution=2)
    with pytest.raises(ConfigError, match="model-error-samples"):
        SweepRequest(run, speeds=(2.0,)).validated()
    with pytest.raises(ConfigError, match="model-error-samples"):
        TuneRequest(run, precision_mm=1.0).validated()


def test_each_resolution_world_is_the_run_on_its_own_change(monkeypatch):
    """The headline runs are those of a run without --resolution, to the bit; the others run on the changes."""
    seen = []
    simulate = jobs.simulate

    def spy(plan, robot, task, law, gains, config, *rest, **options):
        seen.append(config.world.friction_change)
        return simulate(plan, robot, task, law, gains, config, *rest, **options)

    monkeypatch.setattr(jobs, "simulate", spy)
    plain = run_experiment(RunRequest(**FAST), jobs=1).result
    seen.clear()
    result = run_experiment(RunRequest(**FAST, resolution=3), jobs=1).result
    assert seen == [0.0, 1e-6, -1e-6] * 2
    assert result.controllers == plain.controllers
    for name in FAST["controllers"]:
        runs = result.resolution[name]
        assert runs.changes == (1e-6, -1e-6) and len(runs.metrics) == 2
        assert all(len(m.steps) == len(plain.controllers[name].steps) for m in runs.metrics)
    assert plain.resolution == {}


@pytest.mark.parametrize("controller, cycles", [("csm", 1), ("csm+ilc", 2)])
def test_a_resolution_world_without_a_change_repeats_the_headline_run(monkeypatch, controller, cycles):
    """A learning controller's resolution runs play the correction of its last cycle: with no change they are it."""
    monkeypatch.setattr(jobs, "resolution_changes", lambda count: (0.0,) * count)
    request = RunRequest("assembly_task", 4.0, controllers=(controller,), levels=4, cycles=cycles, resolution=2)
    result = run_experiment(request, jobs=1).result
    assert result.resolution[controller].metrics == (result.controllers[controller],)


def _with_cycles(result, cycles_s: dict[str, tuple[float, ...]]):
    """``result`` with each controller's resolution runs at the cycle times given (the rest as they ran)."""
    resolution = {}
    for name, times in cycles_s.items():
        base = result.controllers[name]
        metrics = tuple(replace(base, cycle_time_s=t) for t in times)
        resolution[name] = ResolutionRuns(tuple(1e-6 * (k + 1) for k in range(len(times))), metrics)
    return replace(result, resolution=resolution)


def test_the_verdict_ties_the_controllers_whose_ranges_overlap(monkeypatch):
    result = run_experiment(RunRequest(**FAST), jobs=1).result
    csm, ct = (result.controllers[n].cycle_time_s for n in ("csm", "computed-torque"))
    fastest, other = ("csm", "computed-torque") if csm < ct else ("computed-torque", "csm")
    low, high = sorted((csm, ct))
    # the faster's range reaches the slower's headline: tied
    tied = _with_cycles(result, {fastest: (high + 0.01,), other: (high,)})
    assert f"fastest that passes: {fastest}" in run_verdict(tied)
    assert f"within its resolution: {other}" in run_verdict(tied)
    # both ranges apart: resolved
    apart = _with_cycles(result, {fastest: (low - 0.01,), other: (high + 0.01,)})
    assert "fastest that passes" in run_verdict(apart) and "resolved" in run_verdict(apart).split(";")[0]
    lines = resolution_lines(apart)
    assert lines[0].startswith("resolution over 2 worlds") and len(lines) == 3
    assert f"{fastest}: cycle {low - 0.01:.3f}-{low:.3f} s" in "\n".join(lines)
    # one world: the verdict as before, no ranges
    assert "resolution" not in run_verdict(result) and resolution_lines(result) == []


def test_the_command_records_reports_and_regenerates_the_resolution(tmp_path):
    out = tmp_path / "run"
    result = run_cli(
        "run",
        "assembly_task",
        "--controller",
        "computed-torque",
        "--levels",
        "4",
        "--speed",
        "2",
        "--resolution",
        "2",
        "--no-record",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    assert "resolution over 2 worlds" in result.stdout and "computed-torque: cycle" in result.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["request"]["resolution"] == 2
    assert results["resolution"]["computed-torque"]["changes"] == [1e-6]
    report = (out / "report.md").read_text()
    assert "## Resolution" in report and "| 2 | computed-torque | 2 |" in report
    (out / "report.md").unlink()
    assert run_cli("report", str(out)).returncode == 0
    assert (out / "report.md").read_text() == report
