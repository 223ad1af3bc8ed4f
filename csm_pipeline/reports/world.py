"""The world and servo a run used, and what its controllers knew of the part, as report text (markdown lines,
no file I/O)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from csm_pipeline.study.models import DATASHEET, ModelSummary
from csm_pipeline.study.results import PayloadSummary, RunResult, ServoSettings
from csm_pipeline.world.task_analysis import WorldSummary


def _per_joint(values) -> str:
    if isinstance(values, Mapping):
        values = list(values.values())
    return ", ".join("–" if v is None or not math.isfinite(v) else f"{v:.3g}" for v in values)


def world_lines(world: WorldSummary | None, servo: ServoSettings | None) -> list[str]:
    """Markdown bullet lines: the world profile, model error, drive resonances, integration step; the servo."""
    lines = []
    if world is not None:
        lines.append(
            f"- world: **{world.profile}**, model error {world.model_error:g} (seed {world.seed}); "
            + (
                "rigid plant, exact sensing, no delay"
                if world.profile == "ideal"
                else "flexible drives, motor-side friction, motor encoders, one period of delay, current loop"
            )
        )
        if world.lowest_resonance_hz:
            lines.append(
                f"- lowest locked-motor resonance over the task (Hz, per joint): "
                f"{_per_joint(world.lowest_resonance_hz)}; integration step {world.time_step_s * 1e6:.0f} µs"
            )
        if world.drive_factors:
            lines.append(
                "- the world's drives against the datasheet's (factor ranges over the joints): "
                + ", ".join(
                    f"{name} {min(v.values()):.2f}–{max(v.values()):.2f}" for name, v in world.drive_factors.items()
                )
                + f" (friction error {world.friction_error:g}); the controllers know the datasheet's"
            )
    if servo is not None:
        lines.append(
            f"- servo: the one gain rule, damping {servo.damping:g}, period {servo.period_s * 1e3:g} ms; "
            f"max: {servo.max_rule}"
        )
        for name, c in servo.controllers.items():
            terms = ", ".join(c.model_terms) or "none"
            lines.append(
                f"- {name}: bandwidth {c.bandwidth} = {_per_joint(c.bandwidth_rad_s)} rad/s per joint "
                f"(max {_per_joint(c.max_bandwidth_rad_s)}), gain margin ×{_per_joint(c.gain_margin)} "
                f"(– beyond 10⁴); models: {terms}"
            )
    return lines


def model_line(model: ModelSummary | None) -> str:
    """What the controllers were built from, in one line (a result from before ``--model``: the datasheet)."""
    if model is None or model.model == DATASHEET:
        return "- controllers' model: the datasheet (the task's robot)"
    world = model.identified_on
    where = (
        ""
        if world is None
        else f", identified on the {world['profile']} world (model error {world['model_error']:g}, seed "
        f"{world['seed']})"
    )
    return f"- controllers' model: {model.model}{where}; the world: the datasheet arm with its model error"


def payload_line(payload: PayloadSummary | None) -> str:
    """What the controllers knew of the part ('' for results that do not say)."""
    if payload is None:
        return ""
    if payload.part is None:
        return "The task carries no part."
    if payload.knowledge == "none":
        return (
            f"The part ({payload.part}, {payload.mass_kg:g} kg) is not declared: every controller models the bare arm."
        )
    error = "" if not payload.error else f" with its mass and inertia off by {payload.error:+.0%}"
    users = ", ".join(payload.compensated_by) or "none of the controllers run"
    return (
        f"The part ({payload.part}, {payload.mass_kg:g} kg) is declared at grasp{error}; it is compensated by "
        f"{users} (csm-1978's table has no payload terms; pd has no model)."
    )


def world_text(run: RunResult) -> str:
    return (
        "\n".join(
            ["# World", "", *world_lines(run.world, run.servo), model_line(run.model), "", payload_line(run.payload)]
        )
        + "\n"
    )
