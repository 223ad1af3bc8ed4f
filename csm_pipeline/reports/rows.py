"""Plain-text tables the commands print: one row per item, a rule under the header (:func:`format_table`)."""

from __future__ import annotations


def throughput_rows(summary: dict) -> list[tuple[str, ...]]:
    """Best throughput of the passing runs per controller."""
    rows = [("controller", "best speed", "cycles/h", "cycle_s", "fine_max_mm")]
    for name, best in summary["best_throughput"].items():
        if best is None:
            rows.append((name, "-", "no passing run", "-", "-"))
        else:
            rows.append(
                (
                    name,
                    f"{best['speed']:g}",
                    f"{best['cycles_per_hour']:.0f}",
                    f"{best['cycle_time_s']:.3f}",
                    f"{best['fine_max_error_mm']:.3f}",
                )
            )
    return rows


def monte_carlo_rows(stats: dict) -> list[tuple[str, ...]]:
    """Per controller and speed: passes over the seeds, median and 95th percentile of cycle time and fine error."""

    def fmt(value):
        return "-" if value is None else f"{value:.3f}"

    rows = [("controller", "speed", "passed", "cycle_p50_s", "cycle_p95_s", "fine_p50_mm", "fine_p95_mm")]
    for p in stats["points"]:
        rows.append(
            (
                p["controller"],
                f"{p['speed']:g}",
                f"{p['passed']}/{p['samples']}",
                fmt(p["cycle_time_s"]["median"]),
                fmt(p["cycle_time_s"]["p95"]),
                fmt(p["fine_max_error_mm"]["median"]),
                fmt(p["fine_max_error_mm"]["p95"]),
            )
        )
    return rows


def joint_limit_rows(spec) -> list[tuple[str, ...]]:
    """One row per joint; SI units (rad or m for positions, and their rates; N·m or N for efforts)."""
    rows = [("joint", "type", "lower", "upper", "vel", "acc", "jerk", "effort", "armature")]
    for j in spec.joints:
        values = (
            j.position_lower,
            j.position_upper,
            j.velocity_limit,
            j.acceleration_limit,
            j.jerk_limit,
            j.effort_limit,
            j.armature,
        )
        rows.append((j.name, j.kind, *(f"{v:.4g}" for v in values)))
    return rows


def plan_rows(summary: dict) -> list[tuple[str, ...]]:
    """One row per step of a plan summary (``Plan.to_dict``), in time order; times in s."""
    rows = [
        ("step", "name", "kind", "method", "start_s", "duration_s", "bound_s", "|qd|/lim", "|qdd|/lim", "|tau|/lim")
    ]
    items = [(s["t_start_s"], s["step"], s) for s in summary["segments"]]
    items += [(e["t_start_s"], e["step"], e) for e in summary["events"]]
    for _, _, item in sorted(items, key=lambda entry: entry[:2]):
        peaks = item.get("peaks")
        ratios = (
            [f"{peaks[q]['ratio']:.3f} {peaks[q]['joint']}" for q in ("velocity", "acceleration", "torque")]
            if peaks
            else ["-"] * 3
        )
        bound = f"{item['bound_duration_s']:.4f}" if "bound_duration_s" in item else "-"
        rows.append(
            (
                str(item["step"]),
                item["name"],
                item["kind"],
                item.get("method", "-"),
                f"{item['t_start_s']:.4f}",
                f"{item['duration_s']:.4f}",
                bound,
                *ratios,
            )
        )
    return rows


def format_table(rows: list[tuple[str, ...]]) -> str:
    """Left-aligned text columns, a rule under the header row."""
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def robot_rows(specs) -> list[tuple[str, ...]]:
    """One row per robot: name, DOF, joint types, source."""
    return [("name", "DOF", "joints", "source")] + [(s.name, str(s.num_joints), s.joint_types, s.source) for s in specs]


def task_rows(summaries: list[dict]) -> list[tuple[str, ...]]:
    """One row per task summary (``Task.to_dict``): name, robot, steps by kind, title."""
    rows = [("name", "robot", "steps", "gross", "fine", "title")]
    rows += [
        (
            t["name"],
            t["robot"],
            str(t["steps"]),
            str(t["step_counts"]["gross"]),
            str(t["step_counts"]["fine"]),
            t["title"],
        )
        for t in summaries
    ]
    return rows


PLAN_BOUND_NOTE = (
    "bound: torque-limited duration (gross: time-optimal along the path; fine: the Ruckig timing with only "
    "the torque limit)"
)


def plan_title(summary: dict) -> str:
    """The line above a plan's rows: task, robot, speeds and motion time."""
    return (
        f"{summary['task']} on {summary['robot']} at speed {summary['gross_speed']:g} (gross), "
        f"{summary['fine_speed']:g} (fine): motion time {summary['motion_time_s']:.3f} s"
    )
