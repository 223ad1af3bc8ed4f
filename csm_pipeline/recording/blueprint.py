"""The default blueprint stored in the recording: what a reviewer reads at a glance at 1920×1080.

Five views, the side panels collapsed, the time panel on ``aligned_time`` (each step starts at the same instant
for every controller, see :mod:`.alignment`):

* **3D scene** (left): the workspace framed from the front; the first controller's arm drawn, the others' arms
  hidden (toggle them in the blueprint panel), every controller's tool path and moving tool point shown, and
  the desired ones (the plan's, stored once) in grey;
* **tool-point error** (top right): every controller's |actual − desired| tool point (mm) with the settle
  tolerance of each step (dropping to 0 at the step boundaries), the y axis on the tolerance band;
* **torque / limit** (middle right): every joint's commanded torque over its limit, coloured by controller,
  with the ±1 limit lines; beyond them the actuator saturates;
* **summary** (bottom): the report's cycle-time-versus-precision plot (an image with real axes) beside the
  metrics table (definitions, cycle split, saturation, failures, per-step tables).

A sweep gets one tab per speed holding the first three views (only the tab on screen is drawn). Everything else
(joint positions, table cells, the per-controller metrics and step logs, the world) stays in the file, in no
view.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from csm_pipeline.recording.run import ALIGNED_TIMELINE, RunLayout

ERROR_RANGE_FACTOR = 1.6  # the error view's y range: 0 to this × the largest settle tolerance
EFFORT_RANGE = (-1.6, 1.6)  # torque / limit


def _entity(controller: str) -> str:
    """A controller's entity path, each part escaped (``csm+ilc/cycle_1``: the ``+`` is a query's operator)."""
    return "/".join(rr.escape_entity_path_part(part) for part in controller.split("/"))


def _scene_view(run: RunLayout) -> rrb.Spatial3DView:
    p = run.prefix
    lower, upper = run.workspace
    center = 0.5 * (lower + upper)
    extent = float(np.max(upper - lower))
    # a three-quarter view from +x, -y and above, far enough back to hold the workspace box
    eye = center + extent * np.array([0.75, -0.95, 0.55])
    hidden = {f"{p}/world/{_entity(c)}/robot": rrb.EntityBehavior(visible=False) for c in run.controllers[1:]}
    return rrb.Spatial3DView(
        name=f"3D: {run.controllers[0]} arm; tool paths of all" if run.controllers else "3D",
        origin=f"{p}/world",
        contents=[f"+ {p}/world/**"],
        overrides=hidden,
        eye_controls=rrb.EyeControls3D(
            kind="Orbital", position=eye.tolist(), look_target=center.tolist(), eye_up=[0.0, 0.0, 1.0]
        ),
    )


def _error_view(run: RunLayout) -> rrb.TimeSeriesView:
    p = run.prefix
    top = ERROR_RANGE_FACTOR * run.max_tolerance_mm
    return rrb.TimeSeriesView(
        name=f"tool-point error (mm) vs settle tolerance, y 0–{top:g} mm (zoom out for gross moves)",
        origin=f"{p}/",
        contents=[f"+ {p}/controllers/{_entity(c)}/tool_error_mm" for c in run.controllers]
        + [f"+ {p}/steps/tolerance_mm"],
        axis_y=rrb.ScalarAxis(range=(0.0, top), zoom_lock=False),
        plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True),
    )


def _effort_view(run: RunLayout) -> rrb.TimeSeriesView:
    p = run.prefix
    return rrb.TimeSeriesView(
        name="commanded torque / limit, every joint, coloured by controller (beyond ±1: saturated)",
        origin=f"{p}/",
        contents=[f"+ {p}/controllers/{_entity(c)}/effort_ratio" for c in run.controllers]
        + [f"+ {p}/limits/effort_ratio"],
        axis_y=rrb.ScalarAxis(range=EFFORT_RANGE, zoom_lock=False),
        plot_legend=rrb.PlotLegend(visible=False),
    )


def _run_view(run: RunLayout) -> rrb.Container:
    name = f"speed {run.speed:g}" if run.prefix else "run"
    return rrb.Horizontal(
        _scene_view(run),
        rrb.Vertical(_error_view(run), _effort_view(run), row_shares=[1.2, 1.0]),
        column_shares=[1.0, 1.6],
        name=name,
    )


def default_blueprint(runs: Sequence[RunLayout]) -> rrb.Blueprint:
    summary = rrb.Horizontal(
        rrb.Spatial2DView(name="cycle time vs precision (the report's plot)", origin="/summary/cycle_vs_precision"),
        rrb.TextDocumentView(name="metrics (report.md's tables)", origin="/summary/table"),
        column_shares=[1.0, 1.6],
        name="summary",
    )
    top = _run_view(runs[0]) if len(runs) == 1 else rrb.Tabs(*[_run_view(run) for run in runs], name="runs")
    return rrb.Blueprint(
        rrb.Vertical(top, summary, row_shares=[2.0, 1.15]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=ALIGNED_TIMELINE),
    )
