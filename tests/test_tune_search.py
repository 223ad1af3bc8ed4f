"""The speed search of ``tune`` on synthetic cells whose answers are known in closed form."""

from __future__ import annotations

import math

import pytest

from csm_pipeline.study.search import DEFAULT_MAX_SPEED as MAX_SPEED
from csm_pipeline.study.search import (
    Outcome,
    gain_search,
    max_gain_runs,
    max_runs,
    speed_grid,
    speed_search,
)


def _drive(search, cell):
    """Run a search against ``cell(gross, fine) -> Outcome``; the result and the points it asked for."""
    asked = []
    try:
        batch = next(search)
        while True:
            asked.extend(batch)
            batch = search.send([cell(p.gross_speed, p.fine_speed) for p in batch])
    except StopIteration as stop:
        return stop.value, asked


def _cell(error_per_speed_mm: float, gross_settles_below: float):
    """Fine error grows linearly with the fine speed; the gross moves settle below a speed; cycle time falls
    with both speeds."""

    def cell(gross: float, fine: float) -> Outcome:
        return Outcome(
            passed=gross <= gross_settles_below,
            fine_max_error_mm=error_per_speed_mm * fine,
            cycle_time_s=6.0 / gross + 4.0 / fine,
        )

    return cell


@pytest.mark.parametrize("precision, per_speed, settle_limit", [(1.0, 0.5, 2.6), (0.3, 0.4, 3.3), (2.0, 1.0, 1.1)])
def test_the_search_finds_the_fastest_fine_and_gross_speeds_to_two_percent(precision, per_speed, settle_limit):
    result, asked = _drive(speed_search(precision), _cell(per_speed, settle_limit))
    fine_limit = precision / per_speed
    assert result.met and not result.hit_max_speed
    assert fine_limit / 1.02 <= result.best.fine_speed <= fine_limit
    assert settle_limit / 1.02 <= result.best.gross_speed <= settle_limit
    assert result.runs == len(asked) <= max_runs(0.25, MAX_SPEED)
    assert len(set(asked)) == len(asked)  # no point twice


def test_a_precision_out_of_reach_is_reported_not_raised():
    result, asked = _drive(speed_search(0.01), _cell(1.0, 4.0))
    assert not result.met and result.best is None
    assert asked and len(asked) == len(speed_grid(0.25, MAX_SPEED))  # the bracket only


def test_the_search_reports_hitting_the_speed_cap():
    result, _ = _drive(speed_search(10.0, max_speed=3.0), _cell(0.1, 10.0))
    assert result.met and result.hit_max_speed
    assert result.best.fine_speed == result.best.gross_speed == 3.0


def test_a_non_monotonic_error_is_bracketed_by_the_whole_grid():
    """An error that is bad at 1 but good again above (a resonance at 1): the grid still finds the fast ok speed,
    here the cap."""

    def cell(gross, fine):
        error = 5.0 if 0.8 < fine < 1.2 else 0.2 * fine
        return Outcome(True, error, 6.0 / gross + 4.0 / fine)

    result, _ = _drive(speed_search(1.0), cell)
    assert result.best.fine_speed == MAX_SPEED and result.hit_max_speed


@pytest.mark.parametrize("low, high", [(0.25, 4.0), (0.25, 3.0), (0.5, 0.5)])
def test_the_grid_doubles_and_ends_on_the_cap(low, high):
    grid = speed_grid(low, high)
    assert grid[0] == min(low, high) and grid[-1] == high
    assert all(math.isclose(b / a, 2.0) for a, b in zip(grid[:-2], grid[1:-1], strict=True))


def _drive_gains(search, cells):
    """Run a gain search against ``cells[candidate](gross, fine)``; the result and the (candidate, point) asked."""
    asked = []
    try:
        batch = next(search)
        while True:
            asked.extend(batch)
            batch = search.send([cells[c](p.gross_speed, p.fine_speed) for c, p in batch])
    except StopIteration as stop:
        return stop.value, asked


@pytest.mark.parametrize("stiff_error", [0.2, 0.45])
def test_the_gain_search_refines_the_bandwidth_with_the_shortest_ok_bracket(stiff_error):
    """A stiff servo tracks better (less error per unit speed); the search picks it from the brackets alone,
    refines only it, and finds its own closed-form answer."""
    cells = {"20": _cell(1.0, 2.6), "max": _cell(stiff_error, 2.6), "0.5max": _cell(0.6, 2.6)}
    result, asked = _drive_gains(gain_search(1.0, ("20", "0.5max", "max")), cells)
    alone, _ = _drive(speed_search(1.0), cells["max"])
    assert result.bandwidth == "max" and result.result.best == alone.best
    grid = len(speed_grid(0.25, MAX_SPEED))
    assert [c for c, _ in asked].count("20") == grid and [c for c, _ in asked].count("0.5max") == grid
    assert len(asked) == 2 * grid + alone.runs <= max_gain_runs(3, 0.25, MAX_SPEED)
    assert result.searches["20"].runs == grid and result.searches["max"] is result.result


def test_the_gain_search_reports_no_bandwidth_when_none_meets_the_precision():
    cells = {"20": _cell(5.0, 2.6), "max": _cell(4.0, 2.6)}
    result, asked = _drive_gains(gain_search(0.1, ("20", "max")), cells)
    assert result.bandwidth is None and not result.result.met
    assert len(asked) == 2 * len(speed_grid(0.25, MAX_SPEED))


def test_the_gain_search_skips_grid_points_a_lower_bound_rules_out():
    """The first candidate's best ok cycle bounds the others' brackets: a point whose cycle cannot be shorter (its
    lower bound is not) is never run, and the answer is the one the whole search finds."""
    cells = {"max": _cell(0.2, 2.6), "20": _cell(1.0, 2.6)}

    def bound(point):
        return 0.9 * (6.0 / point.gross_speed + 4.0 / point.fine_speed)  # below every cycle of the cells

    pruned, asked = _drive_gains(gain_search(1.0, ("max", "20"), lower_bound=bound), cells)
    whole, _ = _drive_gains(gain_search(1.0, ("max", "20")), cells)
    assert pruned.bandwidth == whole.bandwidth == "max" and pruned.result.best == whole.result.best
    best_bracket = min(o.cycle_time_s for p, o in whole.searches["max"].history[:5] if o.ok(1.0))
    ran = [p for c, p in asked if c == "20"]
    assert ran and all(bound(p) < best_bracket for p in ran)
    assert len(ran) < len(speed_grid(0.25, MAX_SPEED))
