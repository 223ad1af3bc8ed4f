"""Monte Carlo statistics (nearest-rank percentiles, failures as +inf) and what tune's search sees of a point
over its seeds, against hand computations on synthetic per-seed metrics."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from csm_pipeline.execution.metrics import Composition, ControllerMetrics, StepMetrics
from csm_pipeline.reports.monte_carlo import plot_figure, plot_png
from csm_pipeline.study.statistics import frontier, point_statistics, rank, statistics
from csm_pipeline.study.tune import outcome_over_seeds


def _metrics(cycle: float, error: float, success: bool = True, step: str = "lift") -> ControllerMetrics:
    """A run's metrics with the figures the statistics read (the others zero)."""
    steps = (StepMetrics(0, step, "fine", 0.0, cycle, max_error_mm=error),)
    return ControllerMetrics(
        success,
        None if success else "a move did not settle",
        cycle,
        cycle,
        0.0,
        cycle,
        0.0,
        0.0,
        error,
        error,
        None,
        None,
        0.0,
        0.0,
        None,
        (),
        None,
        steps,
        Composition(0.0, 1.0, 0.0, 0.0),
    )


@pytest.mark.parametrize(
    "count, percent, expected",
    [
        (20, 95, 19),
        (10, 95, 10),
        (100, 95, 95),
        (101, 95, 96),
        (3, 95, 3),
        (1, 95, 1),
        (20, 50, 10),
        (21, 50, 11),
        (2, 50, 1),
    ],
)
def test_nearest_rank_is_the_smallest_rank_at_or_below_which_p_percent_lie(count, percent, expected):
    assert rank(count, percent) == expected
    assert expected / count >= percent / 100 > (expected - 1) / count  # at least p %, and the smallest such


def test_twenty_seeds_with_one_failure_reach_the_95th_percentile_and_two_do_not(rng):
    errors = rng.uniform(0.2, 2.0, size=20)
    cycles = rng.uniform(8.0, 12.0, size=20)
    runs = {seed: _metrics(float(cycles[seed]), float(errors[seed]), success=seed != 7) for seed in range(20)}
    stats = point_statistics(runs)
    passing = sorted(float(errors[s]) for s in range(20) if s != 7)  # 19 values, the failure is the 20th (+inf)
    assert stats["success_rate"] == 0.95 and stats["passed"] == 19
    assert stats["fine_max_error_mm"]["p95"] == passing[18]  # the 19th smallest of 20: the largest passing one
    assert stats["fine_max_error_mm"]["median"] == passing[9]  # the 10th smallest
    assert stats["fine_max_error_mm"]["p95_seed"] == next(s for s in range(20) if errors[s] == passing[18])
    assert stats["cycle_time_s"]["p95"] == sorted(float(cycles[s]) for s in range(20) if s != 7)[18]
    # numpy's default (linear interpolation) would report a value below what 95 % of the arms meet
    finite = np.array(passing + [passing[-1]])
    assert np.percentile(finite, 95) <= passing[18]
    runs[3] = _metrics(float(cycles[3]), float(errors[3]), success=False)
    stats = point_statistics(runs)
    assert stats["success_rate"] == 0.9 and stats["fine_max_error_mm"]["p95"] is None
    assert stats["cycle_time_s"]["p95"] is None and stats["fine_max_error_mm"]["p95_seed"] is None


def test_the_frontier_keeps_the_speeds_no_other_beats_in_both():
    points = [
        {"speed": s, "cycle_time_s": {"p95": c}, "fine_max_error_mm": {"p95": e}}
        for s, c, e in ((1.0, 12.0, 0.5), (2.0, 10.0, 0.9), (3.0, 10.5, 1.2), (4.0, 9.0, None))
    ]
    assert frontier(points) == [
        {"speed": 2.0, "cycle_time_s": 10.0, "fine_max_error_mm": 0.9},
        {"speed": 1.0, "cycle_time_s": 12.0, "fine_max_error_mm": 0.5},
    ]


def _two_controllers_four_seeds() -> dict[int, list]:
    """Speeds 1 and 2 on seeds 0-3: csm passes everywhere; pd fails on seed 3 (runs with what the statistics
    read of a run result)."""

    def run(speed, seed):
        return SimpleNamespace(
            task="t",
            robot="r",
            speed=speed,
            gross_speed=speed,
            fine_speed=speed,
            world=SimpleNamespace(profile="ideal", model_error=0.1),
            controllers={
                "csm": _metrics(10.0 / speed + seed, 0.1 * speed + 0.01 * seed),
                "pd": _metrics(12.0 / speed, 1.0 + seed, success=seed < 3),
            },
        )

    return {seed: [run(1.0, seed), run(2.0, seed)] for seed in range(4)}


def test_statistics_group_the_seeds_per_controller_and_speed():
    stats = statistics(_two_controllers_four_seeds())
    assert stats["seeds"] == [0, 1, 2, 3] and len(stats["points"]) == 4
    csm = next(p for p in stats["points"] if p["controller"] == "csm" and p["speed"] == 2.0)
    assert csm["cycle_time_s"] == {"median": 6.0, "p95": 8.0, "p95_seed": 3}  # 5, 6, 7, 8: ranks 2 and 4
    pd = next(p for p in stats["points"] if p["controller"] == "pd" and p["speed"] == 1.0)
    assert pd["success_rate"] == 0.75 and pd["fine_max_error_mm"] == {"median": 2.0, "p95": None, "p95_seed": None}
    assert stats["frontier_p95"]["pd"] == []
    assert [f["speed"] for f in stats["frontier_p95"]["csm"]] == [2.0, 1.0]


def test_tune_sees_a_point_as_ok_exactly_when_95_percent_of_the_seeds_pass_within_the_precision():
    runs = {seed: _metrics(10.0 + seed, 0.5 + 0.01 * seed, step="lift" if seed < 19 else "touch") for seed in range(20)}
    outcome = outcome_over_seeds(runs)
    assert outcome.passed and outcome.samples == 20 and outcome.success_rate == 1.0
    assert outcome.fine_max_error_mm == pytest.approx(0.68) and outcome.cycle_time_s == 28.0  # the 19th of 20
    assert outcome.limiting_step == "lift" and outcome.ok(0.68) and not outcome.ok(0.67)
    runs[0] = _metrics(5.0, 5.0)  # one seed far off: the 95th percentile ignores one arm in twenty
    assert outcome_over_seeds(runs).ok(0.69)
    runs[1] = _metrics(5.0, 0.1, success=False)  # a failure is +inf: the far seed is now at the 95th percentile
    one_failure = outcome_over_seeds(runs)
    assert one_failure.passed and one_failure.success_rate == 0.95 and one_failure.fine_max_error_mm == 5.0
    runs[2] = _metrics(5.0, 0.1, success=False)  # two failures: only 90 % pass
    failed = outcome_over_seeds(runs)
    assert not failed.passed and not failed.ok(100.0) and failed.success_rate == 0.9
    assert outcome_over_seeds({None: _metrics(9.0, 0.3)}).samples == 1  # one world: the run itself


def test_one_job_at_a_time_runs_each_when_its_result_is_asked_for():
    from csm_pipeline.study.workers import InlineRunner

    ran = []
    with InlineRunner(context=None) as runner:
        for k in range(3):
            runner.submit(k, lambda context, argument: ran.append(argument) or argument * 10, k, f"job {k}")
        assert ran == []  # nothing runs at submission: the caller saves each result before the next job
        assert runner.next_finished() == (0, 0) and ran == [0]
        assert runner.next_finished() == (1, 10) and ran == [0, 1]
        assert runner.next_finished() == (2, 20) and runner.running == 0


def test_the_plot_draws_every_seed_and_both_percentiles_per_controller():
    from matplotlib import pyplot

    samples = _two_controllers_four_seeds()
    stats = statistics(samples)
    figure, axes = plot_figure(stats, samples)
    lines = {line.get_label(): line for line in axes.get_lines()}
    csm = [p for p in stats["points"] if p["controller"] == "csm"]
    for label, statistic in (("csm: median", "median"), ("csm: 95th percentile", "p95")):
        assert list(lines[label].get_xdata()) == [p["cycle_time_s"][statistic] for p in csm]
        assert list(lines[label].get_ydata()) == [p["fine_max_error_mm"][statistic] for p in csm]
    assert "pd: 95th percentile" not in lines  # pd fails on seed 3 at both speeds: not reached on 95 % of arms
    assert list(lines["pd: median"].get_ydata()) == [2.0, 2.0]
    crosses = lines["a seed's run that did not pass"]
    assert sorted(zip(crosses.get_xdata(), crosses.get_ydata(), strict=True)) == [(6.0, 4.0), (12.0, 4.0)]  # pd, seed 3
    dots = [line for line in axes.get_lines() if line.get_marker() == "." and not line.get_label().startswith("csm:")]
    assert sorted(len(line.get_xdata()) for line in dots) == [6, 8]  # pd's passing runs, and all of csm's
    pyplot.close(figure)
    assert plot_png(stats, samples)[:8] == b"\x89PNG\r\n\x1a\n"
