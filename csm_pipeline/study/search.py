"""The speed search of ``tune``: the gross and fine speed factors of the shortest passing cycle at a precision.

Pure Python, no simulation: :func:`speed_search` is a generator that yields the batches of (gross, fine) speed
pairs it needs evaluated and is sent back their :class:`Outcome` s, so a scheduler can run the batches of
several controllers' searches side by side. A point is **ok** when the run passes (every move settles within
its tolerance) and its fine-move max tracking error is within the precision.

1. **Bracket** (one batch): one speed for both kinds of move, on a grid doubling from ``min_speed`` up to
   ``max_speed`` (``max_speed`` always included). Error need not be monotonic in speed, so the whole grid runs:
   s is the fastest ok grid speed.
2. **Fine speed**: with the gross moves at s, the fine speeds of the grid above s (one batch), then geometric
   bisection between the fastest ok one and the grid speed above it until the two are within ``rel_tol``
   (2 %): the fastest ok fine speed f.
3. **Gross speed**: the same for the gross moves with the fine moves at f: gross moves may run as fast as they
   settle.
4. The answer is the ok point with the shortest cycle among every run made (usually the fastest of both).

If nothing on the grid is ok the search stops after the bracket: the precision is out of reach at these
speeds (``met`` is False). The caller verifies the answer with a fresh run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass

REL_TOL = 0.02
LOWEST_SPEED = 0.25
DEFAULT_MAX_SPEED = 4.0


@dataclass(frozen=True)
class Point:
    gross_speed: float
    fine_speed: float


@dataclass(frozen=True)
class Outcome:
    passed: bool  # every move settled within its tolerance
    fine_max_error_mm: float | None
    cycle_time_s: float
    limiting_step: str | None = None  # the fine move where the fine-move max error occurred
    samples: int = 1  # seeded worlds the figures are over (Monte Carlo: their 95th percentiles)
    success_rate: float | None = None  # the fraction of those that passed (None: one run)

    def ok(self, precision_mm: float) -> bool:
        return self.passed and self.fine_max_error_mm is not None and self.fine_max_error_mm <= precision_mm


@dataclass(frozen=True)
class SearchResult:
    met: bool  # some point was ok
    best: Point | None  # the ok point with the shortest cycle
    best_outcome: Outcome | None
    hit_max_speed: bool  # the best point runs a kind of move at max_speed (the search could not go faster)
    runs: int  # points evaluated
    history: tuple[tuple[Point, Outcome], ...]


def speed_grid(min_speed: float, max_speed: float) -> tuple[float, ...]:
    """min_speed, 2·min_speed, ... below max_speed, then max_speed."""
    grid = []
    speed = min_speed
    while speed < max_speed * (1 - 1e-9):
        grid.append(speed)
        speed *= 2.0
    return (*grid, max_speed)


def max_runs(min_speed: float, max_speed: float, rel_tol: float = REL_TOL) -> int:
    """The most points a search evaluates (grid, two bisections, the gross grid): a progress bar's total."""
    grid = len(speed_grid(min_speed, max_speed))
    bisection = _bisection_steps(2.0, rel_tol)
    return grid + 2 * (grid - 1 + bisection)


def _bisection_steps(ratio: float, rel_tol: float) -> int:
    return max(0, math.ceil(math.log2(math.log(ratio) / math.log1p(rel_tol))))


def speed_search(
    precision_mm: float,
    *,
    min_speed: float = LOWEST_SPEED,
    max_speed: float = DEFAULT_MAX_SPEED,
    rel_tol: float = REL_TOL,
) -> Generator[list[Point], list[Outcome], SearchResult]:
    history: list[tuple[Point, Outcome]] = []
    known: dict[Point, Outcome] = {}

    def evaluate(points: list[Point]):
        """The outcomes of ``points``; asks only for those not run yet."""
        new = [point for point in dict.fromkeys(points) if point not in known]
        if new:
            outcomes = yield new
            history.extend(zip(new, outcomes, strict=True))
            known.update(zip(new, outcomes, strict=True))
        return [known[point] for point in points]

    grid = speed_grid(min_speed, max_speed)
    outcomes = yield from evaluate([Point(s, s) for s in grid])
    ok = [k for k, o in enumerate(outcomes) if o.ok(precision_mm)]
    if not ok:
        return _result(history, precision_mm, max_speed)
    s = grid[ok[-1]]
    fine = yield from _fastest(lambda f: Point(s, f), s, grid, precision_mm, rel_tol, evaluate)
    yield from _fastest(lambda g: Point(g, fine), s, grid, precision_mm, rel_tol, evaluate)
    return _result(history, precision_mm, max_speed)


def _fastest(point_at, s: float, grid: tuple[float, ...], precision_mm: float, rel_tol: float, evaluate):
    """The fastest ok speed of one kind of move (the other held): the grid speeds above s (s is ok) in one
    batch, then bisection between the fastest ok one and the grid speed above it."""
    above = [g for g in grid if g > s]
    if not above:
        return s
    outcomes = yield from evaluate([point_at(g) for g in above])
    fastest = max((g for g, o in zip(above, outcomes, strict=True) if o.ok(precision_mm)), default=s)
    following = [g for g in above if g > fastest]
    if not following:
        return fastest
    return (yield from _bisect(point_at, fastest, following[0], precision_mm, rel_tol, evaluate))


def _bisect(point_at, lo: float, hi: float, precision_mm: float, rel_tol: float, evaluate):
    """The fastest ok speed between lo (ok) and hi (not ok), to ``rel_tol``, by geometric bisection."""
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        (outcome,) = yield from evaluate([point_at(mid)])
        if outcome.ok(precision_mm):
            lo = mid
        else:
            hi = mid
    return lo


def _result(history: list[tuple[Point, Outcome]], precision_mm: float, max_speed: float) -> SearchResult:
    ok = [(point, outcome) for point, outcome in history if outcome.ok(precision_mm)]
    if not ok:
        return SearchResult(False, None, None, False, len(history), tuple(history))
    best, outcome = min(ok, key=lambda entry: (entry[1].cycle_time_s, -entry[0].fine_speed, -entry[0].gross_speed))
    hit = max(best.gross_speed, best.fine_speed) >= max_speed * (1 - 1e-9)
    return SearchResult(True, best, outcome, hit, len(history), tuple(history))


@dataclass(frozen=True)
class GainSearchResult:
    """The gain axis of one controller's search: ``bandwidth``, the candidate chosen (None: none met the
    precision on its bracket) and ``result``, its speed search; ``searches``, every candidate's as far as it went
    (the others stop after their bracket)."""

    bandwidth: str | None
    result: SearchResult
    searches: dict[str, SearchResult]


def gain_search(
    precision_mm: float,
    candidates: tuple[str, ...],
    *,
    lower_bound: Callable[[Point], float] | None = None,
    min_speed: float = LOWEST_SPEED,
    max_speed: float = DEFAULT_MAX_SPEED,
    rel_tol: float = REL_TOL,
) -> Generator[list[tuple[str, Point]], list[Outcome], GainSearchResult]:
    """The speed search over servo bandwidths (points are yielded as (candidate, point) pairs):

    1. the first candidate's bracket (the grid of :func:`speed_search`);
    2. the other candidates' brackets, in one batch, without the grid points whose ``lower_bound`` on the cycle
       (the plan's own duration: a cycle is never shorter) is no shorter than the best ok cycle so far: they
       cannot hold the answer;
    3. the speed search of the candidate whose bracket holds the shortest ok cycle, alone, to its end (points
       run before are not run again).

    Refining one candidate instead of all keeps the cost near one speed search's."""
    if not candidates or len(set(candidates)) != len(candidates):
        raise ValueError("name each candidate bandwidth once")
    known: dict[tuple[str, Point], Outcome] = {}
    grid = [Point(g, g) for g in speed_grid(min_speed, max_speed)]

    def best_ok(c: str) -> float | None:
        cycles = [o.cycle_time_s for (name, _), o in known.items() if name == c and o.ok(precision_mm)]
        return min(cycles) if cycles else None

    def run(batch: list[tuple[str, Point]]):
        new = [key for key in dict.fromkeys(batch) if key not in known]
        if new:
            known.update(zip(new, (yield new), strict=True))

    yield from run([(candidates[0], point) for point in grid])
    bound = best_ok(candidates[0])
    yield from run(
        [
            (c, point)
            for c in candidates[1:]
            for point in grid
            if bound is None or lower_bound is None or lower_bound(point) < bound
        ]
    )
    history = {c: [(p, known[c, p]) for p in grid if (c, p) in known] for c in candidates}
    results = {c: _result(history[c], precision_mm, max_speed) for c in candidates}
    best = {c: best_ok(c) for c in candidates if best_ok(c) is not None}
    if not best:
        return GainSearchResult(None, results[candidates[-1]], results)
    chosen = min(best, key=lambda c: (best[c], candidates.index(c)))
    search = speed_search(precision_mm, min_speed=min_speed, max_speed=max_speed, rel_tol=rel_tol)
    try:
        points = next(search)
        while True:
            yield from run([(chosen, point) for point in points])
            points = search.send([known[chosen, point] for point in points])
    except StopIteration as stop:
        results[chosen] = stop.value
    return GainSearchResult(chosen, results[chosen], results)


def max_gain_runs(candidates: int, min_speed: float, max_speed: float, rel_tol: float = REL_TOL) -> int:
    """The most points :func:`gain_search` evaluates: every bracket whole, one candidate's refinement."""
    grid = len(speed_grid(min_speed, max_speed))
    return (candidates - 1) * grid + max_runs(min_speed, max_speed, rel_tol)
