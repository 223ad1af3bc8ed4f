"""Monte Carlo over model error: statistics over the seeded worlds of a sweep or a tune point (pure).

Input: per seed, the run results of a sweep (one :class:`~.results.RunResult` per speed), as
``sweep --model-error-samples K`` saves them. Per (controller, speed) over the K seeds:

* **success rate**: the fraction of seeds whose run passed (every move settled within its tolerance).
* **median and 95th percentile** of the cycle time and of the fine-move max tracking error, by the
  **nearest-rank** definition: the p-th percentile of K values is the ⌈p·K/100⌉-th smallest. It is always a
  value some seed reached, and at least p % of the seeds are at or below it — "passes on 95 % of arms" read
  literally (numpy's default, linear interpolation, would report a value between two seeds that fewer than
  95 % may meet). A run that did not pass counts as +∞ in both (its cycle is not a cycle that works, its error
  not a precision reached): a percentile that lands on one is None, "not reached on p % of arms". For K = 20 the
  95th percentile is the 19th smallest, for K = 10 the largest; the median of an even K is the lower middle
  value. ``p95_seed`` names the seed at that rank (the arm to look at: ``run --seed N`` reproduces it; None where the
  percentile is not reached).
* **frontier at the 95th percentile**, per controller: the speeds whose (95th-percentile cycle time,
  95th-percentile fine error) no other speed beats in both (each percentile taken on its own: a seed at the
  95th percentile of one need not be at that of the other).
"""

from __future__ import annotations

import math

from csm_pipeline.execution.metrics import ControllerMetrics
from csm_pipeline.study.results import RunResult

PERCENTILE = 95


MEDIAN = 50


METHOD = (
    "nearest rank: the p-th percentile of K seeds is the ceil(p*K/100)-th smallest value (at least p % of "
    "the seeds are at or below it); a run that did not pass counts as +infinity (a percentile landing on "
    "one is null)"
)


def rank(count: int, percent: int) -> int:
    """The nearest rank ⌈percent·count/100⌉ (1-based; integer arithmetic, so no rounding at the boundary)."""
    if count < 1 or not 0 < percent <= 100:
        raise ValueError(f"no {percent}th percentile of {count} values")
    return -(-percent * count // 100)


def ranked(by_seed: dict[int, float], percent: int) -> tuple[float | None, int]:
    """The percentile of the seeds' values and the seed at that rank (ties: the lowest seed)."""
    ordered = sorted(by_seed.items(), key=lambda item: (item[1], item[0]))
    seed, value = ordered[rank(len(ordered), percent) - 1]
    return (None if math.isinf(value) else value), seed


def point_statistics(metrics_by_seed: dict[int, ControllerMetrics]) -> dict:
    """The statistics of one (controller, speed) over its seeds' metrics."""
    passed = {seed: bool(m.success) for seed, m in metrics_by_seed.items()}
    cycle = {seed: float(m.cycle_time_s) if passed[seed] else math.inf for seed, m in metrics_by_seed.items()}
    error = {
        seed: (m.fine_max_error_mm if m.fine_max_error_mm is not None else math.inf) if passed[seed] else math.inf
        for seed, m in metrics_by_seed.items()
    }
    out = {"samples": len(passed), "passed": sum(passed.values()), "success_rate": sum(passed.values()) / len(passed)}
    for name, values in (("cycle_time_s", cycle), ("fine_max_error_mm", error)):
        median, _ = ranked(values, MEDIAN)
        p95, seed = ranked(values, PERCENTILE)
        out[name] = {"median": median, "p95": p95, "p95_seed": None if p95 is None else seed}
    return out


def statistics(samples: dict[int, list[RunResult]]) -> dict:
    """Everything the Monte Carlo report shows, JSON-ready: per (controller, speed) the statistics, and per
    controller the frontier at the 95th percentile."""
    if not samples:
        raise ValueError("no samples")
    seeds = sorted(samples)
    first = samples[seeds[0]]
    speeds = sorted({run.speed for runs in samples.values() for run in runs})
    controllers = list(dict.fromkeys(name for run in first for name in run.controllers))
    by_point: dict[tuple[str, float], dict[int, ControllerMetrics]] = {}
    shape: dict[float, RunResult] = {}
    for seed in seeds:
        for run in samples[seed]:
            shape.setdefault(run.speed, run)
            for name, metrics in run.controllers.items():
                by_point.setdefault((name, run.speed), {})[seed] = metrics
    points = []
    for name in controllers:
        for speed in speeds:
            if (name, speed) in by_point:
                run = shape[speed]
                points.append(
                    {
                        "controller": name,
                        "speed": speed,
                        "gross_speed": run.gross_speed,
                        "fine_speed": run.fine_speed,
                        "seeds": sorted(by_point[name, speed]),
                        **point_statistics(by_point[name, speed]),
                    }
                )
    world = first[0].world
    return {
        "task": first[0].task,
        "robot": first[0].robot,
        "world": world.profile,
        "model_error": world.model_error,
        "seeds": seeds,
        "percentile": PERCENTILE,
        "percentile_method": METHOD,
        "points": points,
        "frontier_p95": {name: frontier([p for p in points if p["controller"] == name]) for name in controllers},
    }


def frontier(points: list[dict]) -> list[dict]:
    """The points whose 95th-percentile (cycle time, fine error) no other point beats in both, by cycle time."""
    reached = sorted(
        (p["cycle_time_s"]["p95"], p["fine_max_error_mm"]["p95"], p["speed"])
        for p in points
        if p["cycle_time_s"]["p95"] is not None and p["fine_max_error_mm"]["p95"] is not None
    )
    out, best = [], math.inf
    for cycle, error, speed in reached:
        if error < best:
            out.append({"speed": speed, "cycle_time_s": cycle, "fine_max_error_mm": error})
            best = error
    return out


def seed_rows(samples: dict[int, list[RunResult]]) -> list[dict]:
    """One row per (controller, speed, seed): the saved figures the statistics are computed from."""
    rows = []
    for seed in sorted(samples):
        for run in sorted(samples[seed], key=lambda r: r.speed):
            for name, m in run.controllers.items():
                rows.append(
                    {
                        "controller": name,
                        "speed": run.speed,
                        "gross_speed": run.gross_speed,
                        "fine_speed": run.fine_speed,
                        "seed": seed,
                        "success": bool(m.success),
                        "cycle_time_s": m.cycle_time_s,
                        "fine_max_error_mm": m.fine_max_error_mm,
                    }
                )
    return sorted(rows, key=lambda r: (r["controller"], r["speed"], r["seed"]))
