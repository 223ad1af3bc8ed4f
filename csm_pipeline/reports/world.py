"""The world and servo a run used, and what its controllers knew of the part, as report text (markdown lines,
no file I/O)."""

from __future__ import annotations

from collections.abc import Mapping


def _per_joint(values) -> str:
    if isinstance(values, Mapping):
        values = list(values.values())
    return ", ".join("–" if v is None else f"{v:.3g}" for v in values)


def world_lines(results: Mapping) -> list[str]:
    """Markdown bullet lines: the world profile, model error, drive resonances, integration step; the servo."""
    lines = []
    world = results.get("world")
    if world:
        lines.append(f"- world: **{world['profile']}**, model error {world['model_error']:g} (seed {world['seed']}); "
                     + ("rigid plant, exact sensing, no delay" if world["profile"] == "ideal" else
                        "flexible drives, motor-side friction, motor encoders, one period of delay, current loop"))
        if world.get("lowest_resonance_hz"):
            lines.append(f"- lowest locked-motor resonance over the task (Hz, per joint): "
                         f"{_per_joint(world['lowest_resonance_hz'])}; integration step {world['time_step_s'] * 1e6:.0f} µs")
    servo = results.get("servo")
    if servo:
        lines.append(f"- servo: bandwidth {servo['bandwidth_rad_s']:g} rad/s, damping {servo['damping']:g}, "
                     f"period {servo['period_s'] * 1e3:g} ms; pd-max per joint (rad/s): "
                     f"{_per_joint(servo['pd_max_bandwidth_rad_s'])} — {servo.get('pd_max_rule', '')}")
        if servo.get("gain_margin"):
            lines.append("- default servo gain margin on this world (×, per joint; – beyond 10⁴): "
                         + _per_joint(servo["gain_margin"]))
    return lines


def payload_line(payload: dict | None) -> str:
    """What the controllers knew of the part ('' for results that do not say)."""
    if payload is None:
        return ""
    if payload.get("part") is None:
        return "The task carries no part."
    if payload["knowledge"] == "none":
        return f"The part ({payload['part']}, {payload['mass_kg']:g} kg) is not declared: every controller models the bare arm."
    error = "" if not payload["error"] else f" with its mass and inertia off by {payload['error']:+.0%}"
    users = ", ".join(payload["compensated_by"]) or "none of the controllers run"
    return (f"The part ({payload['part']}, {payload['mass_kg']:g} kg) is declared at grasp{error}; it is compensated by "
            f"{users} (csm-1978's table has no payload terms; pd has no model).")


def world_text(results: Mapping) -> str:
    return "\n".join(["# World", "", *world_lines(results), "", payload_line(results.get("payload"))]) + "\n"
