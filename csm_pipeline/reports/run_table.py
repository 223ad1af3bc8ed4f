"""The table ``run`` prints: one row per controller, what it knew and how stiff its servo was, and a verdict.

Model terms are abbreviated in the ``model`` column (:data:`TERM_CODES`, spelled out under the table): a row
reads "R P F T" for a controller with the rigid-body model, the declared part, and the friction and transmission
feedforward; "-" for none.
"""

from __future__ import annotations

from csm_pipeline.reports.throughput import resolution_spans
from csm_pipeline.study.results import RunResult

TERM_CODES = {
    "rigid body": "R",
    "gravity": "G",
    "diagonal inertia": "D",
    "payload": "P",
    "friction": "F",
    "transmission": "T",
    "learned correction": "L",
}
LEGEND = (
    "model: R rigid body (G + J + C), G gravity, D diagonal inertia, P payload, F friction, T transmission "
    "feedforward, L learned correction; bandwidth: the servo's per-joint range, rad/s"
)


def model_code(terms: list[str] | tuple[str, ...]) -> str:
    return " ".join(TERM_CODES.get(term, term) for term in terms) or "-"


def bandwidth_range(values) -> str:
    low, high = min(values), max(values)
    return f"{low:.3g}" if high - low <= 1e-9 * high else f"{low:.3g}-{high:.3g}"


def run_rows(result: RunResult) -> list[tuple[str, ...]]:
    """One row per controller of the run's headline metrics, its model terms and its bandwidth."""

    def fmt(value, spec=".3f"):
        return "-" if value is None else format(value, spec)

    servo = result.servo.controllers
    rows = [
        (
            "controller",
            "model",
            "bandwidth",
            "ok",
            "cycle_s",
            "motion_s",
            "settle_s",
            "fine_max_mm",
            "fine_rms_mm",
            "place_mm",
            "peak_tau/lim",
            "saturated",
        )
    ]
    for name, m in result.controllers.items():
        rows.append(
            (
                name,
                model_code(servo[name].model_terms),
                bandwidth_range(servo[name].bandwidth_rad_s),
                "yes" if m.success else "NO",
                fmt(m.cycle_time_s),
                fmt(m.motion_time_s),
                fmt(m.settle_time_s),
                fmt(m.fine_max_error_mm),
                fmt(m.fine_rms_error_mm),
                fmt(m.place_error_mm),
                fmt(m.peak_effort_ratio, ".2f"),
                fmt(100 * m.saturated_fraction, ".1f") + "%",
            )
        )
    return rows


def cycle_lines(result: RunResult) -> list[str]:
    """Per learning controller that ran more than one cycle, its first cycle beside its last (the row above)."""

    def fmt(value) -> str:
        return "-" if value is None else f"{value:.3f}"

    lines = []
    for name, cycles in result.cycles.items():
        if len(cycles) > 1:
            first, last = cycles[0], cycles[-1]
            lines.append(
                f"{name}: its row is cycle {len(cycles)} of {len(cycles)}; cycle 1 → {len(cycles)}: fine max "
                f"{fmt(first.fine_max_error_mm)} → {fmt(last.fine_max_error_mm)} mm, fine RMS "
                f"{fmt(first.fine_rms_error_mm)} → {fmt(last.fine_rms_error_mm)} mm, cycle "
                f"{first.cycle_time_s:.3f} → {last.cycle_time_s:.3f} s (the others: the same every cycle)"
            )
    return lines


def resolution_lines(result: RunResult) -> list[str]:
    """Per controller run on resolution worlds (``run --resolution K``), the range of its cycle time and fine-move
    max over them and how many passed."""
    if not result.resolution:
        return []
    some = next(iter(result.resolution.values()))
    step = max((abs(c) for c in some.changes), default=0.0)
    lines = [
        f"resolution over {len(some.changes) + 1} worlds (the motors' Coulomb friction x (1 + d), |d| <= {step:g}): "
        "each controller's range"
    ]
    for name, span in resolution_spans(result).items():
        if span.passed == 0:
            lines.append(f"  {name}: passed on none of {span.worlds}")
            continue
        lines.append(
            f"  {name}: cycle {span.cycle_s[0]:.3f}-{span.cycle_s[1]:.3f} s, fine max "
            f"{span.fine_mm[0]:.3f}-{span.fine_mm[1]:.3f} mm, passed {span.passed}/{span.worlds}"
            + ("" if span.passed == span.worlds else " (the ranges: the worlds it passed on)")
        )
    return lines


def run_verdict(result: RunResult) -> str:
    """What a newcomer can act on: the fastest controller that passes (cycle, cycles/hour, precision) and the
    most precise one that passes, or that none passes and why the first failure happened. With resolution worlds,
    each names the others that pass whose range overlaps its own: tied, to what the run resolves."""
    passing = {name: m for name, m in result.controllers.items() if m.success and m.fine_max_error_mm is not None}
    if not passing:
        name, m = next(iter(result.controllers.items()))
        return f"verdict: no controller passes ({name}: {m.failure})"
    fastest = min(passing, key=lambda name: passing[name].cycle_time_s)
    precise = min(passing, key=lambda name: passing[name].fine_max_error_mm)
    f, p = passing[fastest], passing[precise]
    ranges = resolution_spans(result) if result.resolution else {}

    def tied(name: str, figure: str) -> str:
        if not ranges:
            return ""
        own, span = getattr(ranges[name], figure), ranges[name]
        notes = []
        if len(passing) > 1:
            others = [other for other in passing if other != name and _overlap(own, getattr(ranges[other], figure))]
            notes.append(
                f"within its resolution: {', '.join(others)}" if others else "resolved: no other's range overlaps"
            )
        if span.passed < span.worlds:
            notes.append(f"it passed on {span.passed} of {span.worlds} worlds")
        return f" ({'; '.join(notes)})" if notes else ""

    line = (
        f"verdict: fastest that passes: {fastest}, {f.cycle_time_s:.3f} s per cycle "
        f"({3600.0 / f.cycle_time_s:.0f} cycles/h) at {f.fine_max_error_mm:.3f} mm{tied(fastest, 'cycle_s')}"
    )
    if precise == fastest:
        return line + "; also the most precise" + tied(precise, "fine_mm")
    return (
        line + f"; most precise: {precise}, {p.fine_max_error_mm:.3f} mm at {p.cycle_time_s:.3f} s per cycle"
        f"{tied(precise, 'fine_mm')}"
    )


def _overlap(own: tuple[float, float], other: tuple[float, float]) -> bool:
    return other[0] <= own[1] and own[0] <= other[1]
