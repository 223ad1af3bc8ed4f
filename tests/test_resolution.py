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


@pytest.fixture(scope="module")
def two_controllers():
    return run_experiment(RunRequest(**FAST), jobs=1).result


def _made(base, figures: dict[str, list[tuple[float, float, bool]]]):
    """``base`` with each controller's runs at the (cycle s, fine-move max mm, passed) given: the headline first,
    then its resolution worlds."""
    controllers, resolution = {}, {}
    for name, runs in figures.items():
        made = [replace(base.controllers[name], cycle_time_s=c, fine_max_error_mm=f, success=ok) for c, f, ok in runs]
        controllers[name] = made[0]
        resolution[name] = ResolutionRuns(resolution_changes(len(made))[1:], tuple(made[1:]))
    return replace(base, controllers=controllers, resolution=resolution)


@pytest.mark.parametrize("cycles_meet, fines_meet", [(True, False), (False, True)])
def test_the_verdict_ties_the_controllers_whose_ranges_overlap(two_controllers, cycles_meet, fines_meet):
    """Each half of the verdict reads its own figure's ranges: one overlapping, the other apart."""
    csm_cycle, csm_fine = (7.96 if cycles_meet else 7.91), (0.45 if fines_meet else 0.48)
    ranges = {
        "csm": [(7.90, 0.50, True), (csm_cycle, csm_fine, True)],
        "computed-torque": [(7.95, 0.40, True), (7.93, 0.46, True)],
    }
    fastest, precise = run_verdict(_made(two_controllers, ranges)).split("; most precise: ")
    assert fastest.startswith("verdict: fastest that passes: csm, 7.900 s")
    assert precise.startswith("computed-torque, 0.400 mm")
    tied, apart = " (within its resolution: {})", " (resolved: no other's range overlaps)"
    assert fastest.endswith(tied.format("computed-torque") if cycles_meet else apart)
    assert precise.endswith(tied.format("csm") if fines_meet else apart)


def test_the_verdict_resolves_ranges_apart(two_controllers):
    ranges = {
        "csm": [(7.90, 0.50, True), (7.91, 0.51, True)],
        "computed-torque": [(7.95, 0.40, True), (7.96, 0.41, True)],
    }
    fastest, precise = run_verdict(_made(two_controllers, ranges)).split("; most precise: ")
    assert fastest.endswith("(resolved: no other's range overlaps)")
    assert precise.endswith("(resolved: no other's range overlaps)")
    lines = resolution_lines(_made(two_controllers, ranges))
    assert lines[0].startswith("resolution over 2 worlds") and "|d| <= 1e-06" in lines[0]
    assert lines[1:] == [
        "  csm: cycle 7.900-7.910 s, fine max 0.500-0.510 mm, passed 2/2",
        "  computed-torque: cycle 7.950-7.960 s, fine max 0.400-0.410 mm, passed 2/2",
    ]


def test_a_failed_world_is_left_out_of_the_ranges_and_said(two_controllers):
    """A failed run's figures are no draw of the cell's: counted in, its 8.0 s would tie csm with computed torque."""
    ranges = {
        "csm": [(7.90, 0.50, True), (8.00, 0.20, False)],
        "computed-torque": [(7.95, 0.40, True), (7.96, 0.41, True)],
    }
    made = _made(two_controllers, ranges)
    fastest = run_verdict(made).split("; most precise: ")[0]
    assert fastest.endswith("(resolved: no other's range overlaps; it passed on 1 of 2 worlds)")
    assert resolution_lines(made)[1] == (
        "  csm: cycle 7.900-7.900 s, fine max 0.500-0.500 mm, passed 1/2 (the ranges: the worlds it passed on)"
    )


def test_a_winner_alone_or_twice_is_said_once(two_controllers):
    alone = {
        "csm": [(7.90, 0.50, True), (7.91, 0.51, True)],
        "computed-torque": [(7.95, 0.40, False), (7.96, 0.41, True)],
    }
    verdict = run_verdict(_made(two_controllers, alone))
    assert verdict.endswith("at 0.500 mm; also the most precise") and "resolution" not in verdict
    both = {
        "csm": [(7.90, 0.40, True), (7.92, 0.41, True)],
        "computed-torque": [(7.95, 0.50, True), (7.91, 0.52, True)],
    }
    verdict = run_verdict(_made(two_controllers, both))
    assert "(within its resolution: computed-torque); also the most precise (resolved" in verdict


def test_one_world_keeps_the_verdict_as_it_was(two_controllers):
    assert "resolution" not in run_verdict(two_controllers) and "resolved" not in run_verdict(two_controllers)
    assert resolution_lines(two_controllers) == []


def test_the_command_records_reports_and_regenerates_the_resolution(tmp_path):
    out = tmp_path / "run"
    options = ("--controller", "computed-torque", "--levels", "4", "--speed", "2", "--resolution", "2")
    result = run_cli("run", "assembly_task", *options, "--no-record", "--out", str(out))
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
