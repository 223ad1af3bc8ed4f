"""The report documents of a run or sweep, rendered from :func:`~.throughput.summary` (no file I/O here).

One definition of **precision** holds in every document (and in ``tune --precision`` and the recording): a run's
precision is its ``fine_max_error_mm``, the largest distance between the desired and the actual tool point over the
trajectories of the task's fine moves (:mod:`csm_pipeline.execution.metrics`). A run **passes** when every move is
in position within its settle tolerance (the task file's ``tolerance_mm``, a bound on where the move ends) by the
controller's own reading before the timeout; it **meets precision P** when it passes and its precision is at most P
mm. The settle tolerances are never compared with the precision.

* ``report.md`` — the definitions; task, robot, the world and the payload knowledge the run used, the table;
  per speed × controller: cycle time and its motion/settle/dwell split, cycles/hour, precision, RMS and place
  error, peak effort ratio and saturated share, pass or the failure; the failures in full; the saturation;
  the shares of the cycle; best throughput; throughput at equal precision; the torque-limited bound; a per-step
  table per speed and controller; how to open the recording.
* ``report.json`` — the summary itself (keys: task, robot, table, servo, world, payload, speeds, rows,
  best_throughput, csm_gain_at_equal_precision — despite its name, the ratio of the best passing runs, each at
  its own precision —, throughput_at_precision, csm_gain_at_precision, time_optimal_bound_s, torque_floor_s,
  tolerances_mm).
* ``metrics.csv`` — one row per speed × controller (the ``rows`` of the summary, without the steps).
* ``cycle_time_vs_precision.png`` — one curve per controller across speeds: precision (mm, log scale) against
  cycle time (s); failed runs marked with a black cross; the levels P of the equal-precision table as labelled
  lines, each in its own style.
* ``error_per_cycle.png`` (:mod:`.cycles`; only when a learning controller ran more than one cycle, and
  embedded in report.md's *Cycles* section with its per-cycle table) — each learning controller's fine-move max
  and RMS error against the cycle.
"""

from __future__ import annotations

import csv
import io

from csm_pipeline.io.run_store import CYCLES_FIGURE
from csm_pipeline.reports.run_table import bandwidth_range
from csm_pipeline.reports.throughput import PRECISION_LEVELS_MM, CycleRow, Row
from csm_pipeline.reports.world import model_line, payload_line, world_lines

CSV_COLUMNS = (
    "speed",
    "gross_speed",
    "fine_speed",
    "controller",
    "cycle_time_s",
    "cycles_per_hour",
    "motion_time_s",
    "settle_time_s",
    "dwell_time_s",
    "fine_max_error_mm",
    "fine_rms_error_mm",
    "place_error_mm",
    "peak_effort_ratio",
    "saturated_fraction",
    "success",
    "meets_tolerance",
    "failure",
)
MOVE_KINDS = ("gross", "fine")
CONTROLLER_COLORS = {  # RGB, the same in the recording's views and the report's plot
    "csm": (31, 119, 180),
    "csm-1978": (23, 190, 207),
    "pd": (255, 127, 14),
    "stanford": (44, 160, 44),
    "computed-torque": (214, 39, 40),
    "csm+ilc": (148, 103, 189),
    "computed-torque+ilc": (140, 86, 75),
}
_OTHER_COLORS = [(227, 119, 194), (127, 127, 127), (188, 189, 34), (255, 152, 150)]
CYCLE_ENTRY = "/cycle_"  # the recording's name of a learning controller's cycle: ``<c>/cycle_<k>``
FIRST_CYCLE_PALE = 0.55  # the first cycle's colour: this share of the way to white, the last's at full


def controller_color(name: str) -> tuple[int, int, int]:
    """RGB of controller ``name``; a recorded cycle ``<c>/cycle_<k>`` takes ``<c>``'s, paler for the first."""
    base, _, cycle = name.partition(CYCLE_ENTRY)
    color = CONTROLLER_COLORS.get(base) or _OTHER_COLORS[sum(map(ord, base)) % len(_OTHER_COLORS)]
    if cycle == "1":
        return tuple(round(c + FIRST_CYCLE_PALE * (255 - c)) for c in color)
    return color


PRECISION_DEFINITION = (
    "**Precision** (one definition throughout, the one `tune --precision` bounds): a run's fine-move max "
    "tool-point tracking error (`fine_max_error_mm`), the largest distance between the desired and the actual "
    "tool point over the trajectories of the task's fine moves. A run **passes** when every move is in position "
    "before the 2 s timeout, decided as a cell decides it, from the controller's own reading (its encoders less "
    "the drive deflection it commands): the tool point within the move's settle tolerance (the task file's "
    "`tolerance_mm`) of its target, no actuator at its limit, at every 5 ms check for 40 ms, at most 5 mm/s on "
    "average — the settling counts in the cycle time; it **meets precision P** when it passes and its precision "
    "is at most P mm. The true tool point judges what the reading decided: a step's *true final* error is in bold"
    " where it is past the tolerance (a controller that does not model its drives' deflection believes itself in "
    "position while its links hang off it). Settle tolerances bound where a move ends, not how closely it is "
    "tracked, so a passing run's precision may exceed them."
)
RECORDING_LINE = (
    "Recording: `rerun recording.rrd` in this directory (the Rerun 0.41 viewer, e.g. the `rerun` of "
    "the environment csm-pipeline is installed in; a run made with `--no-record` has none). Its default "
    "layout shows the tool-point error and torque/limit of every controller on `aligned_time` (each "
    "step starts at the same instant for all controllers), the 3D scene, this report's plot and table."
)


def _num(value, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def _pct(value) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


def verdict(row: Row) -> str:
    """``pass``; ``fail`` when a move timed out (the run went on); ``stopped`` when the run diverged."""
    if row.meets_tolerance:
        return "pass"
    if row.failure and "settle" not in row.failure:
        return "stopped"
    return "fail"


def _motion_lines(rows: list[Row]) -> list[str]:
    """Per speed where every controller's motion took the same time, that the cycles differ by settling alone."""
    lines = []
    for speed in sorted({r.speed for r in rows}):
        at = [r for r in rows if r.speed == speed and r.motion_time_s is not None and verdict(r) != "stopped"]
        motions = [r.motion_time_s for r in at]
        if len(at) > 1 and max(motions) - min(motions) < 1e-3:
            fastest, slowest = min(at, key=lambda r: r.settle_time_s), max(at, key=lambda r: r.settle_time_s)
            lines.append(
                f"- speed {speed:g}: the motion takes {motions[0]:.3f} s for every controller that ran the whole "
                "task, so "
                f"the cycles differ by settling alone ({fastest.settle_time_s:.3f} s for "
                f"{fastest.controller} to {slowest.settle_time_s:.3f} s for {slowest.controller})"
            )
    return ["", *lines] if lines else []


def _saturation_lines(rows: list[Row]) -> list[str]:
    over = [r for r in rows if r.peak_effort_ratio is not None and r.peak_effort_ratio > 1.0]
    if not over:
        return ["No controller commanded more than its torque limits (peak |τ|/limit ≤ 1 everywhere)."]
    lines = ["Torque commanded beyond the actuators' limits (clipped to the limit before it is applied):", ""]
    for r in sorted(over, key=lambda r: -r.peak_effort_ratio):
        lines.append(
            f"- **{r.controller}** at speed {r.speed:g}: up to {r.peak_effort_ratio:.2f}× the limit; "
            f"some actuator saturated on {_pct(r.saturated_fraction)} of the control ticks"
        )
    return lines


def results_table(rows: list[Row]) -> list[str]:
    """The per speed × controller table of report.md (and of the recording's summary)."""
    lines = [
        "| speed | gross / fine | controller | cycle (s) | motion (s) | settle (s) | dwell (s) | cycles/h | "
        "precision (mm) | fine RMS (mm) | place (mm) | peak \\|τ\\|/limit | saturated | result | model | "
        "bandwidth (rad/s) |",
        "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---|---|---:|",
    ]
    for row in rows:
        peak = row.peak_effort_ratio
        bandwidth = row.bandwidth_rad_s or ()
        lines.append(
            f"| {row.speed:g} | {row.gross_speed:g} / {row.fine_speed:g} | {row.controller} | "
            f"{row.cycle_time_s:.3f} | {_num(row.motion_time_s)} | {_num(row.settle_time_s)} | "
            f"{_num(row.dwell_time_s)} | {row.cycles_per_hour:.0f} | {_num(row.fine_max_error_mm)} | "
            f"{_num(row.fine_rms_error_mm)} | {_num(row.place_error_mm)} | "
            f"{_num(peak, '.2f')}{' **saturates**' if peak is not None and peak > 1.0 else ''} | "
            f"{_pct(row.saturated_fraction)} | {verdict(row)} | "
            f"{', '.join(row.model_terms or ()) or 'none'} | "
            f"{bandwidth_range(list(bandwidth)) if bandwidth else '–'} |"
        )
    failures = [r for r in rows if not r.meets_tolerance]
    if failures:
        lines += ["", "Why runs did not pass:", ""]
        lines += [f"- {r.controller} at speed {r.speed:g}: {r.failure or 'no steps were run'}" for r in failures]
    return lines


CYCLES_NOTE = (
    "Each learning controller ran the cycle {cycles} times in one world (the same seed), carrying the "
    "feedforward correction it learned from each cycle into the next; its row in the tables above is its last "
    "cycle's (what the learned cell does). Every other controller was simulated once: nothing carries over "
    "between its cycles and its world (the model-error draw, the encoders) is seeded per run, so all its cycles "
    "are the one shown."
)


def cycle_table(cycles: list[CycleRow]) -> list[str]:
    """Markdown lines: every cycle of every learning controller, then its first cycle beside its last, then the
    figure of its error per cycle."""
    lines = [
        CYCLES_NOTE.format(cycles=max(row.cycle for row in cycles)),
        "",
        "| speed | controller | cycle | cycle (s) | precision (mm) | fine RMS (mm) | settle (s) | saturated | result |",
        "|---:|---|---:|---:|---:|---:|---:|---:|:---|",
    ]
    for row in cycles:
        lines.append(
            f"| {row.speed:g} | {row.controller} | {row.cycle} | {row.cycle_time_s:.3f} | "
            f"{_num(row.fine_max_error_mm)} | {_num(row.fine_rms_error_mm)} | {row.settle_time_s:.3f} | "
            f"{_pct(row.saturated_fraction)} | {'pass' if row.success else '**fail**'} |"
        )
    lines += ["", "First cycle → last:", ""]
    for speed, name in dict.fromkeys((row.speed, row.controller) for row in cycles):
        runs = [row for row in cycles if (row.speed, row.controller) == (speed, name)]
        first, last = runs[0], runs[-1]
        lines.append(
            f"- {name} at speed {speed:g}: precision {_num(first.fine_max_error_mm)} → "
            f"{_num(last.fine_max_error_mm)} mm, fine RMS {_num(first.fine_rms_error_mm)} → "
            f"{_num(last.fine_rms_error_mm)} mm, cycle {first.cycle_time_s:.3f} → {last.cycle_time_s:.3f} s, "
            f"settle {first.settle_time_s:.3f} → {last.settle_time_s:.3f} s (cycle 1 → {last.cycle})"
        )
    return [*lines, "", f"![fine-move max and RMS error per cycle]({CYCLES_FIGURE})"]


def resolution_table(resolution: dict) -> list[str]:
    """Per speed and controller, its range over the worlds that differ by physically nothing."""
    lines = [
        "Each controller's headline run again on worlds whose motors' Coulomb friction differs from this one's by "
        "a few millionths (`--resolution`): a figure's range over the runs that passed is what one run "
        "resolves; controllers whose ranges overlap are tied to it.",
        "",
        "| speed | controller | worlds | passed | cycle (s) | fine-move max (mm) |",
        "|---:|---|---:|---:|---|---|",
    ]
    for speed, by_controller in resolution.items():
        for name, span in by_controller.items():
            cycle, fine = (
                "–" if value is None else f"{value[0]:.3f}–{value[1]:.3f}" for value in (span.cycle_s, span.fine_mm)
            )
            lines.append(f"| {float(speed):g} | {name} | {span.worlds} | {span.passed} | {cycle} | {fine} |")
    return lines


def step_table(steps) -> list[str]:
    """Markdown lines: per step its kind, duration, settle tolerance, max tracking and final error, settle time."""
    lines = [
        "| step | kind | name | duration (s) | settle tol. (mm) | max tracking (mm) | true final (mm) | settle (s) "
        "| settled |",
        "|---:|---|---|---:|---:|---:|---:|---:|:---:|",
    ]
    for s in steps:
        moved = s.kind in MOVE_KINDS
        duration = s.t_end_s - s.t_start_s if s.duration_s is None else s.duration_s
        lines.append(
            f"| {s.step} | {s.kind} | {s.name} | {duration:.3f} | "
            f"{'' if s.tolerance_mm is None else format(s.tolerance_mm, 'g')} | "
            f"{_num(s.max_error_mm) if moved else ''} | {_final(s) if moved else ''} | "
            f"{_num(s.settle_time_s) if moved else ''} | "
            f"{('yes' if s.success else '**no**') if moved else ''} |"
        )
    return lines


def _final(step) -> str:
    """A move's true final error, in bold where it is beyond the tolerance the reading was held to."""
    text = _num(step.final_error_mm)
    beyond = step.final_error_mm is not None and step.tolerance_mm is not None
    return f"**{text}**" if beyond and step.final_error_mm > step.tolerance_mm else text


def recording_summary_markdown(summary: dict) -> str:
    """The recording's summary document: the definitions, the results table, saturation, per-step tables."""
    lines = [
        f"# {summary['task']} on {summary['robot']}",
        "",
        PRECISION_DEFINITION,
        "",
        *results_table(summary["rows"]),
        "",
        *_saturation_lines(summary["rows"]),
        "",
        "## Run conditions",
        "",
        *world_lines(summary["world"], summary["servo"]),
        model_line(summary.get("model")),
        "",
        payload_line(summary["payload"]),
        "",
        *_per_step_sections(summary["rows"], "##"),
    ]
    return "\n".join(lines) + "\n"


def _per_step_sections(rows: list[Row], level: str) -> list[str]:
    lines = [
        f"{level} Per step",
        "",
        "Per controller, every step of the task: max tracking is over the move's trajectory, final is the tool "
        "point's distance from the target when the step ended, settle the hold after the trajectory.",
        "",
    ]
    for row in rows:
        if row.steps:
            lines += [
                f"{level}# {row.controller}, speed {row.speed:g} ({verdict(row)})",
                "",
                *step_table(row.steps),
                "",
            ]
    return lines


def markdown(summary: dict) -> str:
    table = summary["table"]
    stages = table.coefficients_per_cell
    rows = summary["rows"]
    lines = [
        f"# {summary['task']} on {summary['robot']}",
        "",
        f"Speeds {', '.join(f'{s:g}' for s in summary['speeds'])}. Settle tolerances of the fine moves (mm): "
        + ", ".join(f"{name} {tol:g}" for name, tol in summary["tolerances_mm"].items())
        + ".",
        "",
        PRECISION_DEFINITION,
        "",
        RECORDING_LINE,
        "",
        "## Run conditions",
        "",
        *world_lines(summary["world"], summary["servo"]),
        model_line(summary.get("model")),
        f"- payload: {payload_line(summary['payload']) or 'not recorded'}",
        "",
        "## Configuration-space table",
        "",
        f"- dimensions: {', '.join(table.table_dims)}; levels {table.levels}; {table.cells} cells"
        + (
            f"; held at home: {', '.join(table.held_joints)} (the default design: at these cells, more accurate "
            "than a dimension for them)"
            if table.held_joints
            else ""
        ),
        f"- coefficients per cell: {stages['nominal']} nominal, {stages['after_symmetry']} after symmetry, "
        f"{stages['after_zeros']} after zeros, {stages['after_duplicates']} after duplicates, "
        f"{stages['after_pruning']} stored",
        f"- storage: {table.words} words, {table.bytes} bytes",
    ]
    if table.payload:
        held = table.payload_coefficients_per_cell
        lines.append(
            f"- payload terms (G, J, C_i per inertial parameter of a held part): dimensions "
            f"{', '.join(table.payload_table_dims)}; {held['after_symmetry']} coefficients per cell after "
            f"symmetry, {held['after_pruning']} stored; {table.payload_words} words, "
            f"{table.payload_bytes} bytes"
        )
    lines += [
        "",
        "## Cycle time and precision",
        "",
        "Cycle = motion (the planned trajectories, the same for every controller at a speed) + settle (holding "
        "each move's last setpoint until within its settle tolerance) + dwell (gripper).",
        "",
        *results_table(rows),
        *_motion_lines(rows),
        "",
    ]
    if summary["cycles"]:
        lines += ["## Cycles", "", *cycle_table(summary["cycles"]), ""]
    if summary.get("resolution"):
        lines += ["## Resolution", "", *resolution_table(summary["resolution"]), ""]
    lines += [
        "## Saturation",
        "",
        *_saturation_lines(rows),
    ]
    lines += [
        "",
        "## Where the cycle goes",
        "",
        "Shares of each cycle: fine motion, gross motion, dwells (gripper), settling after the moves.",
        "",
        "| speed | controller | fine | gross | dwell | settle |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for row in rows:
        share = row.composition
        if share:
            lines.append(
                f"| {row.speed:g} | {row.controller} | {share.fine:.0%} | {share.gross:.0%} | "
                f"{share.dwell:.0%} | {share.settle:.0%} |"
            )
    lines += [
        "",
        "## Best throughput of passing runs",
        "",
        "Each controller's passing run with the most cycles/h, at whatever precision it reached:",
        "",
        "| controller | speed | cycles/h | cycle (s) | precision (mm) |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, best in summary["best_throughput"].items():
        if best is None:
            lines.append(f"| {name} | – | no passing run | – | – |")
        else:
            lines.append(
                f"| {name} | {best['speed']:g} | {best['cycles_per_hour']:.0f} | {best['cycle_time_s']:.3f} | "
                f"{_num(best['fine_max_error_mm'])} |"
            )
    lines += [
        "",
        "CSM throughput over the other's, best passing run of each (each at its own precision; at equal "
        "precision see the next section):",
        "",
    ]
    for other, gain in summary["csm_gain_at_equal_precision"].items():
        lines.append(
            f"- over {other}: " + (f"{gain:.2f}×" if gain is not None else "undefined (one of the two never passes)")
        )
    at_precision = summary["throughput_at_precision"]
    controllers = list(next(iter(at_precision.values())).keys()) if at_precision else []
    lines += [
        "",
        "## Throughput at equal precision",
        "",
        "Best cycles/h of each controller's runs that meet precision P (pass, precision ≤ P), and CSM's gain; "
        "– where none does:",
        "",
        "| P (mm) | " + " | ".join(controllers) + " | csm ÷ pd | csm ÷ stanford |",
        "|---:|" + "---:|" * (len(controllers) + 2),
    ]
    for level, by_controller in at_precision.items():
        gains = summary["csm_gain_at_precision"].get(level, {})
        cells = [_num(by_controller[name], ".0f") for name in controllers]
        cells += [
            _num(gains.get(other), ".2f") + ("×" if gains.get(other) is not None else "")
            for other in ("pd", "stanford")
        ]
        lines.append(f"| {level} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Torque-limited time-optimal bound",
        "",
        "Cycle time with every gross move at its torque-limited time-optimal duration, fine moves and dwells "
        "as planned, no settling:",
        "",
        "| speed | bound (s) | cycles/h |",
        "|---:|---:|---:|",
    ]
    for speed, bound in summary["time_optimal_bound_s"].items():
        lines.append(f"| {float(speed):g} | {bound:.3f} | {3600 / bound:.0f} |")
    floor = summary["torque_floor_s"]
    lines += [
        "",
        f"Torque floor (every move, fine ones too, at its torque-limited duration, at any speed): "
        f"{floor:.3f} s, {3600 / floor:.0f} cycles/h.",
        "",
        *_per_step_sections(rows, "##"),
    ]
    return "\n".join(lines) + "\n"


def metrics_csv(summary: dict) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in summary["rows"]:
        writer.writerow({key: getattr(row, key) for key in CSV_COLUMNS})
    return buffer.getvalue()


FIGURE_MARGINS = {"left": 0.08, "bottom": 0.12, "top": 0.92}  # tick labels of a few characters, one title line
LEGEND_GAP = 0.01  # between the axes and the legend, in axes widths (the legend's anchor)
LEGEND_PAD = 0.01  # between the legend and the figure's right edge, in figure widths
MIN_AXES_WIDTH = 0.5  # the axes' least width, in the default figure's widths: a longer legend widens the figure


def precision_figure():
    """A figure and axes for cycle time (x) against precision (y): a bare matplotlib Figure on an Agg canvas
    (no pyplot, so no global figure state to close)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(9.0, 4.2), dpi=120)
    FigureCanvasAgg(figure)
    return figure, figure.subplots()


def precision_plot_png(figure, axes, title: str) -> bytes:
    """Finish a :func:`precision_figure` (log precision axis labelled in plain mm, labels, grid, the legend at the
    right) and return it as PNG bytes.

    One draw: the margins are fixed but the right one, which the legend's measured width sets, where
    ``tight_layout`` would draw the whole figure once more to measure every artist; and the log axis labels its
    ticks as decimals (0.5, 1, 20), as matplotlib chooses them, rather than as mathtext powers of ten, whose
    parser a first figure builds. Together a quarter of the cost of a run's figure (0.25 s of 1.1)."""
    from matplotlib.ticker import LogFormatter

    class PlainLogFormatter(LogFormatter):
        def __call__(self, x, pos=None):
            return f"{x:g}" if super().__call__(x, pos) else ""

    axes.set_yscale("log")
    axes.yaxis.set_major_formatter(PlainLogFormatter())
    axes.yaxis.set_minor_formatter(PlainLogFormatter(labelOnlyBase=False))
    axes.margins(x=0.08, y=0.12)
    axes.set_xlabel("cycle time (s)")
    axes.set_ylabel("precision: fine-move max tool-point tracking error (mm)")
    axes.set_title(title, fontsize=10)
    axes.grid(True, which="both", alpha=0.3)
    legend = axes.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0 + LEGEND_GAP, 0.5), borderaxespad=0.0)
    _fit_legend(figure, legend.get_window_extent(figure.canvas.get_renderer()).width)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def _fit_legend(figure, legend_px: float) -> None:
    """The right margin that holds a legend ``legend_px`` wide at the axes' right; the figure widened when the
    axes would otherwise be narrower than :data:`MIN_AXES_WIDTH` of it."""
    left = FIGURE_MARGINS["left"]
    least_px = MIN_AXES_WIDTH * figure.bbox.width
    needed_px = (legend_px + least_px * (1.0 + LEGEND_GAP)) / (1.0 - left - LEGEND_PAD)
    if needed_px > figure.bbox.width:
        figure.set_figwidth(needed_px / figure.dpi)
    width = legend_px / figure.bbox.width
    # the legend ends at right + LEGEND_GAP (right - left) + width
    right = (1.0 - LEGEND_PAD - width + LEGEND_GAP * left) / (1.0 + LEGEND_GAP)
    figure.subplots_adjust(right=right, **FIGURE_MARGINS)


LEVEL_STYLES = ((0, (1, 1)), (0, (5, 2)), (0, (6, 2, 1, 2)), (0, (2, 2)), (0, (8, 3, 1, 3, 1, 3)))
LEVEL_COLORS = ("#1b7837", "#2166ac", "#b2182b", "#762a83", "#8c510a")


FAILED_MARKER = "X"


def mark_failed(axes, x, y, markersize: float, labelled: bool, label: str) -> bool:
    """Black crosses over the points (x, y) of runs that did not pass, ``label`` in the legend only the first time
    (``labelled``: it is there already); True, the label now being there."""
    axes.plot(
        x,
        y,
        marker=FAILED_MARKER,
        markersize=markersize,
        color="black",
        linestyle="none",
        zorder=5,
        label=None if labelled else label,
    )
    return True


def cycle_time_plot_png(summary: dict) -> bytes:
    return precision_plot_png(
        *cycle_time_figure(summary),
        f"{summary['task']} on {summary['robot']}: cycle time vs precision (labels: speed factor)",
    )


def cycle_time_figure(summary: dict):
    """Precision against cycle time, one curve per controller across speeds (labels: speed factor); failed runs a
    black cross; the precision levels of the equal-precision table as lines, each its own colour and dash, labelled
    in the legend. The figure and its axes (:func:`precision_plot_png` finishes them)."""
    figure, axes = precision_figure()
    controllers = list(dict.fromkeys(row.controller for row in summary["rows"]))
    values = []
    failed_labelled = False
    for name in controllers:
        points = [
            (r.cycle_time_s, r.fine_max_error_mm, r.speed, r.meets_tolerance)
            for r in summary["rows"]
            if r.controller == name and r.fine_max_error_mm is not None
        ]
        if not points:
            continue
        x, y, speeds, passed = zip(*points, strict=True)
        values += y
        (line,) = axes.plot(x, y, marker="o", label=name, color=[c / 255 for c in controller_color(name)])
        for xi, yi, s, ok in zip(x, y, speeds, passed, strict=True):
            if not ok:
                failed_labelled = mark_failed(
                    axes, [xi], [yi], 11, failed_labelled, "did not pass (a move did not settle, or diverged)"
                )
            axes.annotate(
                f"×{s:g}", (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=7, color=line.get_color()
            )
    low, high = (min(values), max(values)) if values else (PRECISION_LEVELS_MM[0], PRECISION_LEVELS_MM[-1])
    for k, level in enumerate(PRECISION_LEVELS_MM):
        if low / 3 <= level <= high * 3:
            axes.axhline(
                level,
                color=LEVEL_COLORS[k % len(LEVEL_COLORS)],
                linestyle=LEVEL_STYLES[k % len(LEVEL_STYLES)],
                linewidth=1.2,
                alpha=0.9,
                label=f"precision level P = {level:g} mm",
            )
    return figure, axes
